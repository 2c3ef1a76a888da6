"""Drive gains from the controller's commanded current and torque
(calibration/drive_gains.py, pipeline/drive.py): synthetic controller records with known
gains and friction compensation; an arm whose torques come from Pinocchio's RNEA, logged as
currents with wrong published gains, calibrated through the CLI; the payload it then gives."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from fixed_helpers import VSCALE, pinocchio_model, synthetic_log, ur10, ur10_urdf

from contact_residuals.calibration.drive_gains import ControllerRecord, identify_drive_gains
from contact_residuals.cli import main
from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.csv_columns import parse_column_mapping, read_columns_csv
from contact_residuals.io.log import read_log
from contact_residuals.pipeline.drive import fit_drive_gains, log_read_gains, rescaled_torques

K_TRUE = np.array([11.0, 12.0, 9.8, 10.7, 9.5, 10.1])
#: the "published" gains: 11-14 % low on the shoulder lift and elbow joints
K_PUB = K_TRUE * np.array([1.0, 0.89, 0.86, 1.0, 1.0, 1.0])


def _records(seed: int, amp: np.ndarray, noise: float, duration: float = 60.0):  # type: ignore[no-untyped-def]
    """Controller records: τ_target sums of sines of amplitude ``amp`` per joint, the
    current commanded for it with the controller's friction compensation, noise in A."""
    rng = np.random.default_rng(seed)
    dt = 0.01
    t = np.arange(0.0, duration, dt) + rng.uniform(-2e-3, 2e-3, int(round(duration / dt)))
    n = amp.size
    w = rng.uniform(0.5, 3.0, (n, 3))
    ph = rng.uniform(0, 2 * np.pi, (n, 3))
    tau = (amp[:, None] * np.sin(w[None] * t[:, None, None] + ph[None])).sum(2)
    dq = np.cos(0.7 * w[None, :, 0] * t[:, None] + ph[None, :, 1])
    b, c, d = rng.uniform(2, 10, n), rng.uniform(3, 20, n), rng.uniform(-1, 1, n)
    cur = (tau + b * dq + c * np.tanh(dq / 0.01) + d) / K_TRUE[:n]
    cur += rng.normal(0, noise, cur.shape)
    return ControllerRecord(t, dq, cur, tau)


def test_gains_identified_where_the_commanded_torque_determines_them() -> None:
    """Joints whose commanded torque dominates the friction compensation get the true gain
    within 0.2 % (1 % on the joint whose 6 N·m against 0.5 N·m of current noise bias the
    least squares by var(noise) / var(signal)); a joint that carries almost nothing (0.2 N·m
    against 3-20 N·m of friction compensation and 0.05 A of noise) is not determined and
    keeps the read gain. Each log has its own friction compensation."""
    amp = np.array([40.0, 80.0, 30.0, 5.0, 0.2, 0.2])
    recs = [_records(s, amp, 0.05) for s in (0, 1, 2)]
    fit = identify_drive_gains([f"j{i}" for i in range(6)], recs, K_PUB)
    assert fit.determined[:4].all() and not fit.determined[4:].any(), fit.spread
    np.testing.assert_allclose(fit.gains[:3], K_TRUE[:3], rtol=2e-3)
    np.testing.assert_allclose(fit.gains[3], K_TRUE[3], rtol=1e-2)
    np.testing.assert_array_equal(fit.gains[4:], K_PUB[4:])
    np.testing.assert_allclose(fit.factor, fit.gains / K_PUB)
    assert fit.chunks.min() >= 12 and json.dumps(fit.to_dict())
    with pytest.raises(ContactResidualsError, match=r"needs \(T, 6\) arrays"):
        r = recs[0]
        bad = ControllerRecord(r.time, r.dq[:, :5], r.target_current, r.target_torque)
        identify_drive_gains([f"j{i}" for i in range(6)], [bad], K_PUB)


def _arm_csv(path: Path, seed: int, payload: tuple[str, float, np.ndarray] | None = None) -> None:
    """A UR10 logger's CSV: t, q, q̇, current = τ / K_TRUE (τ: Pinocchio RNEA of the arm with
    its payload + drive train), the controller's target current and torque (its rigid-body
    model without the payload, its friction compensation), 100 Hz, 40 s."""
    robot = ur10()
    visc, coul = np.full(6, 4.0), np.array([15.0, 18.0, 9.0, 3.0, 3.0, 2.5])
    lg = synthetic_log(robot, 40.0, 0.01, seed, viscous=visc, coulomb=coul, payload=payload)
    pm = pinocchio_model(robot)
    data = pm.createData()
    tau_target = np.array(
        [pin.rnea(pm, data, lg.q[k], lg.dq[k], lg.ddq[k]) for k in range(len(lg.time))]
    )
    comp = 0.9 * (visc * lg.dq + coul * np.tanh(lg.dq / VSCALE))  # the controller's own
    rng = np.random.default_rng(seed)
    cur_target = (tau_target + comp) / K_TRUE + rng.normal(0, 0.01, tau_target.shape)
    cur = lg.tau_motor / K_TRUE
    table = np.column_stack([lg.time, lg.q, lg.dq, cur, cur_target, tau_target])
    np.savetxt(path, table, delimiter=",", fmt="%.9g")


