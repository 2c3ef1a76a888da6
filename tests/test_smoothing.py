"""pipeline.smoothing: ``estimate_log(..., smooth=True)`` against the MuJoCo truth (pushes at
surface points of Talos and G1 under the standard noise), the two-sided contact edges, one
contact point per interval, the CLI options."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import robot_named
from smoothing_helpers import noisy, push

from contact_residuals.cli import main
from contact_residuals.contacts.detection import ContactDetector
from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.log import log_from_dict, write_log
from contact_residuals.pipeline.estimation import estimate_log
from contact_residuals.pipeline.smoothing import CAUSAL_KEYS, two_sided_flags

DT = 1e-3


def _rel(R: np.ndarray, truth: np.ndarray, sel: np.ndarray) -> float:
    return float(np.sqrt(((R[sel] - truth[sel]) ** 2).sum() / (truth[sel] ** 2).sum()))


CASES = [
    ("talos", "torso_2_link", "step", 15.0, 0.3, 0.6, 1),
    ("g1", "left_shoulder_roll_link", "sine", 8.0, 0.4, 1.0, 2),
]


@pytest.mark.parametrize("case", CASES, ids=["talos-step", "g1-sine"])
def test_smoothed_estimate_against_mujoco_truth(case: tuple[Any, ...]) -> None:
    """Half the causal Kalman estimate's error or less (r_int, r_ext force and moment, the
    unfiltered truth over the contact), the localized force within 5 %, a step's onset and
    release within 5 ms; the causal residuals kept, the metadata two-sided."""
    name, link, kind, force, t0, hold, seed = case
    robot = robot_named(name)
    clean, true_link = push(*case)
    log = log_from_dict(noisy(clean, seed + 10), robot)
    est = estimate_log(robot, log, noise="standard", classical=False, localize=True, smooth=True)
    meta = json.loads(str(est["metadata"][()]))
    assert meta["smoothed"] and meta["two_sided"] and meta["observer"] == "kalman"
    sel = (log.time >= t0 - 1e-9) & (log.time < t0 + hold)
    n = robot.n
    pairs = (
        (clean["truth_tau_int"], "r_int", "r_int_causal"),
        (clean["truth_ext_force_base"], "r_ext_force", "r_ext_force_causal"),
        (clean["truth_ext_moment_base"], "r_ext_moment", "r_ext_moment_causal"),
    )
    for truth, key, causal in pairs:
        e_s, e_c = _rel(est[key], truth, sel), _rel(est[causal], truth, sel)
        assert e_s <= 0.5 * e_c, (key, e_s, e_c)
    assert est["r_int"].shape == est["r_int_causal"].shape == (len(log), n)
    k_on, k_off = int(round(t0 / DT)), int(round((t0 + hold) / DT))
    samples = np.arange(k_on + 50, k_off, 10)
    f_true = clean["truth_contact_forces_world"][samples, 0]
    f_est = np.nan_to_num(est["contact_force_world"][samples])
    assert np.sqrt(((f_est - f_true) ** 2).sum() / (f_true**2).sum()) <= 0.05
    big = np.linalg.norm(f_true, axis=1) >= 2.0  # the localizer's min_force
    assert np.mean(est["contact_link"][samples[big]] == true_link) >= 0.9
    if kind == "step":
        flags = np.concatenate([[False], est["contact_detected"], [False]]).astype(np.int8)
        rises, falls = np.flatnonzero(np.diff(flags) == 1), np.flatnonzero(np.diff(flags) == -1)
        assert rises.size == 1
        assert abs(rises[0] - k_on) <= 5 and abs(falls[0] - k_off) <= 5


def test_causal_estimate_unchanged_and_options_refused() -> None:
    """Without --smooth nothing changes (no causal keys); smoothing needs the kalman
    observer; a lag below the GLR window is refused."""
    robot = robot_named("talos")
    clean, _ = push(*CASES[0])
    log = log_from_dict(noisy(clean, 3), robot)
    causal = estimate_log(robot, log, noise="standard", classical=False)
    assert not any(k in causal for k in CAUSAL_KEYS)
    assert json.loads(str(causal["metadata"][()]))["smoothed"] is False
    smooth = estimate_log(robot, log, noise="standard", classical=False, smooth=True)
    np.testing.assert_array_equal(smooth["r_int_causal"], causal["r_int"])
    np.testing.assert_array_equal(smooth["residual_noise_std_causal"], causal["residual_noise_std"])
    assert np.all(smooth["residual_noise_std"] < causal["residual_noise_std"])
    with pytest.raises(ContactResidualsError, match="kalman observer"):
        estimate_log(robot, log, observer="first-order", smooth=True)
    with pytest.raises(ContactResidualsError, match="GLR window"):
        estimate_log(robot, log, noise="standard", smooth_lag=0.005)
    lagged = estimate_log(robot, log, noise="standard", classical=False, smooth_lag=0.2)
    meta = json.loads(str(lagged["metadata"][()]))
    assert meta["smoother"] == "rts-fixed-lag" and meta["smooth_lag_s"] == 0.2


def test_two_sided_flags_edges() -> None:
    """A step's edges are its jumps (the causal detector's rise and fall come later); a
    smooth bump's edges are where its residual leaves and re-enters the off-threshold."""
    T = 1000
    det = ContactDetector.from_noise(np.full(2, 0.1))  # on 0.6, off 0.36
    R = np.zeros((T, 2))
    R[200:500, 0] = 5.0  # a step: jumps at 200 and 500
    t = np.arange(T)
    R[600:900, 1] = 2.0 * np.sin(np.pi * (t[600:900] - 600) / 300.0)
    flags = np.zeros(T, bool)
    flags[209:530] = True  # causal: late rise, min_off after the fall
    flags[640:880] = True
    out = two_sided_flags(flags, R, det, 0, onsets=[201, 501], snap=30)
    runs = np.flatnonzero(np.diff(np.concatenate([[0], out, [0]]).astype(int)))
    assert list(runs[:2]) == [200, 500]
    above = np.flatnonzero(np.abs(R[:, 1]) >= det.off[1])
    assert list(runs[2:]) == [above[0], above[-1] + 1]


def test_cli_smooth(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    clean, _ = push(*CASES[0])
    path = tmp_path / "log.npz"
    write_log(path, noisy(clean, 4))
    out = tmp_path / "est.npz"
    base = ["estimate", str(path), "--robot", "talos", "--no-classical", "--out", str(out)]
    assert main([*base, "--smooth"]) == 0
    with np.load(out, allow_pickle=False) as z:
        assert json.loads(str(z["metadata"][()]))["two_sided"]
        assert {"r_int_causal", "r_ext_force_causal", "r_ext_moment_causal"} <= set(z.files)
    out.unlink()
    capsys.readouterr()
    assert main([*base, "--smooth", "--observer", "first-order"]) != 0
    err = capsys.readouterr().err.strip()
    assert "kalman observer" in err and len(err.splitlines()) == 1 and not out.exists()
    assert main([*base, "--smooth-lag", "0.001"]) != 0
    assert "GLR window" in capsys.readouterr().err and not out.exists()
