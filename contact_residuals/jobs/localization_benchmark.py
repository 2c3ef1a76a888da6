"""Monte-Carlo benchmark of contact detection and localization (paper §VI) in MuJoCo.

Random single contacts on the standing robot (random link, random reachable point on its
collision surface, force 10-50 N — 8-20 N on G1 and iCub, :data:`PUSH_FORCES` — within 30°
of the inward normal, held for ``hold`` s), each
separated by a quiet gap, simulated sequentially in long MuJoCo runs (chunks of
``chunk`` contacts, the robot re-standing at each chunk start, the first push at a random
time in 0.2-1 s); residuals from the Kalman observer with the standard-noise model on the
noisy logs and the first-order one (K = 50 s⁻¹) on the noise-free ones, detection with
thresholds from the propagated noise (no contact-free window) and localization from
:func:`~contact_residuals.contacts.log_localization.localize_log`. The same runs are
evaluated noise-free and with the standard noise profile of DESIGN.md added to the logged
measurements (the controller ran on the true state). Then random pairs of simultaneous
contacts are localized with :meth:`ContactLocalizer.localize_pair`.

The feet (the bodies carrying the sole frames) are excluded from the random links: they
stand on the floor, and a real ankle F/T sensor would see forces on them. The joint
controller is not clipped at the URDF effort limits (a 50 N push on a Talos gripper finger
needs more than its 1 N·m motor: clipped, the gripper is overpowered and spins). A random
point is kept only when a pusher can reach it (see :func:`sample_surface_contacts`). Runs
in which the robot fell (base 5 cm lower or tilted by 10°) are replaced by new pushes and
listed under ``falls``. Pairs are reported also split by identifiability: with fewer than 4
joints on one contact's chain and not on the other's, the residuals give fewer equations
(6 + that count) than the 10 unknowns of two point forces.

With ``--base-state imu`` the robot's IMU is simulated with the standard IMU profile and
the residuals use the base state estimated from it, the encoders and the feet, as
``estimate --noise standard --base-state imu`` does (initial yaw and horizontal position,
unobservable, from the simulator's; the first push of a run at 0.5-1.3 s, after the
estimator's settle and convergence). Only the standard-noise figures are computed then
(``standard_noise``: on the estimate, errors against the simulator's truth in the world
frame and, ``*_base_frame``, in the base frame; ``standard_noise_given_base``: the given
base state on the same logs), with the estimate's base pose error and the pushes missed by
3 cm.

A robot without foot F/T (Go2, ANYmal C, Solo12, B1-Z1: its logs have no ``ft_*`` keys) is
pushed with 5-20 % of its weight and evaluated on the whole ``estimate --noise standard
--localize`` (the feet known contacts with estimated reactions, issue 22), with the standard
noise and the given base state only.

Usage: ``python benchmarks/bench_localization.py [--contacts 1000] [--pairs 200] [--seed 0]
[--base-state given|imu]`` or ``contact-residuals benchmark-localization``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from contact_residuals.contacts.localizer import ContactLocalizer
from contact_residuals.contacts.log_localization import localize_log
from contact_residuals.contacts.sampling import (
    SampledContact,
    identifiable,
    sample_surface_contacts,
)
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.errors import ContactResidualsError
from contact_residuals.jobs.localization_imu import (
    base_arrays,
    base_frame_rows,
    estimated_residuals,
    push_details,
)
from contact_residuals.observers.batch import run_observers
from contact_residuals.observers.residual import ResidualObserver

Array = np.ndarray


__all__ = [
    "BASE_STATES",
    "PushRun",
    "push_run",
    "IMU_FIRST_PUSH_S",
    "identifiable",
    "fell",
    "with_standard_noise",
    "time_queries",
    "run_localization_benchmark",
    "slowest_detections",
    "push_forces",
    "PUSH_FORCES",
    "main",
]


#: base state of the residuals: the simulator's (noisy when the measurements are) or estimated
#: from the IMU, encoders and feet (``estimate --base-state imu``)
BASE_STATES = ("given", "imu")
#: earliest first push with an estimated base state (s): the estimator's settle
#: (BASE_STATE_SETTLE_S, 0.2 s) plus its convergence (accelerometer bias, 0.1-0.3 s)
IMU_FIRST_PUSH_S = 0.5
#: the evaluations of a run with the given base state: the noise-free logs, the noisy ones
EVALUATIONS = ("noise_free", "standard_noise")


#: push magnitudes (N) per robot: the issue-25 ranges (10-50 N on Talos; 8-20 N on the
#: 28-35 kg G1 and iCub: 20 N held 0.8 s at the shoulder leaves a PD-standing G1 upright,
#: 44 N topples it); other robots: the default
PUSH_FORCES: dict[str, tuple[float, float]] = {"g1": (8.0, 20.0), "icub": (8.0, 20.0)}
DEFAULT_PUSH_FORCE = (10.0, 50.0)


_INITIAL: dict[int, tuple[Array, Array, Array]] = {}


def _sim_chunk(
    robot: RobotModel,
    loc: ContactLocalizer,
    rng: np.random.Generator,
    count: int,
    pairs: bool,
    hold: float,
    gap: float,
    calibration: float,
    bodies: list[int],
    imu_seed: int | None = None,
    force_range: tuple[float, float] = DEFAULT_PUSH_FORCE,
) -> tuple[dict[str, Any], list[list[SampledContact]], list[float], list[bool]]:
    """One MuJoCo run with ``count`` sequential pushes (single or pairs); with ``imu_seed``
    the robot's IMU (its default frame) carries the standard IMU profile drawn from that
    seed, the given base state kept in the log (initial yaw / position, truth)."""
    from contact_residuals.sim import ForceProfile, ForceSpec, load_scenario, simulate
    from contact_residuals.sim.scenario import STANDARD_IMU_NOISE

    base = load_scenario("standing")
    # No clipping at the URDF effort limits: a 50 N push on a Talos gripper finger needs up
    # to 2.5 N·m of its 1 N·m motor (a wrist push 7.5 of 6.6 N·m); clipped, the pushed
    # gripper or wrist is overpowered and spins at up to 60 rad/s (the simulator has no
    # joint stops), which is not a push held on the standing robot.
    base = base.with_(
        duration=0.002,
        robot=robot.name,
        controller=replace(base.controller, torque_limit=False),
    )
    if imu_seed is not None:
        # the scenario seed draws only the noise (the IMU's own stream: no other noise here)
        imu = replace(base.imu, noise=dict(STANDARD_IMU_NOISE), base_state=True)
        base = base.with_(imu=imu, seed=imu_seed)
    key = id(robot)
    if key not in _INITIAL:
        log0 = simulate(base, robot=robot)
        _INITIAL[key] = (log0["q"][0], log0["base_quaternion"][0], log0["base_position"][0])
    posed = loc.pose_arrays(*_INITIAL[key])
    events: list[list[SampledContact]] = []
    onsets: list[float] = []
    ident: list[bool] = []
    specs = []
    t = calibration
    for _ in range(count):
        cs = sample_surface_contacts(
            loc, posed, rng, 2 if pairs else 1, bodies=bodies, force_range=force_range
        )
        while pairs and cs[0].body == cs[1].body:
            cs = sample_surface_contacts(loc, posed, rng, 2, bodies=bodies, force_range=force_range)
        for c in cs:
            f_world = posed.world_R_base @ c.force_base
            prof = ForceProfile("step", f_world, np.zeros(3), t0=t, stop=t + hold)
            specs.append(ForceSpec(c.link, c.point_link, prof))
        events.append(cs)
        ident.append(all(identifiable(loc, posed, c) for c in cs))
        onsets.append(t)
        t += hold + gap
    sc = base.with_(duration=t, forces=tuple(specs))
    return simulate(sc, robot=robot), events, onsets, ident


def fell(log: dict[str, Any], drop: float = 0.05, tilt_deg: float = 10.0) -> float | None:
    """Time at which the simulated robot stopped standing (its base more than ``drop`` below
    its starting height or tilted by more than ``tilt_deg``), None if it stood throughout."""
    z = np.asarray(log["base_position"])[:, 2]
    quat = np.asarray(log["base_quaternion"])  # (x, y, z, w): tilt of the base z axis
    x, y = quat[:, 0], quat[:, 1]
    cos_tilt = 1.0 - 2.0 * (x * x + y * y)
    bad = (z < z[0] - drop) | (cos_tilt < np.cos(np.radians(tilt_deg)))
    if not bad.any():
        return None
    return float(np.asarray(log["time"])[int(np.argmax(bad))])


def with_standard_noise(log: dict[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """A copy of a simulated log with the standard noise profile (DESIGN.md) added to the
    logged measurements (the truth keys untouched)."""
    from contact_residuals.sim import STANDARD_NOISE

    out = dict(log)
    for key, sigma in STANDARD_NOISE.items():
        if key in log:  # a robot without foot F/T logs no ft_* keys
            out[key] = log[key] + rng.normal(0.0, sigma, size=np.shape(log[key]))
    return out


def _residuals(
    robot: RobotModel, log: dict[str, Any], noisy: bool
) -> tuple[Array, Array, Array, tuple[Array, Array, float] | None]:
    """r_int, r_ext, the propagated noise std of the smoothed residuals (detection) and the
    GLR detection evidence (None for the first-order one): the Kalman observer with the
    standard-noise model on noisy logs, the first-order one (K = 50 s⁻¹, zero noise:
    thresholds at the model-error floor) on noise-free logs."""
    from contact_residuals.contacts.detection import DetectorConfig
    from contact_residuals.io.log import log_from_dict
    from contact_residuals.observers.kalman import (
        KalmanResidualObserver,
        glr_jumps,
        observer_noise_std,
        run_kalman_observer,
    )
    from contact_residuals.observers.noise import (
        momentum_noise,
        noise_from_mapping,
        standard_noise,
    )

    ft = [str(f) for f in log["ft_frames"]]
    lg = log_from_dict(log, robot)
    nz = (
        standard_noise(robot.n, len(ft)) if noisy else noise_from_mapping({}, robot.joint_names, ft)
    )
    mn = momentum_noise(robot, lg.state(0), nz, ft, lg.ft_force[0], lg.ft_moment[0])
    dt = float(np.median(np.diff(log["time"])))
    keys = ("time", "q", "dq", "base_quaternion", "base_angular_velocity")
    keys2 = ("base_linear_velocity", "tau_motor", "ft_force", "ft_moment")
    arrays = [log[k] for k in (*keys, *keys2)]
    obs: ResidualObserver | KalmanResidualObserver
    jumps = None
    if noisy:
        obs = KalmanResidualObserver.from_noise(robot, dt, mn, ft_frames=ft, torque_hold="previous")
        ev: dict[str, Any] = {}
        R = run_kalman_observer(obs, *arrays, evidence=ev)[0]  # type: ignore[misc]
        jumps = glr_jumps(obs, ev)
    else:
        obs = ResidualObserver(robot, dt, 50.0, 50.0, ft_frames=ft, torque_hold="previous")
        R = run_observers(obs, *arrays)  # type: ignore[misc]
    sigma = observer_noise_std(obs, mn, DetectorConfig().smoothing)
    return R[:, : robot.n], R[:, robot.n :], sigma, jumps


def _true_point_world(
    robot: RobotModel, loc: ContactLocalizer, log: dict[str, Any], k: int, c: SampledContact
) -> Array:
    posed = loc.pose_arrays(log["q"][k], log["base_quaternion"][k], log["base_position"][k])
    fr = robot.frame(c.link)
    pb = fr.body_R_frame @ c.point_link + fr.body_p_frame
    return posed.to_world(posed.body_R[fr.body] @ pb + posed.body_p[fr.body])


def _evaluate_single(
    robot: RobotModel,
    loc: ContactLocalizer,
    clean: dict[str, Any],
    log: dict[str, Any],
    events: list[list[SampledContact]],
    onsets: list[float],
    hold: float,
    gap: float,
    window: float,
    base_state: str = "given",
    details: bool = False,
) -> dict[str, list[Any]]:
    """Per push: error (m, world), link/body right, force error (N, world), detection delay
    (s), false detections before it; with ``details`` also its onset (s) and, on an
    estimated base state (``base_state="imu"``), the error in the base frame and the
    estimate's base position / rotation error at the evaluated sample."""
    time_ = log["time"]
    dt = float(np.median(np.diff(time_)))
    used: Any = log
    extra: dict[str, Any] = {}
    if base_state == "imu":
        from contact_residuals.pipeline.estimated_base import BASE_STATE_SETTLE_S

        used, ri, re, sigma, flags0, det = estimated_residuals(robot, log, log is not clean)
        extra = {"contact_detected": flags0, "detector": det, "settle_time": BASE_STATE_SETTLE_S}
    elif has_foot_ft(robot):
        ri, re, sigma, jumps = _residuals(robot, log, log is not clean)
        extra = {"jumps": jumps}
    ends = [int(round((t0 + hold) / dt)) - 1 for t0 in onsets]
    t_q0 = time.perf_counter()
    if has_foot_ft(robot) or base_state == "imu":
        est = localize_log(
            robot, used, ri, re, window=window, samples=ends, localizer=loc,
            residual_noise=sigma, **extra,
        )  # fmt: skip
    else:  # the whole estimate, the feet's reactions estimated (timed with its residuals)
        est = _estimate_feet(robot, log)
    t_total = time.perf_counter() - t_q0
    flags = est["contact_detected"]
    keys = ("err", "link", "body", "ferr", "delay", "fd", "push_link", "push_force")
    rows: dict[str, list[Any]] = {k: [] for k in keys}
    rows["t_batch"] = [t_total / max(len(ends), 1)]
    rise = np.flatnonzero(np.diff(np.concatenate([[False], flags]).astype(np.int8)) == 1)
    for i, (cs, t0, k) in enumerate(zip(events, onsets, ends, strict=True)):
        c = cs[0]
        p_true = _true_point_world(robot, loc, clean, k, c)
        p_est = est["contact_point_world"][k]
        rows["err"].append(
            float(np.linalg.norm(p_est - p_true)) if np.all(np.isfinite(p_est)) else np.inf
        )
        rows["link"].append(est["contact_link"][k] == c.link)
        rows["body"].append(int(est["contact_body"][k]) == c.body)
        f_true = clean["truth_contact_forces_world"][k, i]
        f_est = est["contact_force_world"][k]
        rows["ferr"].append(
            float(np.linalg.norm(f_est - f_true)) if np.all(np.isfinite(f_est)) else np.inf
        )
        rows["push_link"].append(c.link)
        rows["push_force"].append(float(np.linalg.norm(c.force_base)))
        on = np.flatnonzero(flags & (time_ >= t0 - 1e-9) & (time_ < t0 + hold))
        rows["delay"].append(float(time_[on[0]] - t0) if on.size else np.nan)
        # false detections: rising edges in the quiet part before the push
        quiet0 = t0 - gap + 0.25 if i > 0 else 0.1
        rows["fd"].append(int(np.sum((time_[rise] >= quiet0) & (time_[rise] < t0 - 1e-9))))
        if details:
            rows.setdefault("t0", []).append(float(t0))
            # rising edges in the 0.25 s after the previous push's release (not counted
            # above: the sway after a release)
            rel = np.sum((time_[rise] >= t0 - gap - 1e-9) & (time_[rise] < quiet0)) if i else 0
            rows.setdefault("fd_release", []).append(int(rel))
            # every rising edge between the previous release (the log's start) and the push:
            # its time after that release
            start = t0 - gap if i else 0.0
            between = time_[rise][(time_[rise] >= start - 1e-9) & (time_[rise] < t0 - 1e-9)]
            rows.setdefault("fd_after", []).append([float(x - start) for x in between])
            rows.setdefault("first", []).append(i == 0)
        if base_state == "imu":
            base_frame_rows(rows, clean, used, k, p_true, p_est)
    return rows


