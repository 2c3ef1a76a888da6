"""The payload fit (calibration/payload.py) against Pinocchio's RNEA of the arm with the
payload appended as a body, and the estimate's metadata."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from fixed_helpers import as_log, synthetic_log, ur10

import contact_residuals as cr
from contact_residuals.calibration.payload import fit_payload, integrated_residual
from contact_residuals.errors import ContactResidualsError
from contact_residuals.pipeline.estimation import estimate_log, run_on_log


@pytest.mark.parametrize(
    ("mass", "com", "seed"),
    [(2.805, (0.01, -0.02, 0.06), 0), (0.7, (0.05, 0.03, -0.01), 1), (5.0, (0.0, 0.0, 0.12), 2)],
)
def test_payload_matches_pinocchio_body(mass: float, com: tuple[float, ...], seed: int) -> None:
    """Torques of the UR10 with a point payload at tool0 (Pinocchio appendBodyToJoint +
    RNEA), residual of the arm without it: the fit gives the mass within 0.5 % and the
    centre of mass within 2 mm, for any observer gain (the filter is inverted exactly)."""
    robot = ur10()
    c = np.array(com)
    log = as_log(synthetic_log(robot, duration=8.0, dt=2e-3, seed=seed, payload=("tool0", mass, c)))
    for K in (10.0, 50.0):
        r = run_on_log(cr.ClassicalResidualObserver(robot, log.dt, K), log)
        est = fit_payload(robot, "tool0", log.time, log.q, log.dq, r, K, bias=False)
        assert abs(est.mass - mass) < 5e-3 * mass, (K, est.mass)
        assert np.abs(est.com - c).max() < 2e-3, (K, est.com)
        np.testing.assert_allclose(est.force_world, [0.0, 0.0, -9.81 * est.mass])
    # with the per-joint bias nuisance (real data) the answer stays; an added bias is found
    log_b = as_log(
        synthetic_log(robot, duration=8.0, dt=2e-3, seed=seed, payload=("tool0", mass, c),
                      bias=np.array([0.5, -1.0, 0.3, 0.1, 0.0, -0.2]))
    )  # fmt: skip
    r = run_on_log(cr.ClassicalResidualObserver(robot, log_b.dt, 20.0), log_b)
    est = fit_payload(robot, "tool0", log_b.time, log_b.q, log_b.dq, r, 20.0)
    assert abs(est.mass - mass) < 5e-3 * mass
    np.testing.assert_allclose(est.joint_bias, [0.5, -1.0, 0.3, 0.1, 0.0, -0.2], atol=0.02)


def test_no_payload_and_noise() -> None:
    """No payload: |m| is tiny; with white torque noise the error is within ~3 of the
    reported standard deviations and the deviation shrinks with the noise."""
    robot = ur10()
    lg = synthetic_log(robot, duration=10.0, dt=2e-3, seed=3)
    log = as_log(lg)
    r = run_on_log(cr.ClassicalResidualObserver(robot, log.dt, 20.0), log)
    est = fit_payload(robot, "tool0", log.time, log.q, log.dq, r, 20.0)
    assert abs(est.mass) < 1e-3
    rng = np.random.default_rng(0)
    stds = []
    for level in (0.5, 2.0):
        lg.tau_motor = lg.tau_motor + rng.normal(0.0, level, lg.tau_motor.shape)
        noisy = as_log(lg)
        r = run_on_log(cr.ClassicalResidualObserver(robot, noisy.dt, 20.0), noisy)
        est = fit_payload(robot, "tool0", noisy.time, noisy.q, noisy.dq, r, 20.0)
        assert abs(est.mass) < 4 * est.mass_std + 1e-3, (est.mass, est.mass_std)
        stds.append(est.mass_std)
    assert 0 < stds[0] < stds[1]


def test_integrated_residual_inverts_the_first_order_filter() -> None:
    """∫ r + Δr / K equals ∫ τ_ext for r filtered by ṙ = K (τ_ext − r) (fine Euler steps)."""
    K, dt = 15.0, 1e-5
    t = np.arange(0.0, 1.0, dt)
    tau = np.sin(7 * t)[:, None] + 0.3
    r = np.zeros_like(tau)
    for k in range(1, t.size):
        r[k] = r[k - 1] + dt * K * (0.5 * (tau[k] + tau[k - 1]) - r[k - 1])
    starts, stops = np.array([0, 30_000]), np.array([30_000, 99_999])
    got = integrated_residual(t, r, K, starts, stops)
    want = [
        np.trapezoid(tau[a : b + 1, 0], t[a : b + 1]) for a, b in zip(starts, stops, strict=True)
    ]
    np.testing.assert_allclose(got[:, 0], want, atol=2e-4)


def test_payload_errors(tmp_path: Path) -> None:
    robot = ur10()
    log = as_log(synthetic_log(robot, duration=2.0, dt=1e-2))
    r = np.zeros((len(log), robot.n))
    with pytest.raises(ContactResidualsError, match="not a frame|unknown|frame"):
        fit_payload(robot, "no_such_frame", log.time, log.q, log.dq, r, 20.0)
    with pytest.raises(ContactResidualsError, match="mount"):
        fit_payload(robot, "base_link", log.time, log.q, log.dq, r, 20.0)
    with pytest.raises(ContactResidualsError, match="NaN"):
        fit_payload(robot, "tool0", log.time, log.q, log.dq, r * np.nan, 20.0)


def test_estimate_metadata_payload() -> None:
    """estimate_log on a fixed base with payload_frame: r_ext NaN (not observable), base
    fixed, and metadata["payload"] with the DESIGN.md keys and the right mass."""
    robot = ur10()
    log = as_log(
        synthetic_log(
            robot, duration=6.0, dt=2e-3, seed=4, payload=("tool0", 1.5, np.array([0.0, 0.0, 0.05]))
        )
    )
    est = estimate_log(robot, log, gain_internal=20.0, payload_frame="tool0")
    assert est["r_classical"].shape == (len(log), robot.n)
    assert np.isnan(est["r_ext_force"]).all()
    meta = json.loads(str(est["metadata"][()]))
    assert meta["base"] == "fixed"
    pl = meta["payload"]
    assert set(pl) >= {"frame", "mass", "mass_std", "com", "force_world", "moment_world"}
    assert pl["frame"] == "tool0" and abs(pl["mass"] - 1.5) < 0.01


def test_cli_calibrate_then_payload(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The worked example's commands on synthetic UR10 logs (npz): calibrate on unloaded
    logs with a drive train, then estimate --payload-frame on a loaded one prints and
    stores the payload."""
    from fixed_helpers import ur10_urdf

    from contact_residuals.cli import main
    from contact_residuals.io.log import write_log

    robot = ur10()
    drive = dict(
        armature=np.array([0.9, 0.6, 0.3, 0.05, 0.04, 0.03]),
        viscous=np.array([8.0, 6.0, 4.0, 1.5, 1.2, 1.0]),
        coulomb=np.array([6.0, 8.0, 4.0, 1.0, 1.0, 0.8]),
    )
    paths = []
    for s, payload in ((0, None), (1, None), (2, ("tool0", 2.0, np.array([0.0, 0.01, 0.04])))):
        lg = synthetic_log(robot, duration=8.0, dt=5e-3, seed=s, payload=payload, **drive)
        keys = ("time", "q", "dq", "tau_motor", "base_quaternion", "base_angular_velocity")
        d = {k: getattr(lg, k) for k in (*keys, "base_linear_velocity", "ft_force", "ft_moment")}
        d.update(joint_names=np.array(robot.joint_names), ft_frames=np.zeros(0, dtype="<U1"))
        paths.append(tmp_path / f"log{s}.npz")
        write_log(paths[-1], d)
    cal = tmp_path / "cal"
    urdf = str(ur10_urdf())
    assert (
        main(["calibrate", str(paths[0]), str(paths[1]), "--robot", urdf, "--out", str(cal)]) == 0
    )
    out = capsys.readouterr().out
    assert "rotor inertia" in out and "base force" not in out
    est = tmp_path / "est.npz"
    args = ["estimate", str(paths[2]), "--robot", str(cal), "--out", str(est)]
    assert main([*args, "--payload-frame", "tool0", "--gain-int", "20"]) == 0
    out = capsys.readouterr().out
    assert "payload at tool0: mass 2.0" in out or "payload at tool0: mass 1.9" in out, out
    with np.load(est) as f:
        pl = json.loads(str(f["metadata"][()]))["payload"]
    assert abs(pl["mass"] - 2.0) < 0.05


def test_payload_frame_needs_a_fixed_base() -> None:
    from helpers import make_log

    from contact_residuals.io.log import log_from_dict

    robot = cr.load_robot("talos")
    log = log_from_dict(make_log(robot, T=20, truth=False), robot)
    with pytest.raises(ContactResidualsError, match="fixed-base"):
        estimate_log(robot, log, payload_frame="left_sole_link")
