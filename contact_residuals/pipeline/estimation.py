"""Batch estimation over a robot log: the residuals of every sample (``estimate`` command).

Produces the DESIGN.md estimate keys: ``time``, ``joint_names``, ``r_int`` (T, n),
``r_ext_force``, ``r_ext_moment`` (T, 3, in F0), ``r_classical`` (T, n + 6) and, with
localization, ``contact_detected``, ``contact_link``, ``contact_point_world``,
``contact_force_world``. On a fixed base (:func:`~contact_residuals.contacts.known_contacts`
says ``base == "fixed"``) ``r_int`` is the residual of eq. 7 on the fixed base (De Luca's
momentum observer: the joint torques of the unknown contacts, r = Jᵀ f), ``r_classical``
(T, n) the O(n²) route to it, ``r_ext_*`` NaN (the mount takes every wrench on the base) and
the metadata says ``"base": "fixed"``.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import fields, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_residuals.contacts.detection import DetectorConfig
from contact_residuals.contacts.foot_reactions import NOISE_FREE_STD, FootReactions, estimate_feet
from contact_residuals.contacts.known_contacts import known_contacts
from contact_residuals.contacts.stiction import StictionConfig, stiction_baseline
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.log import RobotLog
from contact_residuals.observers.batch import run_observers
from contact_residuals.observers.classical import ClassicalResidualObserver
from contact_residuals.observers.friction import JointFriction, default_friction
from contact_residuals.observers.jump_filter import GLR_FALSE_ALARM
from contact_residuals.observers.kalman import (
    KalmanResidualObserver,
    glr_jumps,
    make_observer,
    observer_filter_gains,
    observer_noise_std,
    run_kalman_observer,
)
from contact_residuals.observers.noise import (
    SensorNoise,
    momentum_noise,
    noise_from_mapping,
    resolve_noise,
)
from contact_residuals.observers.residual import ResidualObserver
from contact_residuals.pipeline.drive import with_drive_gains
from contact_residuals.pipeline.estimated_base import (
    BASE_STATE_SETTLE_S,
    detect,
    estimator_covariance,
    noise_for_base_state,
    tracker_bandwidth_for,
    with_base_state,
)
from contact_residuals.pipeline.options import EstimateOptions
from contact_residuals.pipeline.smoothing import (
    check_smoothing,
    smooth_residuals,
    smoothed_chunks,
)

__all__ = [
    "EstimateOptions",
    "estimate_chunks",
    "estimate_log",
    "mounted",
    "run_on_log",
    "torque_hold_of",
    "with_settings",
]

CHUNK = 2000
#: averaging window of the localized force on the Kalman residuals, s (localization: 0.15)
KALMAN_FORCE_WINDOW = 0.03


def torque_hold_of(log: RobotLog) -> str:
    """How a log's ``tau_motor`` acts between samples, from its metadata.

    A simulator applies each torque over [t_k, t_k+1) and computes the contact forces at
    the start of the step ("previous"); a measured signal is best interpolated ("trapezoid",
    the default when the log says nothing).
    """
    meta = log.metadata
    hold = meta.get("tau_motor_hold")
    if isinstance(hold, str) and hold in ("previous", "trapezoid"):
        return hold
    conv = meta.get("conventions", {})
    text = conv.get("tau_motor", "") if isinstance(conv, dict) else ""
    return "previous" if "zero-order hold" in str(text) else "trapezoid"


def run_on_log(
    observer: ResidualObserver | ClassicalResidualObserver | KalmanResidualObserver,
    log: RobotLog,
    chunk: int = 0,
    progress: Any = None,
    resume: bool = False,
    evidence: dict[str, Any] | None = None,
) -> NDArray[np.float64]:
    """:func:`~contact_residuals.observers.run_observers` on the arrays of a robot log
    (:func:`~contact_residuals.observers.kalman.run_kalman_observer` for the Kalman one,
    its GLR detection evidence into ``evidence``)."""
    if isinstance(observer, KalmanResidualObserver):
        return run_kalman_observer(
            observer,
            log.time,
            log.q,
            log.dq,
            log.base_quaternion,
            log.base_angular_velocity,
            log.base_linear_velocity,
            log.tau_motor,
            log.ft_force,
            log.ft_moment,
            progress=progress,
            evidence=evidence,
        )[0]
    return run_observers(
        observer,
        log.time,
        log.q,
        log.dq,
        log.base_quaternion,
        log.base_angular_velocity,
        log.base_linear_velocity,
        log.tau_motor,
        log.ft_force,
        log.ft_moment,
        base_position=log.base_position,
        chunk=chunk,
        progress=progress,
        resume=resume,
    )


def _progress_bar(total: int, enabled: bool, desc: str) -> Any:
    from tqdm import tqdm

    return tqdm(
        total=total, desc=desc, unit="sample", file=sys.stderr, disable=not enabled, leave=False
    )


def estimate_log(
    robot: RobotModel,
    log: RobotLog,
    options: EstimateOptions | None = None,
    *,
    progress: bool = False,
    friction: JointFriction | None = None,
    **settings: Any,
) -> dict[str, NDArray[Any]]:
    """Internal, external (and classical) residuals of every sample of a log.

    Args:
        robot: the robot of the log (joints already in robot order, see ``io.read_log``).
        log: the validated log.
        options: the estimate options
            (:class:`~contact_residuals.pipeline.options.EstimateOptions`): gains, observer,
            noise, calibration, base state, holds, settle time, whether to compute the
            classical residual and to localize. Default: ``EstimateOptions()``.
        progress: show a progress bar on stderr.
        friction: optional joint friction model (part of the robot model, not an option).
        **settings: option fields given one by one (``gain_internal=20.0, localize=True``,
            the keyword arguments of earlier versions), applied over ``options``; a
            :class:`~contact_residuals.observers.noise.SensorNoise` is accepted for
            ``noise``.

    The options in short (see their fields): ``observer`` "first-order" (the paper's
    residual at the given gains), "kalman" (the three-state Kalman filter with GLR jump
    estimation, :mod:`~contact_residuals.observers.jump_filter`, gains from the noise model)
    or "kalman-steady" (the steady two-state filter of
    :mod:`~contact_residuals.observers.kalman`), by default "kalman" when ``noise`` is given.
    Without ``noise`` the log's metadata noise, else levels estimated from the log, serve
    detection only; with an estimated base state its base-velocity levels are replaced by
    the estimate's own (:func:`noise_for_base_state`): the Kalman gains and the detection
    thresholds follow the estimator. ``base_state`` ``"auto"``, ``"given"`` or ``"imu"``
    (:func:`with_base_state`): an estimated base state goes through the estimator's output
    tracker for the first-order observer only (:func:`tracker_bandwidth_for`; metadata
    ``base_state_tracker_hz``). ``settle_s``: seconds at the log's start not evaluated for
    contacts (default :data:`BASE_STATE_SETTLE_S` with an estimated base state, else 0;
    metadata ``detection_settle_s``); after it, with an estimated base state, the thresholds
    follow the estimator's covariance (:func:`detect`).
    With ``smooth`` (or ``smooth_lag``) the estimate is two-sided
    (:mod:`~contact_residuals.pipeline.smoothing`): the Kalman observer's states smoothed over
    the whole log (RTS, the GLR onsets as jumps; ``smooth_lag``: with that fixed lag, as a
    stream does); ``r_int``, ``r_ext_*`` are then the smoothed residuals, the causal ones
    ``r_int_causal``, ``r_ext_*_causal``; detection and localization use the smoothed ones.
    Smoothing selects the kalman observer when ``observer`` is not given.

    Returns:
        The estimate dictionary (DESIGN.md keys); its metadata records the options
        (``options``).

    Raises:
        TypeError: a setting that is not an option field.
    """
    opts = with_settings(options, settings)
    if opts.payload_frame is not None and robot.floating:
        raise ContactResidualsError("--payload-frame needs a fixed-base robot (--fixed-base)")
    noise = opts.noise
    gain_internal, gain_external = opts.gain_internal, opts.gain_external
    classical, localize, calibration = opts.classical, opts.localize, opts.calibration
    wrench_hold, settle_s = opts.wrench_hold, opts.settle_s
    torque_hold, base_state = opts.torque_hold, opts.base_state
    kind = opts.observer_kind
    smooth, smooth_lag = opts.smooth, opts.smooth_lag
    two_sided = check_smoothing(kind, smooth, smooth_lag)
    tracker = tracker_bandwidth_for(kind)
    fixed = known_contacts(robot, log.ft_frames).base == "fixed"
    if fixed and base_state == "imu":
        raise ContactResidualsError(
            f"robot {robot.name!r} is fixed-base: it has no base state to estimate "
            "(--base-state imu is for floating-base robots)"
        )
    log = with_drive_gains(robot, mounted(robot, log))
    log, base_est = with_base_state(robot, log, base_state, velocity_bandwidth=tracker)
    settle = settle_s if settle_s is not None else (BASE_STATE_SETTLE_S if base_est else 0.0)
    hold = torque_hold or torque_hold_of(log)
    dt = log.dt
    T, n = len(log), robot.n
    cov = estimator_covariance(robot, log) if base_est else None
    sensor_noise = noise_for_base_state(_sensor_noise(noise, log, robot), base_est, cov, tracker)
    m_noise = momentum_noise(
        robot, log.state(0), sensor_noise, log.ft_frames, log.ft_force[0], log.ft_moment[0],
        dt=dt,
    )  # fmt: skip
    obs = make_observer(
        kind,
        robot,
        dt,
        noise=m_noise,
        gain_internal=gain_internal,
        gain_external=gain_external,
        ft_frames=log.ft_frames,
        friction=friction,
        torque_hold=hold,
        wrench_hold=wrench_hold or hold,
    )
    work = T * (2 if classical else 1)
    warm_s = 0.0
    evidence: dict[str, Any] = {}  # the Kalman observer's GLR evidence (detection)
    with _progress_bar(work, progress, "residuals") as bar:
        sm = None
        if two_sided:
            assert isinstance(obs, KalmanResidualObserver)
            sm = smooth_residuals(obs, log, smooth_lag, progress=bar.update)
            R = sm.R
        elif known_contacts(robot, log.ft_frames).estimated:
            # feet without F/T carry the weight from the first sample on: the observers
            # start at rest on it instead of rising from r = 0 (warm_started)
            warm, W = warm_started(log, observer_settle_time(obs))
            R = run_on_log(obs, warm, chunk=CHUNK, progress=bar.update)[W:]
            warm_s = W * dt
        else:
            R = run_on_log(obs, log, chunk=CHUNK, progress=bar.update, evidence=evidence)
        out: dict[str, NDArray[Any]] = {
            "time": log.time.copy(),
            "joint_names": np.array(robot.joint_names),
            "r_int": R[:, :n],
            "r_ext_moment": R[:, n : n + 3],
            "r_ext_force": R[:, n + 3 :],
        }
        if classical:
            obs_c = ClassicalResidualObserver(
                robot,
                dt,
                opts.classical_gain,
                ft_frames=log.ft_frames,
                friction=friction,
                torque_hold=hold,
                wrench_hold=wrench_hold or hold,
            )
            out["r_classical"] = run_on_log(obs_c, log, chunk=CHUNK // 10, progress=bar.update)
    smoothing = DetectorConfig().smoothing
    sigma = causal = observer_noise_std(obs, m_noise, smoothing)
    out["residual_noise_std"] = observer_noise_std(obs, m_noise)
    known = known_contacts(robot, log.ft_frames)
    feet = None
    if known.estimated:  # no foot F/T: the feet are known contacts with unknown wrenches
        # the reactions weighted by the log's noise (none: unweighted, so that a noise-free
        # log leaves no channel of its unexplained part above the detector's floors), the
        # localization by its shape (:func:`_feet_weights_std`)
        feet = estimate_feet(
            robot, known, log, R, out["residual_noise_std"],
            filter_gains=observer_filter_gains(obs), filter_dt=obs.dt,
        )  # fmt: skip
        feet_sigma = _feet_weights_std(robot, log, obs, out["residual_noise_std"])
        out.update(feet.estimate_keys())
    if sm is not None:  # the smoothed residuals' own noise; the causal ones' kept
        out.update(sm.causal_keys(n))
        out["residual_noise_std_causal"] = out["residual_noise_std"]
        out["residual_noise_std"] = sm.noise_std()
    out["metadata"] = np.array(
        json.dumps(
            {
                "observer": kind,
                "noise_model": sensor_noise.as_dict(),
                "gains_L1": obs.L1.tolist() if isinstance(obs, KalmanResidualObserver) else None,
                "gains_L2": obs.L2.tolist() if isinstance(obs, KalmanResidualObserver) else None,
                "gains_L3": obs.L3.tolist() if isinstance(obs, KalmanResidualObserver) else None,
                "base": "fixed" if fixed else "floating",
                "base_state": "estimated" if base_est else "given",
                "known_contacts": known.describe(),
                "base_state_tracker_hz": tracker if base_est else None,
                "detection_settle_s": settle,
                "detection_residual_floor": _floor_list(robot),
                # the calibrated drive gains the torques were rescaled to (pipeline.drive)
                "drive_gains": log.metadata.get("drive_gains"),
                # s of rest at the first sample the observers started on (feet without F/T)
                "observer_warm_start_s": warm_s,
                "options": opts.to_dict(),
                **(sm.metadata() if sm is not None else {"smoothed": False}),
            }
        )
    )
    if localize:
        from contact_residuals.contacts.log_localization import localize_log

        flags, detector = (None, None)
        loc_kw: dict[str, Any] = {
            "force_window": KALMAN_FORCE_WINDOW if kind.startswith("kalman") else None
        }
        R_det = R if feet is None else feet.unexplained  # what the stance feet leave
        sigma_det = detection_noise_std(robot, sigma)
        stiction = stiction_config(robot, friction) if fixed else None
        if stiction is not None and calibration == "noise":  # a still arm's held friction
            R_det = R_det.copy()
            R_det[:, :n] -= stiction_baseline(log.time, log.dq, R[:, :n], stiction)
            meta = json.loads(str(out["metadata"][()]))
            meta["stiction"] = {
                "static_friction": [float(x) for x in stiction.static_friction],  # type: ignore[union-attr]
                "still_velocity": stiction.still_velocity,
                "hold_s": stiction.hold_s,
            }
            out["metadata"] = np.array(json.dumps(meta))
        if calibration == "noise":
            # the GLR evidence is of the residuals themselves, not of what the stance feet
            # or a still arm's stiction leave of them (a touch-down is a jump too)
            jumps = glr_jumps(obs, evidence) if R_det is R else None
            if jumps is not None:
                meta = json.loads(str(out["metadata"][()]))
                meta["detection_glr"] = {
                    "statistic": "max over channels and candidate onsets of l_c",
                    "false_alarm_per_sample": GLR_FALSE_ALARM,
                    "threshold": jumps[2],
                }
                out["metadata"] = np.array(json.dumps(meta))
            flags, detector = detect(
                robot, log, R_det, sigma_det, cov, settle, velocity_bandwidth=tracker,
                jumps=jumps,
            )  # fmt: skip
        if sm is not None:  # two-sided edges, the smoothed residuals' windows and weights
            flags, detector, loc_kw = sm.localization_inputs(log, flags, detector, settle, causal)
        if feet is not None:  # the contact solved jointly with the explaining feet
            loc = _localize_with_feet(
                robot, log, out, feet, flags, R_det, sigma_det, settle, feet_sigma
            )
            out.update(loc)
            out.update(base_est)
            return out
        loc = localize_log(
            robot,
            log,
            out,
            contact_detected=flags,
            detector=detector,
            progress=progress,
            residual_noise=sigma,
            calibration=calibration,
            settle_time=settle,
            **loc_kw,
        )
        if sm is not None:
            loc = sm.hold_contacts(robot, log, loc, detector)
        out.update(loc)
        meta = json.loads(str(out["metadata"][()]))
        meta["starts_in_contact"] = bool(loc["starts_in_contact"])
        out["metadata"] = np.array(json.dumps(meta))
    out.update(base_est)
    if fixed:  # the mount absorbs every wrench on the base: r_ext is not observable
        for key in [k for k in out if k.startswith("r_ext_")]:
            out[key] = np.full_like(out[key], np.nan)
        if opts.payload_frame is not None:
            meta = _with_payload(robot, log, opts, out, hold, friction)
            out["metadata"] = np.array(json.dumps(meta))
    return out


def _with_payload(
    robot: RobotModel,
    log: RobotLog,
    opts: EstimateOptions,
    out: dict[str, NDArray[Any]],
    hold: str,
    friction: JointFriction | None,
) -> dict[str, Any]:
    """The estimate's metadata with ``payload`` (DESIGN.md): the constant wrench at
    ``opts.payload_frame`` fitted to the first-order eq. 7 residual at the classical gain (the
    estimate's own ``r_classical`` when it has one)."""
    from contact_residuals.pipeline.fixed_base import payload_metadata

    r = out.get("r_classical")
    if r is None:
        obs_c = ClassicalResidualObserver(
            robot, log.dt, opts.classical_gain, friction=friction, torque_hold=hold,
            wrench_hold=opts.wrench_hold or hold,
        )  # fmt: skip
        r = run_on_log(obs_c, log, chunk=CHUNK // 10)
    meta = json.loads(str(out["metadata"][()]))
    meta["payload"] = payload_metadata(robot, log, r, opts.classical_gain, str(opts.payload_frame))
    return meta


#: breakaway over Coulomb friction: the largest torque stiction holds on a still joint
BREAKAWAY_RATIO = 1.5


def stiction_config(robot: RobotModel, friction: JointFriction | None) -> StictionConfig | None:
    """The stiction baseline of a fixed-base robot's detection
    (:mod:`~contact_residuals.contacts.stiction`), with static friction
    :data:`BREAKAWAY_RATIO` × the Coulomb friction of its model (``friction``, else the
    calibrated robot's); None without Coulomb friction. On the UR10e (calibrated on unloaded
    runs, with the residual floor), share of samples flagged: validation ptp_10_points (still
    29 % of the time) 32 % → 16 %, held-out unloaded 14harm50sec 10.8 → 8.5 %, 15harm50sec
    4.2 → 7.7 % (a still stretch whose residual drifts after the baseline took it), the loaded
    run 91 → 87 %."""
    fr = default_friction(robot, friction)
    if fr is None or not np.any(np.asarray(fr.coulomb) > 0):
        return None
    return StictionConfig(tuple(float(x) for x in BREAKAWAY_RATIO * np.asarray(fr.coulomb)))


def _floor_list(robot: RobotModel) -> list[float] | None:
    cal = robot.calibration
    return None if cal is None or cal.residual_floor is None else cal.residual_floor.tolist()


def detection_noise_std(robot: RobotModel, sigma: ArrayLike) -> NDArray[np.float64]:
    """The residual std the detector's thresholds use: the noise's (``sigma``, (n + 6,)), and
    on a calibrated robot what its model still leaves in contact-free residuals (the
    calibration's ``residual_floor``, added in quadrature): on the UR10e's held-out runs the
    noise alone flags 96-98 % of the samples, with the floor 4-11 % (a real arm's model
    error and stiction are not noise)."""
    s = np.asarray(sigma, dtype=np.float64)
    cal = robot.calibration
    floor = None if cal is None else cal.residual_floor
    if floor is None or floor.shape != s.shape:
        return s
    return np.hypot(s, floor)


#: the longest warm start of the observers (s)
WARM_START_MAX_S = 2.0


def observer_settle_time(
    observer: ResidualObserver | KalmanResidualObserver, tolerance: float = 1e-3
) -> float:
    """Seconds until every residual channel's steady filter has followed a step of the
    external force to within ``tolerance`` (its linear part, :func:`observer_filter_gains`,
    the step response summed from :func:`~contact_residuals.observers.jump_filter.
    residual_responses`; at most :data:`WARM_START_MAX_S`)."""
    from contact_residuals.observers.jump_filter import residual_responses

    dt = observer.dt
    _, hu = residual_responses(observer_filter_gains(observer), dt, int(WARM_START_MAX_S / dt))
    step = np.cumsum(hu, axis=0)
    final = np.where(step[-1] == 0.0, 1.0, step[-1])
    late = np.flatnonzero(np.any(np.abs(step / final - 1.0) > tolerance, axis=1))
    return min((int(late[-1]) + 2) * dt if late.size else dt, WARM_START_MAX_S)


#: the start of a log averaged into the warm start's rest sample (s)
WARM_START_MEAN_S = 0.05


def warm_started(log: RobotLog, seconds: float) -> tuple[RobotLog, int]:
    """The log with W = ⌈seconds / dt⌉ copies of a rest sample before it (at t_0 − W dt …
    t_0 − dt): the observers, warm started at the first copy, reach the external force that
    holds that sample's momentum constant (at rest: the weight on the feet) by t_0 instead of
    rising from 0 after it. The rest sample is the mean of the log's first
    :data:`WARM_START_MEAN_S` (one noisy sample held would start the residuals at its noise,
    a step once the real samples come). Only the observers' inputs are extended; returns the
    log and W (drop the first W residuals)."""
    W = int(np.ceil(seconds / log.dt)) if seconds > 0 else 0
    if W == 0:
        return log, 0
    t0, dt = float(log.time[0]), log.dt
    m = max(1, min(len(log), int(round(WARM_START_MEAN_S / dt))))

    def ext(a: NDArray[np.float64], unit: bool = False) -> NDArray[np.float64]:
        rest = a[:m].mean(axis=0, keepdims=True)
        if unit:  # a quaternion: the mean of nearby ones, normalized
            rest = rest / np.linalg.norm(rest)
        return np.concatenate([np.repeat(rest, W, axis=0), a])

    def ext_opt(a: NDArray[np.float64] | None) -> NDArray[np.float64] | None:
        return None if a is None else ext(a)

    return (
        replace(
            log,
            time=np.concatenate([t0 - dt * np.arange(W, 0, -1), log.time]),
            q=ext(log.q),
            dq=ext(log.dq),
            tau_motor=ext(log.tau_motor),
            base_quaternion=ext(log.base_quaternion, unit=True),
            base_angular_velocity=ext(log.base_angular_velocity),
            base_linear_velocity=ext(log.base_linear_velocity),
            ft_force=ext(log.ft_force),
            ft_moment=ext(log.ft_moment),
            base_position=ext_opt(log.base_position),
            imu_angular_velocity=ext_opt(log.imu_angular_velocity),
            imu_linear_acceleration=ext_opt(log.imu_linear_acceleration),
            truth={},
            extra={k: v for k, v in log.extra.items() if k == "metadata"},
        ),
        W,
    )


def mounted(robot: RobotModel, log: RobotLog) -> RobotLog:
    """The log of a fixed-base robot with its mount's base state when it has none (a bag or
    CSV file without odometry: the base arrays are then the mount at rest, world_R_base = 1,
    v0 = 0); other logs unchanged."""
    if robot.floating or log.base_given:
        return log
    T = len(log)
    return replace(
        log,
        base_quaternion=np.tile([0.0, 0.0, 0.0, 1.0], (T, 1)),
        base_angular_velocity=np.zeros((T, 3)),
        base_linear_velocity=np.zeros((T, 3)),
        base_position=None,
        base_given=True,
        base_fixed=True,
    )


def _localize_with_feet(
    robot: RobotModel,
    log: RobotLog,
    out: dict[str, NDArray[Any]],
    feet: FootReactions,
    flags: NDArray[np.bool_] | None,
    R_det: NDArray[np.float64],
    sigma: NDArray[np.float64],
    settle: float,
    feet_sigma: NDArray[np.float64],
) -> dict[str, NDArray[Any]]:
    """Detection (when not done) and localization for a robot without foot F/T."""
    from contact_residuals.contacts.detection import ContactDetector, starts_in_contact
    from contact_residuals.contacts.foot_localization import localize_log_with_feet
    from contact_residuals.contacts.foot_reactions import FootReactionSolver

    if flags is None:
        flags = ContactDetector.from_noise(sigma).run(R_det)
    flags = np.asarray(flags, bool).copy()
    k0 = int(np.searchsorted(log.time, log.time[0] + settle, side="left")) if settle > 0 else 0
    flags[:k0] = False
    solver = FootReactionSolver(robot, known_contacts(robot, ()).estimated)
    loc = localize_log_with_feet(robot, log, out, feet, solver, flags, out["residual_noise_std"])
    loc["starts_in_contact"] = np.array(bool(starts_in_contact(flags[k0:], None)))
    meta = json.loads(str(out["metadata"][()]))
    meta["starts_in_contact"] = bool(loc["starts_in_contact"])
    out["metadata"] = np.array(json.dumps(meta))
    return loc


def _feet_weights_std(
    robot: RobotModel,
    log: RobotLog,
    obs: ResidualObserver | ClassicalResidualObserver | KalmanResidualObserver,
    sigma: NDArray[np.float64],
) -> NDArray[np.float64]:
    """The residual noise std that weights the feet's fits: the log's own, or for a noise-free
    log the standard profile's (its shape across channels: N·m of the joints against N and
    N·m of r_ext; unweighted, a trunk's vertical push hides in the feet's reactions)."""
    if np.max(sigma) > NOISE_FREE_STD or isinstance(obs, ClassicalResidualObserver):
        return sigma
    std = resolve_noise("standard", log, robot.joint_names, log.ft_frames)
    m = momentum_noise(
        robot, log.state(0), std, log.ft_frames, log.ft_force[0], log.ft_moment[0], dt=log.dt
    )
    return np.asarray(observer_noise_std(obs, m), dtype=np.float64)


def with_settings(options: EstimateOptions | None, settings: Mapping[str, Any]) -> EstimateOptions:
    """``options`` (default ``EstimateOptions()``) with the option fields of ``settings``.

    Raises:
        TypeError: a key of ``settings`` is not an option field.
    """
    opts = options if options is not None else EstimateOptions()
    unknown = sorted(set(settings) - {f.name for f in fields(EstimateOptions)})
    if unknown:
        raise TypeError(f"unexpected estimate setting {unknown[0]!r}")
    return opts.replace(**settings) if settings else opts


def _sensor_noise(
    spec: str | Mapping[str, Any] | None, log: RobotLog, robot: RobotModel
) -> SensorNoise:
    """The noise model of an option value (a mapping: inline levels) for ``log``."""
    if isinstance(spec, Mapping):
        return noise_from_mapping(spec, robot.joint_names, log.ft_frames)
    return resolve_noise(spec, log, robot.joint_names, log.ft_frames)


def _with_previous(prev: RobotLog, log: RobotLog) -> RobotLog:
    """``log`` preceded by the last sample of ``prev`` (the overlap of a resumed run)."""

    def cat(a: NDArray[Any] | None, b: NDArray[Any] | None) -> Any:
        return None if a is None or b is None else np.concatenate([a[-1:], b])

    return RobotLog(
        time=cat(prev.time, log.time),
        joint_names=log.joint_names,
        q=cat(prev.q, log.q),
        dq=cat(prev.dq, log.dq),
        tau_motor=cat(prev.tau_motor, log.tau_motor),
        base_quaternion=cat(prev.base_quaternion, log.base_quaternion),
        base_angular_velocity=cat(prev.base_angular_velocity, log.base_angular_velocity),
        base_linear_velocity=cat(prev.base_linear_velocity, log.base_linear_velocity),
        ft_frames=log.ft_frames,
        ft_force=cat(prev.ft_force, log.ft_force),
        ft_moment=cat(prev.ft_moment, log.ft_moment),
        base_position=cat(prev.base_position, log.base_position),
    )


def estimate_chunks(
    robot: RobotModel,
    chunks: Iterable[tuple[int, RobotLog]],
    options: EstimateOptions | None = None,
    *,
    friction: JointFriction | None = None,
    **settings: Any,
) -> Iterator[dict[str, NDArray[Any]]]:
    """:func:`estimate_log` on a log given as consecutive chunks, in memory of one chunk.

    Args:
        robot: the robot (chunks in its joint order).
        chunks: (segment, chunk) pairs as yielded by :func:`~contact_residuals.io.bags.iter_bag`;
            a new segment restarts the observers (warm start), chunks of one segment continue
            them.
        options, friction, settings: as :func:`estimate_log`; only the first-order residuals
            run (:attr:`EstimateOptions.streamable`): the gains, ``classical`` and the holds
            (``torque_hold`` default "trapezoid") are used; with ``smooth_lag`` (s), the Kalman
            observer (gains from ``noise`` at the first chunk: "standard", a TOML file, inline
            levels, default the log's metadata or levels estimated from the first chunk)
            smoothed with that fixed lag
            (:func:`~contact_residuals.pipeline.smoothing.smoothed_chunks`, memory of the lag
            and one chunk); the causal residuals as ``r_*_causal``.

    Yields:
        One estimate dictionary per chunk (``time``, ``r_int``, ``r_ext_force``,
        ``r_ext_moment``, ``r_classical`` when classical), equal to the rows of
        :func:`estimate_log` on the joined segment (with ``smooth_lag``: the released rows,
        those of ``estimate_log(..., smooth_lag=...)`` on a single segment).
    """
    opts = with_settings(options, settings)
    gain_internal, gain_external = opts.gain_internal, opts.gain_external
    classical, gain_classical = opts.classical, opts.classical_gain
    torque_hold = opts.torque_hold or "trapezoid"
    wrench_hold = opts.wrench_hold
    if opts.smooth_lag is not None:
        check_smoothing("kalman", False, opts.smooth_lag)
        yield from _smoothed_stream(
            robot, chunks, opts.smooth_lag, opts.noise, classical, friction, torque_hold,
            wrench_hold, gain_internal, gain_classical,
        )  # fmt: skip
        return
    n = robot.n
    obs: ResidualObserver | None = None
    obs_c: ClassicalResidualObserver | None = None
    prev: RobotLog | None = None
    segment = None
    for seg, log in chunks:
        log = mounted(robot, log)
        if obs is None:
            dt = log.dt if len(log) > 1 else 1e-3
            hold = dict(torque_hold=torque_hold, wrench_hold=wrench_hold or torque_hold)
            obs = ResidualObserver(
                robot, dt, gain_internal, gain_external, ft_frames=log.ft_frames,
                friction=friction, **hold,
            )  # fmt: skip
            if classical:
                obs_c = ClassicalResidualObserver(
                    robot, dt, gain_classical, ft_frames=log.ft_frames, friction=friction, **hold
                )
        resume = prev is not None and seg == segment
        run = _with_previous(prev, log) if resume and prev is not None else log
        s = 1 if resume else 0
        R = run_on_log(obs, run, chunk=CHUNK, resume=resume)[s:]
        out: dict[str, NDArray[Any]] = {
            "time": log.time.copy(),
            "r_int": R[:, :n],
            "r_ext_moment": R[:, n : n + 3],
            "r_ext_force": R[:, n + 3 :],
        }
        if obs_c is not None:
            out["r_classical"] = run_on_log(obs_c, run, chunk=CHUNK // 10, resume=resume)[s:]
        if not robot.floating:  # the mount takes r_ext: not observable
            out["r_ext_moment"] = np.full_like(out["r_ext_moment"], np.nan)
            out["r_ext_force"] = np.full_like(out["r_ext_force"], np.nan)
        prev, segment = log, seg
        yield out


def _smoothed_stream(
    robot: RobotModel,
    chunks: Iterable[tuple[int, RobotLog]],
    lag: float,
    noise: str | Mapping[str, Any] | None,
    classical: bool,
    friction: JointFriction | None,
    torque_hold: str,
    wrench_hold: str | None,
    gain_internal: float | ArrayLike,
    gain_classical: float | ArrayLike | None,
) -> Iterator[dict[str, NDArray[Any]]]:
    """:func:`estimate_chunks` with a fixed-lag smoother (the Kalman observer's states)."""
    hold: dict[str, Any] = dict(torque_hold=torque_hold, wrench_hold=wrench_hold or torque_hold)
    if gain_classical is None:
        g = np.asarray(gain_internal, dtype=float)
        gain_classical = float(g) if g.ndim == 0 else 50.0

    def make(log: RobotLog) -> KalmanResidualObserver:
        dt = log.dt if len(log) > 1 else 1e-3
        sn = _sensor_noise(noise, log, robot)
        mn = momentum_noise(robot, log.state(0), sn, log.ft_frames, log.ft_force[0],
                            log.ft_moment[0], dt=dt)  # fmt: skip
        obs = make_observer("kalman", robot, dt, noise=mn, ft_frames=log.ft_frames,
                            friction=friction, **hold)  # fmt: skip
        assert isinstance(obs, KalmanResidualObserver)
        return obs

    def make_classical(log: RobotLog) -> ClassicalResidualObserver:
        dt = log.dt if len(log) > 1 else 1e-3
        return ClassicalResidualObserver(
            robot, dt, gain_classical, ft_frames=log.ft_frames, friction=friction, **hold
        )

    def run(obs: Any, log: RobotLog, resume: bool) -> NDArray[np.float64]:
        return run_on_log(obs, log, chunk=CHUNK // 10, resume=resume)

    yield from smoothed_chunks(
        robot, chunks, lag, make, _with_previous, make_classical if classical else None, run
    )