def _evaluate_pairs(
    robot: RobotModel,
    loc: ContactLocalizer,
    clean: dict[str, Any],
    log: dict[str, Any],
    events: list[list[SampledContact]],
    onsets: list[float],
    hold: float,
    window: float,
    base_state: str = "given",
) -> dict[str, list[Any]]:
    from contact_residuals.contacts.detection import ContactDetector

    time_ = log["time"]
    dt = float(np.median(np.diff(time_)))
    used: Any = log
    if base_state == "imu":
        used, ri, re, sigma, _, det = estimated_residuals(robot, log, log is not clean)
    else:
        ri, re, sigma, _ = _residuals(robot, log, log is not clean)
        det = ContactDetector.from_noise(sigma)
    q_used, quat_used, pos_used = base_arrays(used)
    X = np.hstack([ri, re])
    m = max(1, int(round(window / dt)))
    noise = np.maximum(det.sigma * np.sqrt(det.config.smoothing / m), 1e-6)
    rows: dict[str, list[Any]] = {"ok": [], "err": [], "bodies": [], "t": [], "determined": []}
    anc = robot.ancestors
    for cs, t0 in zip(events, onsets, strict=True):
        k = int(round((t0 + hold) / dt)) - 1
        xm = X[k - m + 1 : k + 1].mean(axis=0) - det.bias
        posed = loc.pose_arrays(q_used[k], quat_used[k], pos_used[k])
        tq = time.perf_counter()
        res = loc.localize_pair(posed, xm[: robot.n], xm[robot.n :], noise)
        rows["t"].append(time.perf_counter() - tq)
        truth = [_true_point_world(robot, loc, clean, k, c) for c in cs]
        # ≥ 4 joints on one chain and not the other: 6 + 4 equations for 10 unknowns
        rows["determined"].append(int(np.sum(anc[cs[0].body] ^ anc[cs[1].body])) >= 4)
        if not res.localized:
            rows["ok"].append(False)
            rows["err"].append(np.inf)
            rows["bodies"].append(False)
            continue
        P = res.points_world
        e1 = max(np.linalg.norm(P[0] - truth[0]), np.linalg.norm(P[1] - truth[1]))
        e2 = max(np.linalg.norm(P[0] - truth[1]), np.linalg.norm(P[1] - truth[0]))
        err = min(e1, e2)
        rows["err"].append(float(err))
        rows["ok"].append(bool(err < 0.05))
        rows["bodies"].append({int(res.bodies[0]), int(res.bodies[1])} == {cs[0].body, cs[1].body})
    return rows


