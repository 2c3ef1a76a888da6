"""Noise benchmark: the plain first-order residual at its best gain vs the project's best
option (Kalman observer with gains from the noise model, noise-based detection, weighted
point force), with the *given* base state and with the one *estimated* from the IMU, the
encoders and the feet, against the *unfiltered* MuJoCo truth.

Each run: a standing robot (Talos, G1) with the standard IMU (DESIGN.md profile, its own
bias per run) pushed at a random reachable point of a random link (force 10-50 N within 30°
of the inward normal, :func:`sample_surface_contacts`); per seed a step and a sine push
(``F (1 − cos 2π f t) / 2``, f ∈ [0.5, 2] Hz) starting at a random time in [0.2, 3] s and a
step starting in [0.2, 0.25] s (just after the base-state estimator has settled), each held
``hold`` s. The standard noise profile is added to the logged q, q̇, τ, F/T and base
velocities. Two base states: ``given`` (the log's standard-noise one) and ``estimated``
(:func:`~contact_residuals.pipeline.estimated_base.with_base_state` ``"imu"`` on the noisy log,
as ``estimate --base-state imu`` does; its noise model from
:func:`~contact_residuals.pipeline.estimated_base.noise_for_base_state`, detection by
:func:`~contact_residuals.pipeline.estimated_base.detect`). Figures are relative RMS errors over
the contact intervals of all runs (Σ‖e‖² / Σ‖truth‖², pooled): r_int (n joints), r_ext
force, r_ext moment; the plain first-order observer is evaluated at every gain of ``GAINS``
per base state and the best gain per figure is reported (searched on the same logs, which
favours it); ratios are against the first column (first-order, given base state). The
Kalman columns also report the force at the localized contact
(:func:`~contact_residuals.contacts.log_localization.localize_log`, localization window
150 ms, force window 30 ms, sampled every 10 ms from 50 ms after the onset; next to it
eq. 19 from the same Kalman r_ext), the detection delay of every step push, and false
detections on the push logs and on contact-free logs (60 s by default). The "smoothed" lines:
the same Kalman observer's states smoothed over each log (``estimate --smooth``,
:mod:`~contact_residuals.pipeline.smoothing`), its figures and the force at its localized
contact, and the ratio to the causal Kalman estimate.

Usage: ``python benchmarks/bench_noise.py [--seeds 3] [--seed-offset 3] [--quick]
[--cache DIR]`` or ``contact-residuals benchmark-noise``.
"""

from __future__ import annotations

import argparse
import json
import pickle
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from contact_residuals.contacts.detection import DetectorConfig
from contact_residuals.contacts.localizer import ContactLocalizer
from contact_residuals.contacts.log_localization import localize_log
from contact_residuals.contacts.sampling import sample_surface_contacts
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.dynamics.spatial import quaternion_to_rotation
from contact_residuals.io.log import RobotLog, log_from_dict
from contact_residuals.jobs.localization_benchmark import fell, with_standard_noise
from contact_residuals.observers.batch import run_observers
from contact_residuals.observers.kalman import (
    KalmanResidualObserver,
    glr_jumps,
    observer_noise_std,
    run_kalman_observer,
)
from contact_residuals.observers.noise import momentum_noise, standard_noise
from contact_residuals.observers.residual import ResidualObserver
from contact_residuals.pipeline.estimated_base import (
    BASE_STATE_SETTLE_S,
    detect,
    estimator_covariance,
    noise_for_base_state,
    tracker_bandwidth_for,
    with_base_state,
)
from contact_residuals.pipeline.smoothing import SmoothedResiduals, smooth_residuals

__all__ = [
    "GAINS",
    "NoiseTask",
    "noise_task",
    "run_noise_benchmark",
    "format_table",
    "time_updates",
    "main",
]

Array = np.ndarray

