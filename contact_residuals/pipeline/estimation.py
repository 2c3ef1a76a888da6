"""Batch estimation over a robot log: the residuals of every sample (``estimate`` command).

Produces the DESIGN.md estimate keys: ``time``, ``joint_names``, ``r_int`` (T, n),
``r_ext_force``, ``r_ext_moment`` (T, 3, in F0), ``r_classical`` (T, n + 6) and, with
localization, ``contact_detected``, ``contact_link``, ``contact_point_world``,
``contact_force_world``.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Iterable, Iterator
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_residuals.contacts.detection import DetectorConfig
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.io.log import RobotLog
from contact_residuals.observers.batch import run_observers
from contact_residuals.observers.classical import ClassicalResidualObserver
from contact_residuals.observers.friction import JointFriction
from contact_residuals.observers.kalman import (
    KalmanResidualObserver,
    make_observer,
    observer_noise_std,
    run_kalman_observer,
)
from contact_residuals.observers.noise import (
    SensorNoise,
    momentum_noise,
    resolve_noise,
)
from contact_residuals.observers.residual import ResidualObserver
from contact_residuals.pipeline.estimated_base import (
    BASE_STATE_SETTLE_S,
    detect,
    estimator_covariance,
    noise_for_base_state,
    tracker_bandwidth_for,
    with_base_state,
)
from contact_residuals.pipeline.smoothing import (
    check_smoothing,
    smooth_residuals,
    smoothed_chunks,
)

__all__ = [
    "estimate_chunks",
    "estimate_log",
    "run_on_log",
    "torque_hold_of",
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
) -> NDArray[np.float64]:
    """:func:`~contact_residuals.observers.run_observers` on the arrays of a robot log
    (:func:`~contact_residuals.observers.kalman.run_kalman_observer` for the Kalman one)."""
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
    gain_internal: float | ArrayLike = 50.0,
    gain_external: float | ArrayLike = 50.0,
    classical: bool = True,
    localize: bool = False,
    progress: bool = False,
    friction: JointFriction | None = None,
    torque_hold: str | None = None,
    wrench_hold: str | None = None,
    gain_classical: float | ArrayLike | None = None,
    observer: str | None = None,
    noise: str | SensorNoise | None = None,
    calibration: str = "noise",
    base_state: str = "auto",
    settle_s: float | None = None,
    smooth: bool = False,
    smooth_lag: float | None = None,
) -> dict[str, NDArray[Any]]:
    """Internal, external (and classical) residuals of every sample of a log.

    Args:
        robot: the robot of the log (joints already in robot order, see ``io.read_log``).
        log: the validated log.
        gain_internal: K_int, scalar or (n,).
        gain_external: K_ext, scalar or (6,) ([moment; force] channels).
        classical: also compute the classical residual on the virtual-joint model (8)
            (O(n²) per sample).
        localize: detect and localize a single unknown contact (§VI).
        progress: show a progress bar on stderr.
        friction: optional joint friction model.
        torque_hold: "previous" or "trapezoid"; default from the log's metadata.
        wrench_hold: the same for the F/T wrenches (default: as torque_hold).
        gain_classical: gain of the classical residual (default: gain_internal when it is a
            scalar, else 50).
        observer: "first-order" (the paper's residual at the given gains), "kalman" (the
            three-state Kalman filter with GLR jump estimation,
            :mod:`~contact_residuals.observers.jump_filter`, gains from the noise model) or
            "kalman-steady" (the steady two-state filter of
            :mod:`~contact_residuals.observers.kalman`); default: "kalman" when ``noise`` is
            given, else "first-order".
        noise: sensor noise model: "standard", a TOML file or a SensorNoise. Without it the
            log's metadata noise, else levels estimated from the log, serve detection only.
            With an estimated base state its base-velocity levels are replaced by the
            estimate's own (:func:`noise_for_base_state`): the Kalman gains and the
            detection thresholds follow the estimator.
        calibration: detection thresholds from the propagated noise ("noise") or from the
            log's first second ("window", refused with a warning when it holds a contact).
        base_state: ``"auto"``, ``"given"`` or ``"imu"`` (see :func:`with_base_state`); an
            estimated base state goes through the estimator's output tracker for the
            first-order observer only (:func:`tracker_bandwidth_for`; metadata
            ``base_state_tracker_hz``).
        settle_s: seconds at the log's start not evaluated for contacts (default:
            :data:`BASE_STATE_SETTLE_S` with an estimated base state, else 0; recorded in
            the metadata as ``detection_settle_s``). After it, with an estimated base state,
            the thresholds follow the estimator's covariance (:func:`detect`).
        smooth: two-sided estimate (:mod:`~contact_residuals.pipeline.smoothing`): the
            Kalman observer's states smoothed over the whole log (RTS, the GLR onsets as
            jumps); ``r_int``, ``r_ext_*`` are then the smoothed residuals, the causal ones
            ``r_int_causal``, ``r_ext_*_causal``; detection and localization use the smoothed
            ones. Selects the kalman observer when ``observer`` is not given.
        smooth_lag: smooth with this fixed lag (s) instead, as a stream does.

    Returns:
        The estimate dictionary (DESIGN.md keys).
    """
    two_sided = smooth or smooth_lag is not None
    kind = observer or ("kalman" if noise is not None or two_sided else "first-order")
    two_sided = check_smoothing(kind, smooth, smooth_lag)
    tracker = tracker_bandwidth_for(kind)
    log, base_est = with_base_state(robot, log, base_state, velocity_bandwidth=tracker)
    settle = settle_s if settle_s is not None else (BASE_STATE_SETTLE_S if base_est else 0.0)
    hold = torque_hold or torque_hold_of(log)
    dt = log.dt
    T, n = len(log), robot.n
    cov = estimator_covariance(robot, log) if base_est else None
    sensor_noise = noise_for_base_state(
        resolve_noise(noise, log, robot.joint_names, log.ft_frames), base_est, cov, tracker
    )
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
    with _progress_bar(work, progress, "residuals") as bar:
        sm = None
        if two_sided:
            assert isinstance(obs, KalmanResidualObserver)
            sm = smooth_residuals(obs, log, smooth_lag, progress=bar.update)
            R = sm.R
        else:
            R = run_on_log(obs, log, chunk=CHUNK, progress=bar.update)
        out: dict[str, NDArray[Any]] = {
            "time": log.time.copy(),
            "joint_names": np.array(robot.joint_names),
            "r_int": R[:, :n],
            "r_ext_moment": R[:, n : n + 3],
            "r_ext_force": R[:, n + 3 :],
        }
        if classical:
            if gain_classical is None:
                g = np.asarray(gain_internal, dtype=float)
                gain_classical = float(g) if g.ndim == 0 else 50.0
            obs_c = ClassicalResidualObserver(
                robot,
                dt,
                gain_classical,
                ft_frames=log.ft_frames,
                friction=friction,
                torque_hold=hold,
                wrench_hold=wrench_hold or hold,
            )
            out["r_classical"] = run_on_log(obs_c, log, chunk=CHUNK // 10, progress=bar.update)
    smoothing = DetectorConfig().smoothing
    sigma = causal = observer_noise_std(obs, m_noise, smoothing)
    out["residual_noise_std"] = observer_noise_std(obs, m_noise)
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
                "base_state": "estimated" if base_est else "given",
                "base_state_tracker_hz": tracker if base_est else None,
                "detection_settle_s": settle,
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
        if calibration == "noise":
            flags, detector = detect(robot, log, R, sigma, cov, settle, velocity_bandwidth=tracker)
        if sm is not None:  # two-sided edges, the smoothed residuals' windows and weights
            flags, detector, loc_kw = sm.localization_inputs(log, flags, detector, settle, causal)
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
    return out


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
    gain_internal: float | ArrayLike = 50.0,
    gain_external: float | ArrayLike = 50.0,
    classical: bool = True,
    friction: JointFriction | None = None,
    torque_hold: str = "trapezoid",
    wrench_hold: str | None = None,
    gain_classical: float | ArrayLike | None = None,
    noise: str | SensorNoise | None = None,
    smooth_lag: float | None = None,
) -> Iterator[dict[str, NDArray[Any]]]:
    """:func:`estimate_log` on a log given as consecutive chunks, in memory of one chunk.

    Args:
        robot: the robot (chunks in its joint order).
        chunks: (segment, chunk) pairs as yielded by :func:`~contact_residuals.io.bags.iter_bag`;
            a new segment restarts the observers (warm start), chunks of one segment continue
            them.
        gain_internal, gain_external, classical, friction, torque_hold, wrench_hold,
        gain_classical: as :func:`estimate_log`.
        noise, smooth_lag: with ``smooth_lag`` (s), the Kalman observer (gains from
            ``noise`` at the first chunk: "standard", a TOML file, a SensorNoise, default the
            log's metadata or levels estimated from the first chunk) smoothed with that
            fixed lag (:func:`~contact_residuals.pipeline.smoothing.smoothed_chunks`, memory
            of the lag and one chunk); the causal residuals as ``r_*_causal``.

    Yields:
        One estimate dictionary per chunk (``time``, ``r_int``, ``r_ext_force``,
        ``r_ext_moment``, ``r_classical`` when classical), equal to the rows of
        :func:`estimate_log` on the joined segment (with ``smooth_lag``: the released rows,
        those of ``estimate_log(..., smooth_lag=...)`` on a single segment).
    """
    if smooth_lag is not None:
        check_smoothing("kalman", False, smooth_lag)
        yield from _smoothed_stream(
            robot, chunks, smooth_lag, noise, classical, friction, torque_hold, wrench_hold,
            gain_internal, gain_classical,
        )  # fmt: skip
        return
    n = robot.n
    obs: ResidualObserver | None = None
    obs_c: ClassicalResidualObserver | None = None
    prev: RobotLog | None = None
    segment = None
    if gain_classical is None:
        g = np.asarray(gain_internal, dtype=float)
        gain_classical = float(g) if g.ndim == 0 else 50.0
    for seg, log in chunks:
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
        prev, segment = log, seg
        yield out


def _smoothed_stream(
    robot: RobotModel,
    chunks: Iterable[tuple[int, RobotLog]],
    lag: float,
    noise: str | SensorNoise | None,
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
        sn = resolve_noise(noise, log, robot.joint_names, log.ft_frames)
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