def _summary_single(rows: dict[str, list[Any]]) -> dict[str, Any]:
    err = np.array(rows["err"])
    ferr = np.array(rows["ferr"])
    delay = np.array(rows["delay"])
    ident = np.array(rows["ident"], dtype=bool)
    return {
        "n": int(err.size),
        "identifiable_fraction": float(np.mean(ident)),
        "within_2cm_identifiable": float(np.mean(err[ident] < 0.02)) if ident.any() else np.nan,
        "within_3cm_identifiable": float(np.mean(err[ident] < 0.03)) if ident.any() else np.nan,
        "within_2cm": float(np.mean(err < 0.02)),
        "within_3cm": float(np.mean(err < 0.03)),
        "within_5cm": float(np.mean(err < 0.05)),
        "correct_link": float(np.mean(rows["link"])),
        "correct_body": float(np.mean(rows["body"])),
        "median_error_m": float(np.median(err)),
        "median_force_error_N": float(np.median(ferr)),
        "detected": float(np.mean(np.isfinite(delay))),
        "median_delay_s": float(np.nanmedian(delay)) if np.isfinite(delay).any() else np.nan,
        "max_delay_s": float(np.nanmax(delay)) if np.isfinite(delay).any() else np.nan,
        "p95_delay_s": float(np.nanpercentile(delay, 95)) if np.isfinite(delay).any() else np.nan,
        # the issue-25 goal: every push of >= 10 N detected within 30 ms (missed ones count)
        "over_30ms_10N": int(
            np.sum(
                ~(np.nan_to_num(delay, nan=np.inf) <= 0.030)
                & (np.array(rows["push_force"]) >= 10.0)
            )
        ),
        "false_detections": int(np.sum(rows["fd"])),
        "localize_log_time_per_push_ms": float(np.mean(rows["t_batch"]) * 1e3),
        "slowest_detections": slowest_detections(rows),
        # the pushed links of the pushes not localized within 3 cm, most missed first
        "misses_3cm_by_link": dict(
            Counter(str(rows["push_link"][i]) for i in np.flatnonzero(~(err < 0.03))).most_common()
        ),
        **push_details(rows),
    }