def _mapping(path: Path, names: list[str]) -> None:
    gains = ", ".join(f"{g:.6g}" for g in K_PUB)
    path.write_text(
        '[csv]\nheader = false\n[joints]\nnames = [' + ", ".join(f'"{n}"' for n in names)
        + ']\n[time]\ncolumn = 0\n[q]\ncolumns = 1\n[dq]\ncolumns = 7\n'
        f'[tau]\ncolumns = 13\nunits = "A"\nscale = [{gains}]\n'
        '[target_current]\ncolumns = 19\n[target_torque]\ncolumns = 25\n'
    )  # fmt: skip


def test_mapping_reads_the_controller_columns_in_robot_order(tmp_path: Path) -> None:
    """The target columns land in ``drive_target_current`` / ``_torque`` in the robot's
    joint order; a file without them (an older logger) reads with the same mapping."""
    robot = ur10()
    names = list(robot.joint_names)
    m = parse_column_mapping(
        {
            "csv": {},
            "joints": {"names": names[::-1]},
            "time": {"column": 0},
            "q": {"columns": 1},
            "dq": {"columns": 7},
            "tau": {"columns": 13, "scale": list(K_PUB[::-1])},
            "target_current": {"columns": 19},
            "target_torque": {"columns": 25},
        }
    )
    rows = np.arange(5 * 31, dtype=float).reshape(5, 31)
    rows[:, 0] = np.arange(5) * 0.01
    p = tmp_path / "a.csv"
    np.savetxt(p, rows, delimiter=",")
    log = read_columns_csv(p, m, robot)
    np.testing.assert_array_equal(log.extra["drive_target_current"][0], rows[0, 19:25][::-1])
    np.testing.assert_array_equal(log.extra["drive_target_torque"][0], rows[0, 25:31][::-1])
    np.testing.assert_allclose(log.tau_motor[0], rows[0, 13:19][::-1] * K_PUB)
    np.testing.assert_allclose(log_read_gains(log), K_PUB)
    narrow = tmp_path / "b.csv"
    np.savetxt(narrow, rows[:, :19], delimiter=",")
    old = read_columns_csv(narrow, m, robot)
    assert "drive_target_current" not in old.extra and len(old) == 5
    assert fit_drive_gains([old]) is None  # nothing to identify from
    out = tmp_path / "a.npz"
    from contact_residuals.io.log import write_log

    write_log(out, log)
    back = read_log(out, robot)
    key = "drive_target_torque"
    np.testing.assert_array_equal(back.extra[key], log.extra[key])
    # rescaling: torques read with other gains, recorded; idempotent
    g = K_PUB * 1.1
    r = rescaled_torques(log, g)
    np.testing.assert_allclose(r.tau_motor, log.tau_motor * 1.1)
    assert r.metadata["drive_gains"]["read_with"] == pytest.approx(list(K_PUB))
    assert rescaled_torques(r, g) is r


def test_cli_calibrate_identifies_the_gains_and_the_payload_follows(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """An arm logged as currents with published gains 11-14 % low: ``calibrate`` on two
    unloaded runs identifies the true gains from the controller's target current and torque;
    ``estimate --payload-frame`` of a run with 3 kg at tool0 then gives the mass within 1 %
    (with the published gains, ``--drive-gains mapping``: 6 % low)."""
    robot = ur10()
    urdf = tmp_path / "ur10.urdf"
    urdf.write_text(ur10_urdf().read_text())
    mp = tmp_path / "map.toml"
    _mapping(mp, list(robot.joint_names))
    runs = []
    for s in (1, 2):
        runs.append(tmp_path / f"free{s}.csv")
        _arm_csv(runs[-1], s)
    loaded = tmp_path / "load.csv"
    mass = 3.0
    _arm_csv(loaded, 5, payload=("tool0", mass, np.array([0.0, 0.0, 0.05])))
    masses = {}
    for mode in ("auto", "mapping"):
        cal = tmp_path / f"cal_{mode}"
        args = ["calibrate", *map(str, runs), "--map", str(mp), "--robot", str(urdf)]
        assert main([*args, "--out", str(cal), "--drive-gains", mode]) == 0
        text = (cal / "calibration.toml").read_text()
        est = tmp_path / f"est_{mode}.npz"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            code = main(
                ["estimate", str(loaded), "--map", str(mp), "--robot", str(cal),
                 "--payload-frame", "tool0", "--gain-int", "20", "--out", str(est)]
            )  # fmt: skip
        assert code == 0
        with np.load(est) as z:
            meta = json.loads(str(z["metadata"][()]))
        masses[mode] = meta["payload"]["mass"]
        if mode == "auto":
            assert "gain_identified" in text
            assert "drive gains (N m/A) from the controller" in capsys.readouterr().out
            applied = np.array(meta["drive_gains"]["applied"])
            np.testing.assert_allclose(applied[1:3], K_TRUE[1:3], rtol=5e-3)
            np.testing.assert_allclose(meta["drive_gains"]["read_with"], K_PUB, rtol=1e-6)
        else:
            assert "gain_identified" not in text and meta["drive_gains"] is None
    # the same calibrated robot on a log whose mapping holds torques (scale 1): an error
    torque_map = tmp_path / "torques.toml"
    torque_map.write_text(mp.read_text().replace("scale = [", "scale = 1.0\n# [").replace(
        'units = "A"', 'units = "N m"'))  # fmt: skip
    code = main(["estimate", str(loaded), "--map", str(torque_map), "--robot",
                 str(tmp_path / "cal_auto"), "--out", str(tmp_path / "bad.npz")])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and "another mapping" in err and "Traceback" not in err, err
    assert not (tmp_path / "bad.npz").exists()
    assert abs(masses["auto"] / mass - 1) < 0.01, masses
    assert masses["mapping"] / mass < 0.96, masses