#: gains searched for the plain first-order observer, 1/s
GAINS = (5.0, 10.0, 15.0, 20.0, 30.0, 40.0, 50.0, 70.0, 100.0)
METRICS = ("r_int", "force", "moment")
#: pushes per seed: a step and a sine starting in 0.2-3 s, a step starting in 0.2-0.25 s
KINDS = ("step", "sine", "early")
#: base-state variants: the log's standard-noise base state, the IMU-estimated one
VARIANTS = ("given", "estimated")
#: the table's columns: (observer, base state)
COLUMNS = {
    "FO given": ("fo", "given"),
    "FO est.": ("fo", "estimated"),
    "kalman given": ("kalman", "given"),
    "kalman est.": ("kalman", "estimated"),
}
#: residual averaging windows (s) of the localization and of the localized force (as
#: ``estimate`` uses them with the Kalman observer), first evaluated sample after the onset
LOC_WINDOW = 0.15
FORCE_WINDOW = 0.03
LOC_START = 0.05
#: pushes drawn again when the simulated robot falls (then an error)
MAX_REDRAWS = 4


def _standing(
    robot: RobotModel, duration: float, forces: tuple[Any, ...] = (), seed: int = 0
) -> Any:
    """The standing scenario with the standard IMU profile (its own noise stream per seed):
    no other noise (added by :func:`.localization_benchmark.with_standard_noise`, so the
    truth stays unfiltered)."""
    from contact_residuals.sim import load_scenario
    from contact_residuals.sim.scenario import STANDARD_IMU_NOISE, ImuSpec

    base = load_scenario("standing")
    return base.with_(
        duration=duration,
        robot=robot.name,
        forces=forces,
        seed=seed,
        controller=replace(base.controller, torque_limit=False),
        imu=ImuSpec(noise=dict(STANDARD_IMU_NOISE)),
    )


def _simulate(sc: Any, robot: RobotModel, cache: str, key: str) -> dict[str, Any]:
    """MuJoCo run of a scenario, pickled under ``cache`` (a benchmark-run cache) when given."""
    from contact_residuals.sim import simulate

    if not cache:
        return simulate(sc, robot=robot)
    path = Path(cache) / f"{key}.pkl"
    if path.exists():
        with path.open("rb") as fh:
            return dict(pickle.load(fh))
    log = simulate(sc, robot=robot)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    with tmp.open("wb") as fh:
        pickle.dump(log, fh)
    tmp.replace(path)
    return log


def _args(lg: RobotLog) -> tuple[Any, Any, Any, Any, Any, Any, Any, Any, Any]:
    return (
        lg.time, lg.q, lg.dq, lg.base_quaternion, lg.base_angular_velocity,
        lg.base_linear_velocity, lg.tau_motor, lg.ft_force, lg.ft_moment,
    )  # fmt: skip


def _variants(
    robot: RobotModel, log: dict[str, Any]
) -> dict[str, tuple[RobotLog, RobotLog, Any, Any]]:
    """Per base-state variant: (log for the first-order observer, log for the Kalman observer,
    estimator covariance or None, sensor noise) — the given standard-noise base state, and the
    one estimated from the IMU, encoders and feet, as ``estimate --noise standard
    --base-state given|imu`` uses them (the estimate tracked for the first-order observer,
    untracked for the Kalman one: :func:`tracker_bandwidth_for`)."""
    lg = log_from_dict(log, robot)
    nz = standard_noise(robot.n, len(lg.ft_frames))
    fo_lg, _ = with_base_state(robot, lg, "imu", tracker_bandwidth_for("first-order"))
    kal_lg, est = with_base_state(robot, lg, "imu", tracker_bandwidth_for("kalman"))
    cov = estimator_covariance(robot, kal_lg)
    return {
        "given": (lg, lg, None, nz),
        "estimated": (
            fo_lg,
            kal_lg,
            cov,
            noise_for_base_state(nz, est, cov, tracker_bandwidth_for("kalman")),
        ),
    }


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


def _kalman(robot: RobotModel, lg: RobotLog, noise: Any) -> KalmanResidualObserver:
    ft = list(lg.ft_frames)
    mn = momentum_noise(robot, lg.state(0), noise, ft, lg.ft_force[0], lg.ft_moment[0], dt=lg.dt)
    return KalmanResidualObserver.from_noise(robot, lg.dt, mn, ft_frames=ft, torque_hold="previous")