def slowest_detections(rows: dict[str, list[Any]], count: int = 10) -> list[dict[str, Any]]:
    """The ``count`` pushes detected last (missed ones first): link, force (N), delay (ms)."""
    delay = np.array(rows["delay"], dtype=float)
    order = np.argsort(-np.nan_to_num(delay, nan=np.inf), kind="stable")[:count]
    return [
        {
            "link": str(rows["push_link"][i]),
            "force_N": round(float(rows["push_force"][i]), 1),
            "delay_ms": round(float(delay[i]) * 1e3, 1) if np.isfinite(delay[i]) else None,
        }
        for i in order
    ]


def time_queries(
    robot: RobotModel, loc: ContactLocalizer, count: int = 300, seed: int = 1
) -> dict[str, float]:
    """Median/p90 time of one localization query on synthetic residuals (pose included):
    the query the benchmark runs (noise levels given: every body's fused fit, its own line
    cast) and the paper's (``paper_``: one line from r_ext, candidates ranked by r_int)."""
    from contact_residuals.dynamics.state import RobotState

    rng = np.random.default_rng(seed)
    state = RobotState(
        robot.reference_posture(),
        np.zeros(robot.n),
        np.array([0, 0, 0, 1.0]),
        np.zeros(3),
        np.zeros(3),
        np.array([0, 0, 1.0]),
    )
    posed = loc.pose(state)
    cs = sample_surface_contacts(loc, posed, rng, count)
    data = []
    for c in cs:
        w = np.concatenate([np.cross(c.point_base, c.force_base), c.force_base])
        J = posed.joint_axes.T * robot.ancestors[c.body][:, None] - posed.G
        data.append((J @ w, w))
    # noise levels as localize_log derives them under the standard profile (150 ms window)
    noise = np.concatenate([np.full(robot.n, 0.01), np.full(3, 0.05), np.full(3, 0.3)])
    loc.localize(state, *data[0])
    loc.localize(state, *data[0], noise_std=noise)
    out: dict[str, float] = {}
    for name, ns in (("", noise), ("paper_", None)):
        t_all, t_loc = [], []
        for ri, w in data:
            t0 = time.perf_counter()
            p = loc.pose(state)
            t1 = time.perf_counter()
            loc.localize_posed(p, ri, w, ns)
            t2 = time.perf_counter()
            t_all.append(t2 - t0)
            t_loc.append(t2 - t1)
        out[f"{name}query_with_pose_median_ms"] = float(np.median(t_all) * 1e3)
        out[f"{name}query_with_pose_p90_ms"] = float(np.percentile(t_all, 90) * 1e3)
        out[f"{name}query_posed_median_ms"] = float(np.median(t_loc) * 1e3)
    # the machine's speed in the same run: pin.crba + pin.nonLinearEffects
    import pinocchio as pin

    pm = robot.pinocchio_model
    data = pm.createData()
    qp, _ = robot.pinocchio_configuration(state)
    v = np.zeros(pm.nv)
    t_pin = []
    for _ in range(2000):
        t0 = time.perf_counter()
        pin.crba(pm, data, qp)
        pin.nonLinearEffects(pm, data, qp, v)
        t_pin.append(time.perf_counter() - t0)
    ref = float(np.median(t_pin) * 1e3)
    out["pin_crba_plus_nle_median_ms"] = ref
    out["query_with_pose_over_crba_plus_nle"] = out["query_with_pose_median_ms"] / ref
    return out


