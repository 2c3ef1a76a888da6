"""Base state estimator accuracy on held-out simulated logs (issue 12 goals).

For each bundled IMU scenario ({talos,g1}-imu-{standing,squat,push}) and held-out seed, the
log is simulated with MuJoCo (standard IMU profile + standard noise on q, q̇, τ, F/T), the
base state is estimated from the IMU, encoders and feet (``--base-state imu`` of
``estimate``: :func:`~contact_residuals.pipeline.estimated_base.with_base_state`), and compared
with the simulator's truth. The residuals then run once with the estimated base state and once
with the *given* standard-noise base state (true orientation + standard velocity noise), with
the same observer and gains, and the r_ext force / moment and r_int error RMS (vs the
unfiltered truth) are reported as ratios est / given, for two observers side by side:

* FO: the first-order :class:`ResidualObserver` (K = 50) on the *tracked* estimate (the
  estimator's 8 Hz output tracker, as ``estimate`` without ``--noise``);
* KF: the GLR Kalman observer with the gains of the given standard-noise model on the
  *untracked* estimate (as ``estimate --noise standard``, which however designs its gains
  from the estimate's own noise model: "KF own" is that ratio).

The t/g columns use the exact (noise-free) base state of the simulator: the floor any
base-state estimate can reach with that observer and the q, q̇, τ, F/T noise.

Goals: v RMS ≤ 3 mm/s, roll/pitch ≤ 0.2°, F and M ratios ≤ 0.5, r_int ratio ≤ 1.

Usage: python benchmarks/bench_base_state.py [--seeds 1 2] [--duration 20]
       [--scenarios talos-imu-push ...] [--cache /tmp/bench_base_state]
(the simulated logs are cached as .npz under --cache; ``--cache ''`` disables it)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from contact_residuals.dynamics.model import RobotModel, load_robot
from contact_residuals.dynamics.spatial import quaternion_to_rotation
from contact_residuals.io.log import RobotLog, log_from_dict
from contact_residuals.observers.kalman import KalmanResidualObserver
from contact_residuals.observers.noise import SensorNoise, momentum_noise, standard_noise
from contact_residuals.observers.residual import ResidualObserver
from contact_residuals.pipeline.estimated_base import (
    estimator_covariance,
    noise_for_base_state,
    tracker_bandwidth_for,
    with_base_state,
)
from contact_residuals.pipeline.estimation import run_on_log, torque_hold_of
from contact_residuals.sim import load_scenario, simulate

SCENARIOS = [f"{r}-imu-{m}" for r in ("talos", "g1") for m in ("standing", "squat", "push")]
#: seconds at the start of a log left out of every error (filter and observer transients)
SKIP_S = 0.5


def simulated(name: str, seed: int, duration: float, cache: str) -> dict[str, Any]:
    """The scenario's log with both the IMU keys and the given (noisy) base state."""
    path = Path(cache) / f"{name}-s{seed}-{duration:g}s.npz" if cache else None
    if path is not None and path.exists():
        with np.load(path) as z:
            return {k: z[k] for k in z.files}
    sc = load_scenario(name)
    sc = sc.with_(duration=duration, seed=seed, imu=dataclasses.replace(sc.imu, base_state=True))
    log = simulate(sc)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, **log)
        tmp.replace(path)
    return log


def residual_rms(robot: RobotModel, log: RobotLog, raw: dict[str, Any], sel: Any, obs: Any) -> Any:
    """RMS (norm over components) of r_int, r_ext force, r_ext moment vs the truth."""
    R = run_on_log(obs, log, chunk=2000)
    n = robot.n
    parts = (
        (R[:, :n], raw["truth_tau_int"]),
        (R[:, n + 3 :], raw["truth_ext_force_base"]),
        (R[:, n : n + 3], raw["truth_ext_moment_base"]),
    )
    return [float(np.sqrt(np.mean(np.sum((a - b)[sel] ** 2, axis=1)))) for a, b in parts]


def first_order(robot: RobotModel, log: RobotLog) -> ResidualObserver:
    """The paper's first-order residual, K = 50 on every channel."""
    hold = torque_hold_of(log)
    return ResidualObserver(
        robot, log.dt, 50.0, 50.0, ft_frames=log.ft_frames, torque_hold=hold, wrench_hold=hold
    )


def kalman(robot: RobotModel, log: RobotLog, noise: SensorNoise) -> KalmanResidualObserver:
    """The GLR Kalman observer with gains from ``noise`` (propagated at the log's first sample)."""
    ft = list(log.ft_frames)
    mn = momentum_noise(
        robot, log.state(0), noise, ft, log.ft_force[0], log.ft_moment[0], dt=log.dt
    )
    return KalmanResidualObserver.from_noise(
        robot, log.dt, mn, ft_frames=ft, torque_hold="previous"
    )


