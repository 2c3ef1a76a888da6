"""Real UR10e recordings (issue 23): calibration on unloaded runs, the payload of the loaded
runs, held-out unloaded runs, contact-free residuals of the validation runs, timing.

Data: github.com/shamilmamedov/dynamic_calibration (Mamedov et al., Frontiers in Robotics
and AI 2020), ``dataset_ur10e/`` and ``URe/urdf/ur10e.urdf``, extracted under DATA_DIR (see
README "A worked example"); read as they are through ``contact_residuals/maps/ur10e.toml``
(torque = drive gain × current, the gains of ``UR10E_parameters.txt``, replaced by those
identified from the controller's target current and torque where determined). The runs
with the 2.805 kg payload (``*Load*``, ``*-load*``) are never used for the calibration.

Prints, per run, the payload mass ± its standard deviation and centre of mass at tool0
(first-order residual, K = 20 s⁻¹, calibrated robot), per joint the residual RMS ratio
calibrated / nominal URDF on the same torques (whole run and moving samples only), the
identified drive gains and drive train,
a model-free reference for the loaded runs (loaded − unloaded torques on the same
trajectory, time-aligned), and the time of ``estimate`` on a 50 s run (median of 5, with a
Pinocchio RNEA pass over the same samples for scale).

Usage: ``python benchmarks/bench_ur10e.py [DATA_DIR] [--json OUT.json]``
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

import contact_residuals as cr
from contact_residuals.calibration import calibrate, write_calibration
from contact_residuals.calibration.payload import fit_payload, payload_regressor
from contact_residuals.dynamics.model import load_robot
from contact_residuals.io.csv_columns import read_column_mapping, read_columns_csv
from contact_residuals.pipeline.drive import fit_drive_gains, rescaled_torques, with_drive_gains
from contact_residuals.pipeline.estimate_file import estimate_file
from contact_residuals.pipeline.estimation import run_on_log
from contact_residuals.pipeline.options import EstimateOptions

MAP = Path(__file__).parents[1] / "contact_residuals" / "maps" / "ur10e.toml"
CALIBRATION_RUNS = (
    "ur-20_02_12-50sec_12harm", "ur-20_02_10-30sec_12harm", "ur-20_02_12-40sec_12harm",
    "ur-20_02_05-20sec_8harm", "ur-20_02_06-20sec_10harm", "ur-20_02_06-20sec_5harm",
    "ur-20_02_10-20sec_7harm", "ur-20_01_31-unload", "ur-19_12_23_free",
)  # fmt: skip
LOADED = ("ur-20_02_19_14harm50secLoad", "ur-20_02_19_15harm50secLoad", "ur-20_01_31-load")
HELD_OUT = (
    "ur-20_02_19_14harm50sec", "ur-20_02_19_15harm50sec", "ur-20_01_17-ptp_10_points",
    "ur-19_09_27-15_11_06", "ur-19_10_01-13_51_41", "ur-19_10_01-14_04_13",
    "ur-19_10_01-14_04_41",
)  # fmt: skip
PAIRS = (("ur-20_02_19_14harm50sec", "ur-20_02_19_14harm50secLoad"),
         ("ur-20_02_19_15harm50sec", "ur-20_02_19_15harm50secLoad"))  # fmt: skip
MASS = 2.805
GAIN = 20.0


def _find(data: Path, name: str) -> Path:
    hits = sorted((data / "dataset_ur10e").glob(f"*/{name}.csv"))
    if not hits:
        raise SystemExit(f"{name}.csv not under {data}/dataset_ur10e")
    return hits[0]


def _read(data: Path, name: str, robot: cr.RobotModel) -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # dropped corrupt / truncated rows (named in the log)
        return read_columns_csv(_find(data, name), read_column_mapping(MAP), robot)


def _model_free(
    data: Path, robot: cr.RobotModel, unloaded: str, loaded: str, gains: np.ndarray | None = None
) -> tuple[float, float]:
    """Payload mass from τ_loaded − τ_unloaded on the same trajectory (no robot model): by
    the window regressor, and by Pinocchio's joint torque regressor of the last joint on
    zero-phase filtered accelerations (independent of the project's code)."""
    from scipy.signal import butter, filtfilt

    a, b = _read(data, unloaded, robot), _read(data, loaded, robot)
    if gains is not None:
        a, b = rescaled_torques(a, gains), rescaled_torques(b, gains)

    def grid(lg: Any) -> tuple[np.ndarray, ...]:
        t = lg.time - lg.time[0]
        tg = np.arange(0.0, t[-1], 0.01)
        return tuple(
            np.stack([np.interp(tg, t, x[:, j]) for j in range(robot.n)], 1)
            for x in (lg.q, lg.dq, lg.tau_motor)
        ) + (tg,)

    qa, _, ta_, _ = grid(a)
    qb, dqb, tb_, tgb = grid(b)
    best = (np.inf, 0, 0)
    for s in range(-1500, 1500, 1):
        a0, b0 = max(0, s), max(0, -s)
        L = min(len(qa) - a0, len(qb) - b0)
        if L < 3000:
            continue
        e = float(np.mean((qa[a0 : a0 + L] - qb[b0 : b0 + L]) ** 2))
        if e < best[0]:
            best = (e, s, L)
    _, s, L = best
    a0, b0 = max(0, s), max(0, -s)
    sl = slice(b0, b0 + L)
    d = tb_[sl] - ta_[a0 : a0 + L]  # the payload's joint torques (plus what differs)
    W, st, sp, _ = payload_regressor(robot, "tool0", tgb[sl], qb[sl], dqb[sl], 0.1)
    seg = 0.5 * 0.01 * (d[1:] + d[:-1])
    cum = np.concatenate([np.zeros((1, robot.n)), np.cumsum(seg, 0)])
    y = cum[sp] - cum[st]
    length = tgb[sl][sp] - tgb[sl][st]
    Wb = np.zeros((len(st), robot.n, robot.n))
    Wb[:, np.arange(robot.n), np.arange(robot.n)] = length[:, None]
    A = np.concatenate([-W, Wb], axis=2).reshape(-1, 4 + robot.n)
    m_window = float(np.linalg.lstsq(A, y.reshape(-1), rcond=None)[0][0])
    pm = pin.buildModelFromUrdf(robot.urdf_path)
    pdata = pm.createData()
    bb, ab = butter(5, 0.15)
    q = qb[sl]
    dq = filtfilt(bb, ab, dqb[sl], axis=0)
    ddq = filtfilt(bb, ab, np.gradient(dq, 0.01, axis=0), axis=0)
    Y = np.concatenate(
        [pin.computeJointTorqueRegressor(pm, pdata, q[k], dq[k], ddq[k])[:, -10:]
         for k in range(L)]
    )  # fmt: skip
    A2 = np.hstack([Y, np.tile(np.eye(robot.n), (L, 1))])
    d2 = filtfilt(bb, ab, d, axis=0)
    m_pin = float(np.linalg.lstsq(A2, d2.reshape(-1), rcond=None)[0][0])
    return m_window, m_pin


def _rnea_reference(data: Path, urdf: Path, robot: cr.RobotModel) -> dict[str, float]:
    """The issue's reference: Pinocchio RNEA of the nominal URDF, per-joint viscous + Coulomb
    friction fitted on the calibration runs, accelerations by central differences of
    zero-phase filtered velocities (5th-order Butterworth, 7.5 Hz, as Mamedov et al.); the
    payload's 10 parameters fitted by least squares on each run's torque error."""
    from scipy.signal import butter, filtfilt

    pm = pin.buildModelFromUrdf(str(urdf))
    pdata = pm.createData()
    bb, ab = butter(5, 0.15)

    def prep(name: str) -> tuple[np.ndarray, ...]:
        lg = _read(data, name, robot)
        dq = filtfilt(bb, ab, lg.dq, axis=0)
        ddq = filtfilt(bb, ab, np.gradient(dq, lg.time, axis=0), axis=0)
        tau = filtfilt(bb, ab, lg.tau_motor, axis=0)
        nom = np.array([pin.rnea(pm, pdata, lg.q[k], dq[k], ddq[k]) for k in range(len(lg))])
        return lg.q, dq, ddq, tau, nom

    rows = [prep(n) for n in CALIBRATION_RUNS]
    dq_all = np.concatenate([r[1] for r in rows])
    e_all = np.concatenate([r[3] - r[4] for r in rows])
    fric = [
        np.linalg.lstsq(np.column_stack([dq_all[:, j], np.sign(dq_all[:, j])]), e_all[:, j],
                        rcond=None)[0]
        for j in range(robot.n)
    ]  # fmt: skip
    out = {}
    for name in (*LOADED, *HELD_OUT[:3]):
        q, dq, ddq, tau, nom = prep(name)
        e = tau - nom - np.column_stack([f[0] * dq[:, j] + f[1] * np.sign(dq[:, j])
                                         for j, f in enumerate(fric)])  # fmt: skip
        Y = np.concatenate(
            [pin.computeJointTorqueRegressor(pm, pdata, q[k], dq[k], ddq[k])[:, -10:]
             for k in range(len(q))]
        )  # fmt: skip
        out[name] = float(np.linalg.lstsq(Y, e.reshape(-1), rcond=None)[0][0])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", nargs="?", default="/work/data/ur10e", type=Path)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    urdf = args.data / "URe" / "urdf" / "ur10e.urdf"
    nominal = load_robot(str(urdf), fixed_base=True)
    out: dict[str, Any] = {}

    t0 = time.perf_counter()
    logs = [_read(args.data, n, nominal) for n in CALIBRATION_RUNS]
    fit = fit_drive_gains(logs)
    assert fit is not None
    logs = [rescaled_torques(lg, fit.gains) for lg in logs]
    res = calibrate(nominal, logs, window=0.1, velocity_scale=0.01)
    res.extra["drive_gains"] = fit.gains
    res.extra["drive_gain_fit"] = fit
    t_cal = time.perf_counter() - t0
    assert res.armature is not None and res.torque_bias is not None
    print(f"calibration on {len(logs)} unloaded runs ({res.samples} samples): {t_cal:.1f} s")
    print("drive gains (N m/A) from the controller's target current and torque (unloaded runs)")
    for j, name in enumerate(nominal.joint_names):
        used = "identified" if fit.determined[j] else "kept (spread too large)"
        print(
            f"  {name:20s} read {fit.read_gains[j]:7.4f}  fitted {fit.fitted[j]:7.4f}  "
            f"spread {100 * fit.spread[j]:5.1f} %  -> {fit.gains[j]:7.4f} {used}"
        )
    out["drive_gains"] = fit.to_dict()
    print("joint                 viscous  coulomb  rotor inertia  torque bias  floor before/after")
    for j, name in enumerate(nominal.joint_names):
        print(
            f"  {name:20s} {res.viscous[j]:7.3f}  {res.coulomb[j]:7.3f}  {res.armature[j]:13.4f}"
            f"  {res.torque_bias[j]:11.3f}  {res.floor_before[j]:.2f} / {res.floor_after[j]:.2f}"
        )
    out["drive"] = {
        "viscous": res.viscous.tolist(), "coulomb": res.coulomb.tolist(),
        "armature": res.armature.tolist(), "torque_bias": res.torque_bias.tolist(),
    }  # fmt: skip
    robot = res.calibrated_robot()

    def run(name: str) -> dict[str, Any]:
        # the torques with the calibrated robot's gains, for both models (one measurement)
        lg = with_drive_gains(robot, _read(args.data, name, robot))
        r = run_on_log(cr.ClassicalResidualObserver(robot, lg.dt, GAIN), lg)
        r0 = run_on_log(cr.ClassicalResidualObserver(nominal, lg.dt, GAIN), lg)
        row: dict[str, Any] = {"samples": len(lg), "duration": float(lg.time[-1] - lg.time[0])}
        try:
            p = fit_payload(robot, "tool0", lg.time, lg.q, lg.dq, r, GAIN)
            row.update(mass=p.mass, mass_std=p.mass_std, com=p.com.tolist())
        except cr.ContactResidualsError as exc:  # a still arm: no payload to see
            row["payload"] = str(exc)
        moving = np.abs(lg.dq) > 0.01
        row["rms_ratio"] = (np.sqrt(np.mean(r**2, 0)) / np.sqrt(np.mean(r0**2, 0))).tolist()
        row["rms_ratio_moving"] = [
            float(np.sqrt(np.mean(r[moving[:, j], j] ** 2) / np.mean(r0[moving[:, j], j] ** 2)))
            if moving[:, j].sum() > 10
            else None
            for j in range(robot.n)
        ]
        return row

    def show(name: str, row: dict[str, Any]) -> None:
        m = f"m = {row['mass']:6.3f} ± {row['mass_std']:.3f} kg" if "mass" in row else "m: -"
        ratio = " ".join(f"{x:.2f}" for x in row["rms_ratio"])
        mov = " ".join("  - " if x is None else f"{x:.2f}" for x in row["rms_ratio_moving"])
        print(f"  {name:30s} {m:24s} rms ratio [{ratio}]  moving [{mov}]")

    for title, names in (
        ("loaded runs (payload 2.805 kg)", LOADED),
        ("unloaded runs left out of the calibration", HELD_OUT),
    ):
        print(title)
        for name in names:
            out[name] = run(name)
            show(name, out[name])
    print("validation runs (contact-free)")
    val = sorted(p.stem for p in (args.data / "dataset_ur10e" / "validation_data").glob("*.csv"))
    for name in val:
        out[name] = run(name)
        show(name, out[name])
    for title, g in (("published", None), ("identified", fit.gains)):
        print(f"model-free reference (loaded − unloaded, same trajectory, {title} gains)")
        for a, b in PAIRS:
            m, m_pin = _model_free(args.data, nominal, a, b, g)
            out[f"model_free_{title}_{b}"] = [m, m_pin]
            print(
                f"  {b:30s} m = {m:.3f} kg ({100 * (m / MASS - 1):+.1f} %); with Pinocchio's "
                f"regressor {m_pin:.3f} kg"
            )

    print(
        "reference: Pinocchio RNEA of the nominal URDF + viscous/Coulomb, filtered "
        "accelerations, published gains"
    )
    ref = _rnea_reference(args.data, urdf, nominal)
    out["rnea_reference"] = ref
    for name, m in ref.items():
        print(f"  {name:30s} m = {m:.3f} kg")

    with tempfile.TemporaryDirectory() as tmp:
        cal_dir = Path(tmp) / "cal"
        write_calibration(res, cal_dir)
        rb = load_robot(str(cal_dir))
        src = _find(args.data, "ur-20_02_19_14harm50secLoad")
        opts = EstimateOptions(gain_internal=GAIN, payload_frame="tool0")
        times = []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for _ in range(5):
                s = time.perf_counter()
                estimate_file(rb, src, Path(tmp) / "e.npz", opts, mapping=MAP)
                times.append(time.perf_counter() - s)
        lg = _read(args.data, "ur-20_02_19_14harm50secLoad", rb)  # its length, for the line
        pm = pin.buildModelFromUrdf(str(urdf))
        data = pm.createData()
        s = time.perf_counter()
        for k in range(len(lg)):
            pin.rnea(pm, data, lg.q[k], lg.dq[k], lg.dq[k])
        t_pin = time.perf_counter() - s
    med = float(np.median(times))
    out["estimate_s"] = med
    print(
        f"estimate (CSV read, eq. 7 residual, payload fit) of a {lg.time[-1] - lg.time[0]:.0f} s"
        f" run: median {med:.3f} s (goal <= 2 s); one Pinocchio RNEA per sample: {t_pin:.3f} s"
    )
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