#: the kinds of push runs, in the order of the results
KINDS = ("single", "pairs")


@dataclass(frozen=True)
class PushRun:
    """One task of the benchmark: a MuJoCo run of ``count`` pushes and its evaluations.

    Its random stream is its own (``seed``, kind, run index, attempt), so that a run gives
    the same figures on any worker and in any order; a run in which the robot fell is
    simulated again with the next attempt's stream, at most ``attempts`` times.
    """

    robot: str
    kind: str
    index: int
    count: int
    seed: int
    hold: float
    gap: float
    window: float
    base_state: str
    attempts: int
    force_range: tuple[float, float] = (10.0, 50.0)


def push_forces(robot: str | RobotModel) -> tuple[float, float]:
    """The benchmark's push magnitude range (N) for a robot: :data:`PUSH_FORCES`; a robot
    without foot F/T (the quadrupeds of issue 22) 5-20 % of its weight (more tips a standing
    Go1 over); else the default."""
    name = robot.name if isinstance(robot, RobotModel) else robot
    if name in PUSH_FORCES:
        return PUSH_FORCES[name]
    if isinstance(robot, RobotModel) and not has_foot_ft(robot):
        weight = robot.total_mass * 9.81
        return (round(0.05 * weight, 1), round(0.2 * weight, 1))
    return DEFAULT_PUSH_FORCE