def evaluate(name: str, seed: int, duration: float, cache: str) -> dict[str, float]:
    """Base state errors and residual error ratios of one log."""
    raw = simulated(name, seed, duration, cache)
    robot = load_robot(str(json.loads(str(raw["metadata"]))["robot"]))
    given = log_from_dict(raw, robot)
    t0 = time.perf_counter()
    est_log, est = with_base_state(robot, given, "imu", tracker_bandwidth_for("first-order"))
    t_est = time.perf_counter() - t0
    kf_log, kf_est = with_base_state(robot, given, "imu", tracker_bandwidth_for("kalman"))
    sel = raw["time"] >= raw["time"][0] + SKIP_S
    up_e = np.array([quaternion_to_rotation(q)[2] for q in est["base_quaternion"][sel]])
    up_t = np.array([quaternion_to_rotation(q)[2] for q in raw["truth_base_quaternion"][sel]])
    tilt = np.degrees(np.arccos(np.clip(np.sum(up_e * up_t, axis=1), -1.0, 1.0)))
    dv = (est["base_linear_velocity"] - raw["truth_base_linear_velocity"])[sel]
    dv_kf = (kf_est["base_linear_velocity"] - raw["truth_base_linear_velocity"])[sel]
    true = dataclasses.replace(given, **{k[6:]: raw[k] for k in raw if k.startswith("truth_base_")})
    out = {
        "v": float(np.sqrt(np.mean(np.sum(dv**2, axis=1)))),
        "v_kf": float(np.sqrt(np.mean(np.sum(dv_kf**2, axis=1)))),
        "tilt": float(np.sqrt(np.mean(tilt**2))),
        "tilt_max": float(tilt.max()),
        "s_per_s": t_est / float(raw["time"][-1] - raw["time"][0]),
    }
    nz = standard_noise(robot.n, len(given.ft_frames))
    for tag, est_lg, make in (
        ("", est_log, lambda lg: first_order(robot, lg)),
        ("kf_", kf_log, lambda lg: kalman(robot, lg, nz)),
    ):
        ri_e, rf_e, rm_e = residual_rms(robot, est_lg, raw, sel, make(est_lg))
        ri_g, rf_g, rm_g = residual_rms(robot, given, raw, sel, make(given))
        _, rf_t, rm_t = residual_rms(robot, true, raw, sel, make(true))
        out |= {
            f"{tag}F": rf_e / rf_g,
            f"{tag}M": rm_e / rm_g,
            f"{tag}int": ri_e / ri_g,
            f"{tag}F_true": rf_t / rf_g,
            f"{tag}M_true": rm_t / rm_g,
        }
    # what estimate --noise standard does: gains from the estimate's own noise model
    cov = estimator_covariance(robot, kf_log)
    own = noise_for_base_state(nz, kf_est, cov, tracker_bandwidth_for("kalman"))
    _, rf_o, rm_o = residual_rms(robot, kf_log, raw, sel, kalman(robot, kf_log, own))
    _, rf_g, rm_g = residual_rms(robot, given, raw, sel, kalman(robot, given, nz))
    out |= {"kf_F_own": rf_o / rf_g, "kf_M_own": rm_o / rm_g}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--scenarios", nargs="+", default=SCENARIOS)
    ap.add_argument("--cache", default="/tmp/bench_base_state")
    a = ap.parse_args()
    print(
        f"base state from IMU + encoders + feet vs MuJoCo truth; seeds {a.seeds}, "
        f"{a.duration:g} s, first {SKIP_S} s skipped; ratios: estimated / given base state"
    )
    head = (
        f"{'scenario':20s} {'v mm/s':>6s} {'tilt°':>6s} {'max°':>6s} | FO K=50 (tracked): "
        f"{'F e/g':>5s} {'M e/g':>5s} {'int':>5s} {'F t/g':>5s} {'M t/g':>5s} | KF (untracked): "
        f"{'v':>5s} {'F e/g':>5s} {'M e/g':>5s} {'int':>5s} {'F t/g':>5s} {'M t/g':>5s} "
        f"{'F own':>5s} {'M own':>5s}"
    )
    print(head)
    print("-" * len(head))
    keys = ("F", "M", "int", "F_true", "M_true")
    worst: dict[str, float] = {}
    for name in a.scenarios:
        rows = [evaluate(name, s, a.duration, a.cache) for s in a.seeds]
        m = {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}
        m["tilt_max"] = max(r["tilt_max"] for r in rows)
        for k in ("v", "tilt", "F", "M", "int", "kf_F", "kf_M", "kf_int"):
            worst[k] = max(worst.get(k, 0.0), max(r[k] for r in rows))
        fo = " ".join(f"{m[k]:5.2f}" for k in keys)
        kf = " ".join(f"{m['kf_' + k]:5.2f}" for k in (*keys, "F_own", "M_own"))
        print(
            f"{name:20s} {m['v'] * 1e3:6.2f} {m['tilt']:6.3f} {m['tilt_max']:6.3f} | "
            f"{'':19s}{fo} | {'':16s}{m['v_kf'] * 1e3:5.2f} {kf}"
        )
    print(
        f"worst log: v {worst['v'] * 1e3:.2f} mm/s (goal 3), tilt {worst['tilt']:.3f}° (0.2); "
        f"FO: F {worst['F']:.2f} (0.5), M {worst['M']:.2f} (0.5), r_int {worst['int']:.3f} (1); "
        f"KF: F {worst['kf_F']:.2f}, M {worst['kf_M']:.2f}, r_int {worst['kf_int']:.3f}"
    )


if __name__ == "__main__":
    main()
