"""Noise benchmark: the plain first-order residual at its best gain vs the project's best
option (Kalman observer with gains from the noise model, noise-based detection, weighted
point force), standard noise profile, against the *unfiltered* MuJoCo truth.

Each run: a standing robot (Talos, G1) pushed at a random reachable point of a random link
(force 10-50 N within 30° of the inward normal, :func:`sample_surface_contacts`), a step or
a sine push (``F (1 − cos 2π f t) / 2``, f ∈ [0.5, 2] Hz) starting at a random time in
[0.2, 3] s and held ``hold`` s. The standard noise profile (DESIGN.md) is added to the logged
measurements. Figures are relative RMS errors over the contact intervals of all runs
(Σ‖e‖² / Σ‖truth‖², pooled): r_int (n joints), r_ext force, r_ext moment; the plain
first-order observer is evaluated at every gain of ``GAINS`` and the best gain per figure
is reported (searched on the same logs, which favours it). The best option also reports the
force at the localized contact (:func:`~contact_residuals.contacts.log_localization.localize_log`,
localization window 150 ms, force window 30 ms, sampled every 10 ms from 50 ms after the
onset; next to it eq. 19 from the same Kalman r_ext), the detection delay of every step push,
and false detections on contact-free logs (60 s by default).

Usage: ``python benchmarks/bench_noise.py [--seeds 3] [--quick]`` or
``contact-residuals benchmark-noise``.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from typing import Any

import numpy as np

from contact_residuals.contacts.detection import DetectorConfig
from contact_residuals.contacts.localizer import ContactLocalizer
from contact_residuals.contacts.log_localization import localize_log
from contact_residuals.contacts.sampling import sample_surface_contacts
from contact_residuals.dynamics.model import RobotModel, load_robot
from contact_residuals.io.log import log_from_dict
from contact_residuals.observers.batch import run_observers
from contact_residuals.observers.kalman import (
    KalmanResidualObserver,
    observer_noise_std,
    run_kalman_observer,
)
from contact_residuals.observers.noise import momentum_noise, standard_noise
from contact_residuals.observers.residual import ResidualObserver

__all__ = ["GAINS", "run_noise_benchmark", "format_table", "time_updates", "main"]

Array = np.ndarray

#: gains searched for the plain first-order observer, 1/s
GAINS = (5.0, 10.0, 15.0, 20.0, 30.0, 40.0, 50.0, 70.0, 100.0)
METRICS = ("r_int", "force", "moment")
#: residual averaging windows (s) of the localization and of the localized force (as
#: ``estimate`` uses them with the Kalman observer), first evaluated sample after the onset
LOC_WINDOW = 0.15
FORCE_WINDOW = 0.03
LOC_START = 0.05


def _standing(robot: RobotModel, duration: float, forces: tuple[Any, ...] = ()) -> Any:
    from contact_residuals.sim import load_scenario

    base = load_scenario("standing")
    return base.with_(
        duration=duration,
        robot=robot.name,
        forces=forces,
        controller=replace(base.controller, torque_limit=False),
    )


def _noisy(log: dict[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    from contact_residuals.sim import STANDARD_NOISE

    out = dict(log)
    for key, sigma in STANDARD_NOISE.items():
        out[key] = log[key] + rng.normal(0.0, sigma, size=np.shape(log[key]))
    return out


def _args(log: dict[str, Any]) -> tuple[Any, ...]:
    keys = ("time", "q", "dq", "base_quaternion", "base_angular_velocity")
    keys2 = ("base_linear_velocity", "tau_motor", "ft_force", "ft_moment")
    return tuple(log[k] for k in (*keys, *keys2))


def _truth(log: dict[str, Any]) -> Array:
    return np.hstack(
        [log["truth_tau_int"], log["truth_ext_moment_base"], log["truth_ext_force_base"]]
    )


def _sq(R: Array, truth: Array, sel: Array, n: int) -> Array:
    """Per metric [Σ‖e‖², Σ‖truth‖²] over the selected samples (3, 2)."""
    out = np.zeros((3, 2))
    for i, (a, b) in enumerate(((0, n), (n + 3, n + 6), (n, n + 3))):
        out[i, 0] = float(((R[sel, a:b] - truth[sel, a:b]) ** 2).sum())
        out[i, 1] = float((truth[sel, a:b] ** 2).sum())
    return out


def _kalman(robot: RobotModel, log: dict[str, Any], ft: list[str]) -> KalmanResidualObserver:
    lg = log_from_dict(log, robot)
    noise = momentum_noise(
        robot, lg.state(0), standard_noise(robot.n, len(ft)), ft, lg.ft_force[0], lg.ft_moment[0]
    )
    return KalmanResidualObserver.from_noise(
        robot, 1e-3, noise, ft_frames=ft, torque_hold="previous"
    )


def _one_push(
    robot: RobotModel,
    loc: ContactLocalizer,
    posed: Any,
    bodies: list[int],
    rng: np.random.Generator,
    kind: str,
    hold: float,
    acc: dict[str, Any],
) -> None:
    from contact_residuals.sim import ForceProfile, ForceSpec, simulate

    c = sample_surface_contacts(loc, posed, rng, 1, bodies=bodies)[0]
    t0 = float(rng.uniform(0.2, 3.0))
    f_world = posed.world_R_base @ c.force_base
    if kind == "step":
        prof = ForceProfile("step", f_world, np.zeros(3), t0=t0, stop=t0 + hold)
    else:
        freq = float(rng.uniform(0.5, 2.0))
        prof = ForceProfile(
            "sine", -0.5 * f_world, 0.5 * f_world, frequency=freq, phase=np.pi / 2,
            start=t0, stop=t0 + hold,
        )  # fmt: skip
    sc = _standing(robot, t0 + hold + 0.3, (ForceSpec(c.link, c.point_link, prof),))
    clean = simulate(sc, robot=robot)
    log = _noisy(clean, rng)
    ft = [str(f) for f in log["ft_frames"]]
    time_ = log["time"]
    sel = (time_ >= t0 - 1e-9) & (time_ < t0 + hold)
    truth = _truth(clean)
    n = robot.n
    for K in GAINS:
        obs = ResidualObserver(robot, 1e-3, K, K, ft_frames=ft, torque_hold="previous")
        acc["fo"][K] += _sq(run_observers(obs, *_args(log)), truth, sel, n)
    kal = _kalman(robot, log, ft)
    Rk, _ = run_kalman_observer(kal, *_args(log))
    acc["best"] += _sq(Rk, truth, sel, n)
    assert kal.noise is not None
    sigma = observer_noise_std(kal, kal.noise, DetectorConfig().smoothing)
    dt = 1e-3
    k_on, k_off = int(round(t0 / dt)), int(round((t0 + hold) / dt))
    samples = np.arange(k_on + int(round(LOC_START / dt)), k_off, 10)
    est = localize_log(
        robot, log, Rk[:, :n], Rk[:, n:], residual_noise=sigma, samples=samples, localizer=loc,
        window=LOC_WINDOW, force_window=FORCE_WINDOW,
    )  # fmt: skip
    flags = est["contact_detected"]
    f_true = clean["truth_contact_forces_world"][samples, 0]
    f_est = np.nan_to_num(est["contact_force_world"][samples], nan=0.0)
    acc["loc_force"] += [float(((f_est - f_true) ** 2).sum()), float((f_true**2).sum())]
    f19 = _eq19_world(log, Rk, samples, n)
    acc["eq19_force"] += [float(((f19 - f_true) ** 2).sum()), 0.0]
    acc["localized"] += [int(np.sum(est["contact_link"][samples] == c.link)), samples.size]
    on = np.flatnonzero(flags & sel)
    if kind == "step":
        acc["delay"].append(float(time_[on[0]] - t0) if on.size else np.inf)
    rise = np.flatnonzero(np.diff(np.concatenate([[False], flags]).astype(np.int8)) == 1)
    acc["false"] += int(np.sum(time_[rise] < t0 - 1e-9)) + int(np.sum(time_[rise] > t0 + hold))


def _eq19_world(log: dict[str, Any], R: Array, samples: Array, n: int) -> Array:
    """Eq. 19 (r_ext force only, rotated to the world) at the samples, for comparison."""
    from contact_residuals.dynamics.spatial import quaternion_to_rotation

    return np.array(
        [quaternion_to_rotation(log["base_quaternion"][k]) @ R[k, n + 3 :] for k in samples]
    )


def _quiet(robot: RobotModel, duration: float, rng: np.random.Generator) -> int:
    """False detections (rising edges) on a contact-free standard-noise log."""
    from contact_residuals.sim import simulate

    clean = simulate(_standing(robot, duration), robot=robot)
    log = _noisy(clean, rng)
    ft = [str(f) for f in log["ft_frames"]]
    kal = _kalman(robot, log, ft)
    Rk, _ = run_kalman_observer(kal, *_args(log))
    assert kal.noise is not None
    sigma = observer_noise_std(kal, kal.noise, DetectorConfig().smoothing)
    n = robot.n
    est = localize_log(
        robot, log, Rk[:, :n], Rk[:, n:], residual_noise=sigma, samples=np.zeros(0, int)
    )
    flags = est["contact_detected"]
    return int(np.sum(np.diff(np.concatenate([[False], flags]).astype(np.int8)) == 1))


def time_updates(robot: RobotModel, rounds: int = 15) -> dict[str, float]:
    """Median µs per streaming update of both observers and of pin.crba + nonLinearEffects,
    interleaved in one run, and the median per-round ratio Kalman / first-order."""
    import pinocchio as pin

    from contact_residuals.dynamics.state import RobotState
    from contact_residuals.experiments.timing import interleaved_times

    frames = [f for f in robot.feet if f]
    k, n = len(frames), robot.n
    rng = np.random.default_rng(0)
    quat = rng.normal(size=4)
    state = RobotState(
        robot.reference_posture() + 0.1 * rng.normal(size=n), rng.normal(size=n),
        quat / np.linalg.norm(quat), rng.normal(size=3), rng.normal(size=3),
    )  # fmt: skip
    fo = ResidualObserver(robot, 1e-3, 50.0, 50.0, ft_frames=frames)
    mn = momentum_noise(robot, state, standard_noise(n, k), frames)
    kal = KalmanResidualObserver.from_noise(robot, 1e-3, mn, ft_frames=frames)
    ft = (np.zeros((k, 3)), np.zeros((k, 3)))
    tau = np.zeros(n)
    pm = robot.pinocchio_model
    pd = pm.createData()
    q, v = robot.pinocchio_configuration(state)
    clock = [0.0, 0.0]

    def upd_fo() -> None:
        clock[0] += 1e-3
        fo.update(state, tau, ft, t=clock[0])

    def upd_kal() -> None:
        clock[1] += 1e-3
        kal.update(state, tau, ft, t=clock[1])

    def crba_nle() -> None:
        pin.crba(pm, pd, q)
        pin.nonLinearEffects(pm, pd, q, v)

    t = interleaved_times({"fo": upd_fo, "kalman": upd_kal, "pin": crba_nle}, rounds=rounds)
    return {
        "first_order_us": float(np.median(t["fo"]) * 1e6),
        "kalman_us": float(np.median(t["kalman"]) * 1e6),
        "crba_nle_us": float(np.median(t["pin"]) * 1e6),
        "kalman_over_first_order": float(np.median(t["kalman"] / t["fo"])),
    }


def run_noise_benchmark(
    robots: tuple[str, ...] = ("talos", "g1"),
    seeds: int = 3,
    quick: bool = False,
    hold: float = 1.0,
    quiet_duration: float = 60.0,
    progress: bool = False,
) -> dict[str, Any]:
    """Run the benchmark (module docstring); returns the figures per robot and pooled."""
    from contact_residuals.sim import simulate

    if quick:
        robots, seeds, quiet_duration, hold = robots[:1], 1, 1.0, 0.5
    results: dict[str, Any] = {"gains": list(GAINS), "robots": {}}
    pooled: dict[str, Any] = _new_acc()
    for name in robots:
        robot = load_robot(name)
        loc = ContactLocalizer(robot)
        log0 = simulate(_standing(robot, 0.002), robot=robot)
        posed = loc.pose_arrays(log0["q"][0], log0["base_quaternion"][0], log0["base_position"][0])
        feet = {robot.frame(f).body for f in robot.feet if f}
        bodies = [int(b) for b in np.flatnonzero(loc.body_ok) if b not in feet]
        acc = _new_acc()
        for seed in range(seeds):
            rng = np.random.default_rng(1000 * seed + 17)
            for kind in ("step", "sine"):
                _one_push(robot, loc, posed, bodies, rng, kind, hold, acc)
                if progress:
                    print(f"{name} seed {seed} {kind} done", file=sys.stderr)
        acc["quiet_false"] = _quiet(robot, quiet_duration, np.random.default_rng(99))
        acc["quiet_duration"] = quiet_duration
        results["robots"][name] = _summary(acc)
        _merge(pooled, acc)
        results["robots"][name]["timing"] = time_updates(robot, rounds=5 if quick else 15)
    results["all"] = _summary(pooled)
    return results


def _new_acc() -> dict[str, Any]:
    return {
        "fo": {K: np.zeros((3, 2)) for K in GAINS},
        "best": np.zeros((3, 2)),
        "loc_force": np.zeros(2),
        "eq19_force": np.zeros(2),
        "localized": np.zeros(2),
        "delay": [],
        "false": 0,
        "quiet_false": 0,
        "quiet_duration": 0.0,
    }


def _merge(a: dict[str, Any], b: dict[str, Any]) -> None:
    for K in GAINS:
        a["fo"][K] += b["fo"][K]
    a["best"] += b["best"]
    a["loc_force"] += b["loc_force"]
    a["eq19_force"] += b["eq19_force"]
    a["localized"] += b["localized"]
    a["delay"] += b["delay"]
    a["false"] += b["false"]
    a["quiet_false"] += b["quiet_false"]
    a["quiet_duration"] += b["quiet_duration"]


def _summary(acc: dict[str, Any]) -> dict[str, Any]:
    fo = {K: np.sqrt(v[:, 0] / np.maximum(v[:, 1], 1e-300)) for K, v in acc["fo"].items()}
    best_fo = {}
    for i, m in enumerate(METRICS):
        K = min(GAINS, key=lambda g: fo[g][i])
        best_fo[m] = {"gain": K, "rel_rms": float(fo[K][i])}
    best = np.sqrt(acc["best"][:, 0] / np.maximum(acc["best"][:, 1], 1e-300))
    delay = np.array(acc["delay"], dtype=float)
    return {
        "first_order_best": best_fo,
        "first_order_by_gain": {str(K): [float(x) for x in fo[K]] for K in GAINS},
        "kalman": {m: float(best[i]) for i, m in enumerate(METRICS)},
        "ratio": {m: float(best[i] / best_fo[m]["rel_rms"]) for i, m in enumerate(METRICS)},
        "localized_force_rel_rms": float(np.sqrt(acc["loc_force"][0] / acc["loc_force"][1])),
        "eq19_force_rel_rms": float(np.sqrt(acc["eq19_force"][0] / acc["loc_force"][1])),
        "localized_link_fraction": float(acc["localized"][0] / max(acc["localized"][1], 1)),
        "detection_delay_ms_median": float(np.median(delay) * 1e3) if delay.size else np.nan,
        "detection_delay_ms_max": float(np.max(delay) * 1e3) if delay.size else np.nan,
        "false_detections_push_logs": int(acc["false"]),
        "false_detections_quiet": int(acc["quiet_false"]),
        "quiet_seconds": float(acc["quiet_duration"]),
    }


def format_table(res: dict[str, Any]) -> str:
    """The side-by-side table of :func:`run_noise_benchmark`'s result."""
    lines = [
        "relative RMS error vs unfiltered truth over the contact intervals (standard noise)",
        f"{'':8} {'metric':8} {'first-order best (K)':>22} {'kalman':>8} {'ratio':>6}",
    ]
    for name, r in [*res["robots"].items(), ("all", res["all"])]:
        if "timing" in r:
            tm = r["timing"]
            lines.append(
                f"{name:8} update: first-order {tm['first_order_us']:.1f} µs, kalman "
                f"{tm['kalman_us']:.1f} µs ({tm['kalman_over_first_order']:.2f} ×), "
                f"pin.crba + nonLinearEffects {tm['crba_nle_us']:.1f} µs"
            )
        for m in METRICS:
            fo = r["first_order_best"][m]
            lines.append(
                f"{name:8} {m:8} {100 * fo['rel_rms']:15.1f} % ({fo['gain']:g})"
                f" {100 * r['kalman'][m]:7.1f} % {r['ratio'][m]:6.2f}"
            )
        lines.append(
            f"{name:8} localized force {100 * r['localized_force_rel_rms']:.1f} % "
            f"(eq. 19 from the Kalman r_ext: {100 * r['eq19_force_rel_rms']:.1f} %), right link "
            f"{100 * r['localized_link_fraction']:.1f} %, step detection delay median / max "
            f"{r['detection_delay_ms_median']:.0f} / {r['detection_delay_ms_max']:.0f} ms, "
            f"false detections {r['false_detections_push_logs']} (push logs), "
            f"{r['false_detections_quiet']} in {r['quiet_seconds']:g} s contact-free"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--json", default="")
    args = parser.parse_args(argv)
    res = run_noise_benchmark(seeds=args.seeds, quick=args.quick, progress=True)
    print(format_table(res))
    if args.json:
        from contact_residuals.io.files import atomic_output

        with atomic_output(args.json) as tmp:
            tmp.write_text(json.dumps(res, indent=2, default=float) + "\n")
    return 0