def has_foot_ft(robot: RobotModel) -> bool:
    """Whether the robot's simulated logs carry foot F/T keys (as :class:`Simulator` decides)."""
    return bool(robot.foot_ft or robot.foot_kind == "sole")


def _evaluations(robot: RobotModel, imu: bool) -> tuple[str, ...]:
    """The evaluations of a run: with the IMU the given and estimated base state (standard
    noise); else noise-free and standard noise; a robot without foot F/T the standard noise
    only (its feet's reactions are estimated from the noise model, :func:`_estimate_feet`)."""
    if imu:
        return ("standard_noise_given_base", "standard_noise")
    return EVALUATIONS if has_foot_ft(robot) else ("standard_noise",)


def _estimate_feet(robot: RobotModel, log: dict[str, Any]) -> dict[str, Any]:
    """``estimate --noise standard --localize`` on a robot without foot F/T (the feet known
    contacts with unknown wrenches, issue 22): its estimate keys."""
    from contact_residuals.io.log import log_from_dict
    from contact_residuals.pipeline.estimation import estimate_log

    return estimate_log(
        robot, log_from_dict(log, robot), noise="standard", localize=True, base_state="given"
    )


_SETUP: dict[str, tuple[RobotModel, ContactLocalizer, list[int]]] = {}


def _setup(robot: str | RobotModel) -> tuple[RobotModel, ContactLocalizer, list[int]]:
    """The robot, its localizer and the bodies pushed (not the feet), once per process."""
    name = robot.name if isinstance(robot, RobotModel) else robot
    if name not in _SETUP:
        from contact_residuals.jobs.cluster import cached_robot

        model = robot if isinstance(robot, RobotModel) else cached_robot(robot)
        loc = ContactLocalizer(model)
        feet = {model.frame(f).body for f in model.feet if f}
        bodies = [int(b) for b in np.flatnonzero(loc.body_ok) if b not in feet]
        _SETUP[name] = (model, loc, bodies)
    return _SETUP[name]