def _detect_localize(
    robot: RobotModel,
    loc: ContactLocalizer,
    lg: RobotLog,
    Rk: Array,
    kal: KalmanResidualObserver,
    cov: Any,
    samples: Array,
    sm: SmoothedResiduals | None = None,
    evidence: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Detection and localization as ``estimate --localize`` does them
    (:func:`~contact_residuals.pipeline.estimated_base.detect`, with the causal run's GLR
    ``evidence``; with ``sm``, on the smoothed residuals Rk as ``estimate --smooth
    --localize``)."""
    assert kal.noise is not None
    sigma = observer_noise_std(kal, kal.noise, DetectorConfig().smoothing)
    settle = BASE_STATE_SETTLE_S if cov is not None else 0.0
    jumps = glr_jumps(kal, evidence) if evidence and sm is None else None
    flags, det = detect(
        robot, lg, Rk, sigma, cov, settle, velocity_bandwidth=tracker_bandwidth_for("kalman"),
        jumps=jumps,
    )  # fmt: skip
    n = robot.n
    kw: dict[str, Any] = {"window": LOC_WINDOW, "force_window": FORCE_WINDOW}
    weights: Any = det
    if sm is not None:
        flags, weights, kw = sm.localization_inputs(lg, flags, det, settle, sigma)
    out = localize_log(
        robot, lg, Rk[:, :n], Rk[:, n:], contact_detected=flags, detector=weights,
        samples=samples, localizer=loc, settle_time=settle, **kw,
    )  # fmt: skip
    return out if sm is None else sm.hold_contacts(robot, lg, out, weights)


def _rises(flags: Array) -> Array:
    return np.flatnonzero(np.diff(np.concatenate([[False], flags]).astype(np.int8)) == 1)


def _one_push(
    robot: RobotModel,
    loc: ContactLocalizer,
    posed: Any,
    bodies: list[int],
    rng: np.random.Generator,
    kind: str,
    hold: float,
    acc: dict[str, Any],
    seed: int,
    cache: str,
) -> None:
    from contact_residuals.sim import ForceProfile, ForceSpec

    for attempt in range(MAX_REDRAWS + 1):
        c = sample_surface_contacts(loc, posed, rng, 1, bodies=bodies)[0]
        t0 = float(rng.uniform(0.2, 0.25) if kind == "early" else rng.uniform(0.2, 3.0))
        f_world = posed.world_R_base @ c.force_base
        if kind != "sine":
            prof = ForceProfile("step", f_world, np.zeros(3), t0=t0, stop=t0 + hold)
        else:
            freq = float(rng.uniform(0.5, 2.0))
            prof = ForceProfile(
                "sine", -0.5 * f_world, 0.5 * f_world, frequency=freq, phase=np.pi / 2,
                start=t0, stop=t0 + hold,
            )  # fmt: skip
        sim_seed = 10 * seed + KINDS.index(kind) + 1000 * attempt
        sc = _standing(robot, t0 + hold + 0.3, (ForceSpec(c.link, c.point_link, prof),), sim_seed)
        clean = _simulate(sc, robot, cache, f"{robot.name}_{sim_seed}_{kind}_{t0:.6f}_{hold:g}")
        fall = fell(clean)
        if fall is None:
            break
        # not "a push on the standing robot" (the PD controller has no balance): drawn again,
        # reported under "falls" as benchmark-localization does
        force = round(float(np.linalg.norm(c.force_base)), 1)
        fall_row = {"kind": kind, "link": c.link, "force_n": force, "time_s": fall}
        acc["given"]["falls"].append(fall_row)
    else:
        raise RuntimeError(f"the simulated {robot.name} fell {MAX_REDRAWS + 1} times in a row")
    log = with_standard_noise(clean, rng)
    time_ = log["time"]
    sel = (time_ >= t0 - 1e-9) & (time_ < t0 + hold)
    truth = _truth(clean)
    n = robot.n
    dt = 1e-3
    k_on, k_off = int(round(t0 / dt)), int(round((t0 + hold) / dt))
    samples = np.arange(k_on + int(round(LOC_START / dt)), k_off, 10)
    f_true = clean["truth_contact_forces_world"][samples, 0]
    for name, (fo_lg, lg, cov, noise) in _variants(robot, log).items():
        a = acc[name]
        for K in GAINS:
            obs = ResidualObserver(
                robot, dt, K, K, ft_frames=list(lg.ft_frames), torque_hold="previous"
            )
            a["fo"][K] += _sq(run_observers(obs, *_args(fo_lg)), truth, sel, n)
        kal = _kalman(robot, lg, noise)
        ev: dict[str, Any] = {}
        sm = smooth_residuals(kal, lg, evidence=ev)  # the causal run, then its smoothing
        Rk = sm.causal
        a["best"] += _sq(Rk, truth, sel, n)
        a["smoothed"] += _sq(sm.R, truth, sel, n)
        est_s = _detect_localize(robot, loc, lg, sm.R, kal, cov, samples, sm)
        f_s = np.nan_to_num(est_s["contact_force_world"][samples], nan=0.0)
        a["loc_force_smoothed"] += [float(((f_s - f_true) ** 2).sum()), float((f_true**2).sum())]
        est = _detect_localize(robot, loc, lg, Rk, kal, cov, samples, evidence=ev)
        flags = est["contact_detected"]
        f_est = np.nan_to_num(est["contact_force_world"][samples], nan=0.0)
        a["loc_force"] += [float(((f_est - f_true) ** 2).sum()), float((f_true**2).sum())]
        f19 = np.array(
            [quaternion_to_rotation(lg.base_quaternion[k]) @ Rk[k, n + 3 :] for k in samples]
        )
        a["eq19_force"] += [float(((f19 - f_true) ** 2).sum()), 0.0]
        a["localized"] += [int(np.sum(est["contact_link"][samples] == c.link)), samples.size]
        on = np.flatnonzero(flags & sel)
        if kind != "sine":
            delay = float(time_[on[0]] - t0) if on.size else np.inf
            a["delay"].append(delay)
            if kind == "early":
                a["delay_early"].append(delay)
        rise = time_[_rises(flags)]
        a["false"] += int(np.sum(rise < t0 - 1e-9)) + int(np.sum(rise > t0 + hold))


def _quiet(
    robot: RobotModel,
    loc: ContactLocalizer,
    duration: float,
    rng: np.random.Generator,
    cache: str,
    acc: dict[str, Any],
) -> None:
    """False detections (rising edges) on a contact-free standard-noise log, per variant."""
    sc = _standing(robot, duration, seed=99)
    clean = _simulate(sc, robot, cache, f"{robot.name}_quiet_{duration:g}")
    log = with_standard_noise(clean, rng)
    for name, (_, lg, cov, noise) in _variants(robot, log).items():
        kal = _kalman(robot, lg, noise)
        ev: dict[str, Any] = {}
        Rk, _ = run_kalman_observer(kal, *_args(lg), evidence=ev)
        est = _detect_localize(robot, loc, lg, Rk, kal, cov, np.zeros(0, int), evidence=ev)
        acc[name]["quiet_false"] += int(_rises(est["contact_detected"]).size)
        acc[name]["quiet_duration"] += duration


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


@dataclass(frozen=True)
class NoiseTask:
    """One task of the benchmark: a seed's three pushes on one robot (``seed``), or the
    robot's contact-free log (``seed`` None, ``quiet_duration`` s). Its random streams are
    its own (per seed, and 99 for the contact-free log), as in a serial run."""

    robot: str
    seed: int | None
    hold: float
    quiet_duration: float
    cache: str


_SETUP: dict[str, tuple[RobotModel, ContactLocalizer, Any, list[int]]] = {}


def _setup(name: str) -> tuple[RobotModel, ContactLocalizer, Any, list[int]]:
    """The robot, its localizer, its standing pose and the bodies pushed, once per process."""
    from contact_residuals.jobs.cluster import cached_robot
    from contact_residuals.sim import simulate

    if name not in _SETUP:
        robot = cached_robot(name)
        loc = ContactLocalizer(robot)
        log0 = simulate(_standing(robot, 0.002), robot=robot)
        posed = loc.pose_arrays(log0["q"][0], log0["base_quaternion"][0], log0["base_position"][0])
        feet = {robot.frame(f).body for f in robot.feet if f}
        bodies = [int(b) for b in np.flatnonzero(loc.body_ok) if b not in feet]
        _SETUP[name] = (robot, loc, posed, bodies)
    return _SETUP[name]


def noise_task(task: NoiseTask) -> dict[str, Any]:
    """The accumulated sums of one task (a Dask task, or called in turn by a serial run)."""
    robot, loc, posed, bodies = _setup(task.robot)
    acc = _new_acc()
    if task.seed is None:
        _quiet(robot, loc, task.quiet_duration, np.random.default_rng(99), task.cache, acc)
        return acc
    rng = np.random.default_rng(1000 * task.seed + 17)
    for kind in KINDS:
        _one_push(robot, loc, posed, bodies, rng, kind, task.hold, acc, task.seed, task.cache)
    return acc


def run_noise_benchmark(
    robots: tuple[str, ...] = ("talos", "g1"),
    seeds: int = 3,
    quick: bool = False,
    hold: float = 1.0,
    quiet_duration: float = 60.0,
    progress: bool = False,
    seed_offset: int = 0,
    cache: str = "",
    scheduler: str | None = None,
    workers: int | None = None,
) -> dict[str, Any]:
    """Run the benchmark (module docstring); returns the figures per robot and pooled.

    Args:
        robots: bundled robot names; seeds: seeds per robot (three pushes each).
        quick: one robot, one seed, 0.5 s pushes, 1 s contact-free log (tests).
        hold: push duration (s); quiet_duration: contact-free log per robot (s).
        progress: report each task on stderr.
        seed_offset: first seed (held-out seeds: e.g. 3 after tuning on 0-2).
        cache: directory for the simulated logs (reused by later runs), "" for none.
        scheduler: None (the tasks one after the other here), ``"local"`` (a Dask
            LocalCluster of ``workers`` processes) or a Dask scheduler address: one task per
            robot and seed and one per contact-free log, summed in the same order (the
            figures are the same); the update timings run here, after them.
        workers: worker processes of the LocalCluster.
    """
    from contact_residuals.jobs.cluster import run_jobs

    if quick:
        robots, seeds, quiet_duration, hold = robots[:1], 1, 1.0, 0.5
    seed_list = list(range(seed_offset, seed_offset + seeds))
    results: dict[str, Any] = {"gains": list(GAINS), "seeds": seed_list, "robots": {}}
    tasks = [
        NoiseTask(name, seed, hold, quiet_duration, cache)
        for name in robots
        for seed in [*seed_list, None]
    ]

    def report(i: int) -> None:
        t = tasks[i]
        what = f"seed {t.seed}" if t.seed is not None else "contact-free log"
        print(f"{t.robot} {what} done", file=sys.stderr)

    sums = run_jobs(
        noise_task, tasks, scheduler, workers, robots[0] if robots else None,
        on_done=report if progress else None,
    )  # fmt: skip
    pooled = _new_acc()
    for name in robots:
        acc = _new_acc()
        for task, part in zip(tasks, sums, strict=True):
            if task.robot == name:
                _merge(acc, part)
        results["robots"][name] = _summary(acc)
        _merge(pooled, acc)
        robot = _setup(name)[0]
        results["robots"][name]["timing"] = time_updates(robot, rounds=5 if quick else 15)
    results["all"] = _summary(pooled)
    return results


def _new_variant() -> dict[str, Any]:
    return {
        "fo": {K: np.zeros((3, 2)) for K in GAINS},
        "best": np.zeros((3, 2)),
        "smoothed": np.zeros((3, 2)),
        "loc_force": np.zeros(2),
        "loc_force_smoothed": np.zeros(2),
        "eq19_force": np.zeros(2),
        "localized": np.zeros(2),
        "delay": [],
        "delay_early": [],
        "falls": [],
        "false": 0,
        "quiet_false": 0,
        "quiet_duration": 0.0,
    }


def _new_acc() -> dict[str, Any]:
    return {v: _new_variant() for v in VARIANTS}


def _merge(acc: dict[str, Any], other: dict[str, Any]) -> None:
    for v in VARIANTS:
        a, b = acc[v], other[v]
        for K in GAINS:
            a["fo"][K] += b["fo"][K]
        for key in ("best", "smoothed", "loc_force", "loc_force_smoothed", "eq19_force",
                    "localized"):  # fmt: skip
            a[key] += b[key]
        for key in ("delay", "delay_early", "falls", "false", "quiet_false", "quiet_duration"):
            a[key] += b[key]


def _rel(v: Array) -> Array:
    return np.asarray(np.sqrt(v[..., 0] / np.maximum(v[..., 1], 1e-300)), dtype=float)


def _variant_summary(a: dict[str, Any]) -> dict[str, Any]:
    fo = {K: _rel(v) for K, v in a["fo"].items()}
    best_fo = {}
    for i, m in enumerate(METRICS):
        K = min(GAINS, key=lambda g: fo[g][i])
        best_fo[m] = {"gain": K, "rel_rms": float(fo[K][i])}
    best = _rel(a["best"])
    smoothed = _rel(a["smoothed"])
    delay = np.array(a["delay"], dtype=float)
    early = np.array(a["delay_early"], dtype=float)

    def ms(x: Array, f: Any) -> float:
        return float(f(x) * 1e3) if x.size else float("nan")

    return {
        "first_order_best": best_fo,
        "first_order_by_gain": {str(K): [float(x) for x in fo[K]] for K in GAINS},
        "kalman": {m: float(best[i]) for i, m in enumerate(METRICS)},
        "smoothed": {m: float(smoothed[i]) for i, m in enumerate(METRICS)},
        "localized_force_smoothed_rel_rms": float(
            np.sqrt(a["loc_force_smoothed"][0] / max(a["loc_force_smoothed"][1], 1e-300))
        ),
        "localized_force_rel_rms": float(np.sqrt(a["loc_force"][0] / a["loc_force"][1])),
        "eq19_force_rel_rms": float(np.sqrt(a["eq19_force"][0] / a["loc_force"][1])),
        "localized_link_fraction": float(a["localized"][0] / max(a["localized"][1], 1)),
        "detection_delay_ms_median": ms(delay, np.median),
        "detection_delay_ms_max": ms(delay, np.max),
        "early_push_delay_ms_max": ms(early, np.max),
        "step_pushes": int(delay.size),
        "false_detections_push_logs": int(a["false"]),
        "false_detections_quiet": int(a["quiet_false"]),
        "quiet_seconds": float(a["quiet_duration"]),
        "falls": list(a["falls"]),
    }


def _summary(acc: dict[str, Any]) -> dict[str, Any]:
    """Figures per variant; ``ratio``: each option over the plain first-order observer at its
    best gain on the given base state (the first column)."""
    out: dict[str, Any] = {v: _variant_summary(acc[v]) for v in VARIANTS}
    ref = out["given"]["first_order_best"]
    out["ratio"] = {
        col: {
            m: float(
                (out[v]["first_order_best"][m]["rel_rms"] if kind == "fo" else out[v]["kalman"][m])
                / ref[m]["rel_rms"]
            )
            for m in METRICS
        }
        for col, (kind, v) in COLUMNS.items()
    }
    return out


def format_table(res: dict[str, Any]) -> str:
    """The side-by-side table of :func:`run_noise_benchmark`'s result."""
    seeds = res.get("seeds", [])
    lines = [
        "relative RMS error vs unfiltered truth over the contact intervals (standard noise, "
        f"standard IMU; seeds {seeds[0]}-{seeds[-1]})"
        if seeds
        else "",
        "base state: given = the log's standard-noise base state; est. = estimated from the "
        "IMU, encoders and feet (InEKF); (K) = the first-order gain searched per figure",
        f"{'':6} {'metric':7} {'FO given (K)':>15} {'FO est. (K)':>15} {'kalman given':>13}"
        f" {'kalman est.':>12}   ratios vs FO given: {' / '.join(list(COLUMNS)[1:])}",
    ]
    for name, r in [*res["robots"].items(), ("all", res["all"])]:
        if "timing" in r:
            tm = r["timing"]
            lines.append(
                f"{name:6} update: first-order {tm['first_order_us']:.1f} µs, kalman "
                f"{tm['kalman_us']:.1f} µs ({tm['kalman_over_first_order']:.2f} ×), "
                f"pin.crba + nonLinearEffects {tm['crba_nle_us']:.1f} µs"
            )
        g, e = r["given"], r["estimated"]
        for m in METRICS:
            fg, fe = g["first_order_best"][m], e["first_order_best"][m]
            rat = " / ".join(f"{r['ratio'][c][m]:.2f}" for c in list(COLUMNS)[1:])
            lines.append(
                f"{name:6} {m:7} {100 * fg['rel_rms']:8.1f} % ({fg['gain']:3g})"
                f" {100 * fe['rel_rms']:8.1f} % ({fe['gain']:3g})"
                f" {100 * g['kalman'][m]:11.1f} % {100 * e['kalman'][m]:10.1f} %   {rat}"
            )
        for v, lab in (("given", "given"), ("estimated", "est.")):
            x = r[v]
            lines.append(
                f"{name:6} kalman {lab:5}: localized force {100 * x['localized_force_rel_rms']:.1f}"
                f" % (eq. 19: {100 * x['eq19_force_rel_rms']:.1f} %), right link "
                f"{100 * x['localized_link_fraction']:.1f} %, step delay median / max "
                f"{x['detection_delay_ms_median']:.0f} / {x['detection_delay_ms_max']:.0f} ms "
                f"(pushes at 0.2-0.25 s: max {x['early_push_delay_ms_max']:.0f} ms), false "
                f"detections {x['false_detections_push_logs']} (push logs), "
                f"{x['false_detections_quiet']} in {x['quiet_seconds']:g} s contact-free"
            )
        for v, lab in (("given", "given"), ("estimated", "est.")):
            x = r[v]
            sm_, ka = x["smoothed"], x["kalman"]
            lines.append(
                f"{name:6} smoothed {lab:5}: "
                + ", ".join(
                    f"{m} {100 * sm_[m]:.1f} % ({sm_[m] / ka[m]:.2f} × causal)" for m in METRICS
                )
                + f"; localized force {100 * x['localized_force_smoothed_rel_rms']:.1f} %"
            )
        if r["given"]["falls"]:
            falls = ", ".join(f"{f['force_n']:g} N on {f['link']}" for f in r["given"]["falls"])
            lines.append(f"{name:6} pushes drawn again because the robot fell: {falls}")
    return "\n".join(line for line in lines if line)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, choices=range(1, 1000), default=3, metavar="N")
    parser.add_argument("--seed-offset", type=int, default=0, help="first seed (held-out: 3)")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--cache", default="", help="directory caching the simulated logs")
    parser.add_argument("--scheduler", default=None, help="local or a Dask scheduler address")
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--json", default="")
    args = parser.parse_args(argv)
    res = run_noise_benchmark(
        seeds=args.seeds, quick=args.quick, progress=True, seed_offset=args.seed_offset,
        cache=args.cache, scheduler=args.scheduler, workers=args.workers,
    )  # fmt: skip
    print(format_table(res))
    if args.json:
        from contact_residuals.io.files import atomic_output

        with atomic_output(args.json) as tmp:
            tmp.write_text(json.dumps(res, indent=2, default=float) + "\n")
    return 0