def push_run(task: PushRun) -> dict[str, Any]:
    """Simulate and evaluate one run (a Dask task, or called in turn by a serial run).

    Returns:
        ``rows`` (evaluation name → per-push rows, with ``ident``), ``falls`` (the runs in
        which the robot fell, each replaced by the next attempt) and ``pushes`` (0 when
        every attempt fell).
    """
    model, loc, bodies = _setup(task.robot)
    imu = task.base_state == "imu"
    names = _evaluations(model, imu)
    kind_index = KINDS.index(task.kind)
    falls: list[dict[str, Any]] = []
    for attempt in range(task.attempts):
        stream = np.random.SeedSequence([task.seed, kind_index, task.index, attempt])
        rng = np.random.default_rng(stream)
        calibration = float(rng.uniform(0.2, 1.0))
        if imu:
            calibration += IMU_FIRST_PUSH_S - 0.2
        # with the IMU: its noise stream of its own (no draw from rng: the pushes are those
        # of --base-state given up to the later first push)
        imu_seed = int(stream.spawn(1)[0].generate_state(1)[0]) if imu else None
        clean, events, onsets, ident = _sim_chunk(
            model, loc, rng, task.count, task.kind == "pairs", task.hold, task.gap,
            calibration, bodies, imu_seed=imu_seed, force_range=task.force_range,
        )  # fmt: skip
        fall = fell(clean)
        if fall is not None:
            # not "a push on the standing robot": run other pushes instead, report it
            recent = [
                (c.link, round(float(np.linalg.norm(c.force_base)), 1))
                for cs, t0 in zip(events, onsets, strict=True)
                if fall - 1.5 <= t0 <= fall
                for c in cs
            ]
            falls.append({"kind": task.kind, "time_s": round(fall, 3), "pushes_before": recent})
            continue
        noisy = with_standard_noise(clean, rng)
        out: dict[str, dict[str, list[Any]]] = {}
        for name in names:
            log = clean if name == "noise_free" else noisy
            bs = "imu" if imu and name == "standard_noise" else "given"
            if task.kind == "single":
                rows = _evaluate_single(
                    model, loc, clean, log, events, onsets, task.hold, task.gap, task.window,
                    bs, imu,
                )  # fmt: skip
            else:
                rows = _evaluate_pairs(
                    model, loc, clean, log, events, onsets, task.hold, task.window, bs
                )
            rows["ident"] = list(ident)
            out[name] = rows
        return {"rows": out, "falls": falls, "pushes": task.count}
    return {"rows": {}, "falls": falls, "pushes": 0}


def run_localization_benchmark(
    robot: str | RobotModel = "talos",
    contacts: int = 1000,
    pairs: int = 200,
    seed: int = 0,
    hold: float = 0.5,
    gap: float = 0.4,
    chunk: int = 10,
    window: float = 0.15,
    progress: Callable[[int], object] | None = None,
    base_state: str = "given",
    timing: bool = True,
    max_falls: int | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    force_range: tuple[float, float] | None = None,
) -> dict[str, Any]:
    """Simulate random contacts in MuJoCo and report localization figures.

    Args:
        robot: robot name or model.
        contacts: number of single contacts; pairs: number of two-contact events.
        seed: random seed (contacts and added noise): run ``i`` of each kind draws from its
            own stream (``seed``, kind, ``i``), so the figures do not depend on where or in
            which order the runs are done.
        hold: push duration (s); gap: quiet time between pushes (s).
        chunk: pushes per simulation run, one task each (the simulator's cost per step
            grows with the number of force specs of a run, active or not: keep it small).
        window: residual averaging window of the localization (s).
        progress: called with the number of pushes done after each run.
        base_state: ``"given"`` (the simulator's base state, with the standard noise on the
            noisy logs) or ``"imu"``: the robot's IMU is simulated with the standard IMU
            profile and the residuals use the base state estimated from it, the encoders and
            the feet as ``estimate --noise standard --base-state imu`` does (initial yaw and
            position from the given base state); the first push of a run is at
            :data:`IMU_FIRST_PUSH_S`-1.3 s (after the estimator's settle and convergence).
            The IMU is noisy, so only the standard-noise figures are computed, on the
            estimated base state (``standard_noise``) and, on the same logs, on the given one
            (``standard_noise_given_base``); the truth is the simulator's, the errors are
            in the world frame of the estimate (its yaw and horizontal position drift) and
            in the base frame (``*_base_frame``).
        timing: also time single localization queries (``timing``, here, after the runs).
        max_falls: fallen runs tolerated (singles and pairs) before giving up
            (default: 10 + 5 % of the pushes; a 10-50 N push topples the 35 kg G1 in about
            one run of 10 in 1: run it with a small ``chunk`` and more falls).
        scheduler: None (the runs one after the other here), ``"local"`` (a Dask
            LocalCluster of ``workers`` processes) or a Dask scheduler address
            (:mod:`~contact_residuals.jobs.cluster`); the figures are the same.
        workers: worker processes of the LocalCluster.
        force_range: push magnitudes (N); None: the robot's (:func:`push_forces`).

    Returns:
        ``{"noise_free": {...}, "standard_noise": {...}, "pairs_noise_free": {...},
        "pairs_standard_noise": {...}, "timing": {...}}`` (``base_state="imu"``:
        ``standard_noise``, ``standard_noise_given_base`` and their ``pairs_``).

    Raises:
        ContactResidualsError: unknown ``base_state``.
        RuntimeError: the robot fell more than ``max_falls`` times.
    """
    if base_state not in BASE_STATES:
        raise ContactResidualsError(f"base state must be one of {', '.join(BASE_STATES)}")
    imu = base_state == "imu"
    model, loc, _ = _setup(robot)
    names = _evaluations(model, imu)
    if not model.floating:
        raise ContactResidualsError(
            f"{model.name} is fixed-base: benchmark-localization pushes a standing floating-base "
            "robot (fixed-base arms: benchmarks/bench_fixed_base.py)"
        )
    if not has_foot_ft(model) and (imu or pairs):
        raise ContactResidualsError(
            f"{model.name} has no foot force/torque sensors: benchmark-localization runs single "
            "pushes with the given base state on it (--pairs 0, --base-state given)"
        )
    forces = push_forces(model) if force_range is None else tuple(force_range)
    if len(forces) != 2 or not 0 < forces[0] <= forces[1]:
        raise ContactResidualsError(f"force range must be 0 < low <= high N, got {forces}")
    limit = 10 + (contacts + pairs) // 20 if max_falls is None else max_falls
    tasks = [
        PushRun(
            model.name,
            kind,
            i,
            min(chunk, total - start),
            seed,
            hold,
            gap,
            window,
            base_state,
            limit + 1,
            (float(forces[0]), float(forces[1])),
        )  # fmt: skip
        for kind, total in (("single", contacts), ("pairs", pairs))
        for i, start in enumerate(range(0, total, chunk))
    ]
    results = _run(tasks, scheduler, workers, progress)
    single: dict[str, dict[str, list[Any]]] = {name: {} for name in names}
    pair: dict[str, dict[str, list[Any]]] = {name: {} for name in names}
    falls: list[dict[str, Any]] = []

    def merge(acc: dict[str, list[Any]], rows: dict[str, list[Any]]) -> None:
        for key, v in rows.items():
            acc.setdefault(key, []).extend(v)

    for task, res in zip(tasks, results, strict=True):
        falls.extend(res["falls"])
        if len(falls) > limit or not res["pushes"]:
            raise RuntimeError("the simulated robot keeps falling; see 'falls'")
        for name, rows in res["rows"].items():
            merge((single if task.kind == "single" else pair)[name], rows)
    out: dict[str, Any] = {
        "robot": model.name,
        "contacts": contacts,
        "pairs": pairs,
        "seed": seed,
        "base_state": "estimated" if imu else "given",
        "force_range_n": [float(forces[0]), float(forces[1])],
        "falls": falls,
    }
    for name in names:
        if contacts:
            out[name] = _summary_single(single[name])
        if pairs:
            r = pair[name]
            det = np.array(r["determined"], dtype=bool)
            okp = np.array(r["ok"], dtype=bool)
            out[f"pairs_{name}"] = {
                "n": len(r["ok"]),
                "both_within_5cm": float(np.mean(r["ok"])),
                "determined_fraction": float(np.mean(det)),
                "both_within_5cm_determined": float(np.mean(okp[det])) if det.any() else np.nan,
                "both_within_5cm_underdetermined": (
                    float(np.mean(okp[~det])) if (~det).any() else np.nan
                ),
                "identifiable_fraction": float(np.mean(r["ident"])),
                "correct_bodies": float(np.mean(r["bodies"])),
                "median_error_m": float(np.median(r["err"])),
                "median_query_ms": float(np.median(r["t"]) * 1e3),
            }
    if timing:
        out["timing"] = time_queries(model, loc)
    return out


def _run(
    tasks: list[PushRun],
    scheduler: str | None,
    workers: int | None,
    progress: Callable[[int], object] | None,
) -> list[dict[str, Any]]:
    """The tasks' results in order: here one after the other, or on a Dask cluster."""
    from contact_residuals.jobs.cluster import run_jobs

    return run_jobs(
        push_run, tasks, scheduler, workers, tasks[0].robot if tasks else None,
        on_done=(lambda i: progress(tasks[i].count)) if progress is not None else None,
    )  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="talos")
    ap.add_argument("--contacts", type=int, default=1000)
    ap.add_argument("--pairs", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--chunk", type=int, default=10)
    ap.add_argument("--base-state", choices=BASE_STATES, default="given")
    ap.add_argument("--max-falls", type=int, default=None)
    ap.add_argument("--scheduler", default=None, help="local or a Dask scheduler address")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--force-range", type=float, nargs=2, default=None, metavar=("LOW", "HIGH"))
    ap.add_argument("--json", default="")
    args = ap.parse_args(argv)
    from tqdm import tqdm

    bar = tqdm(total=args.contacts + args.pairs, unit="push", desc="localization benchmark")
    t0 = time.time()
    res = run_localization_benchmark(
        args.robot, args.contacts, args.pairs, args.seed, chunk=args.chunk,
        progress=bar.update, base_state=args.base_state, max_falls=args.max_falls,
        scheduler=args.scheduler, workers=args.workers, force_range=args.force_range,
    )  # fmt: skip
    bar.close()
    res["wall_time_s"] = time.time() - t0
    text = json.dumps(res, indent=2)
    print(text)
    if args.json:
        with open(args.json, "w") as fh:
            fh.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
