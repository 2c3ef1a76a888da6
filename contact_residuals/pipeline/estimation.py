"""Batch estimation over a robot log: the residuals of every sample (``estimate`` command).

Produces the DESIGN.md estimate keys: ``time``, ``joint_names``, ``r_int`` (T, n),
``r_ext_force``, ``r_ext_moment`` (T, 3, in F0), ``r_classical`` (T, n + 6) and, with
localization, ``contact_detected``, ``contact_link``, ``contact_point_world``,
``contact_force_world``.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import sys
from collections.abc import Iterable, Iterator
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.signal import lfilter

from contact_residuals.base_state.estimator import BaseStateEstimator, estimate_base_state
from contact_residuals.contacts.detection import ContactDetector, DetectorConfig, moving_average
from contact_residuals.dynamics.floating_base import floating_base_terms
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.dynamics.spatial import quaternion_to_rotation
from contact_residuals.errors import ContactResidualsError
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
    with_estimated_base,
)
from contact_residuals.observers.residual import ResidualObserver

__all__ = [
    "BASE_STATE_MODES",
    "BASE_STATE_SETTLE_S",
    "EstimatorCovariance",
    "base_state_transient",
    "base_tracker_lag",
    "estimator_covariance",
    "detect",
    "estimate_chunks",
    "estimate_log",
    "noise_for_base_state",
    "run_on_log",
    "torque_hold_of",
    "with_base_state",
]

BASE_STATE_MODES = ("auto", "given", "imu")

#: Seconds at the start of a log with an estimated base state in which contact detection is
#: not evaluated: the base-state estimator's first samples (gyro bias, output tracker) move
#: ω0 by a few mrad/s and the r_ext moment by several N·m (measured, see the README). After
#: it the thresholds follow the estimator's covariance (:func:`base_state_transient`). 0.2 s:
#: with the GLR Kalman observer a standing Talos was flagged at 0.10-0.16 s in 1 of 5 seeds
#: with 0.1 s, in none of 20 contact-free logs with 0.2 s.
BASE_STATE_SETTLE_S = 0.2
#: the estimator's covariance is followed for at most this long (s)
TRANSIENT_HORIZON_S = 2.0

#: the base-state estimator's output-tracker bandwidth (Hz) as :func:`with_base_state` runs it
TRACKER_BANDWIDTH_HZ: float = (
    inspect.signature(BaseStateEstimator).parameters["velocity_bandwidth"].default
)
#: margin on the predicted tracker-lag error of the r_ext channels (:func:`base_tracker_lag`):
#: the thresholds follow ``LAG_MARGIN ×`` it (its prediction from the lagged estimate itself)
LAG_MARGIN = 2.0
#: the predicted tracker-lag error is followed by its maximum over the last LAG_WINDOW_S s
#: (an envelope: the observers filter the error, which lags the prediction)
LAG_WINDOW_S = 0.05
#: low-pass of the predicted error at this multiple of the tracker's frequency (the estimate's
#: differentiated noise is no lag). Measured on the 32 push logs of benchmark-noise seeds 0-5
#: (standard noise): false rises after a release 10 (no lag term) → 0 / 4 / 1 with no low-pass
#: / 1 × / 2 ×; the standing Talos' lag term ≤ 3.1 / 0.8 / 1.1 N on r_ext force
LAG_LOWPASS = 2.0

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


def with_base_state(
    robot: RobotModel, log: RobotLog, mode: str = "auto"
) -> tuple[RobotLog, dict[str, NDArray[Any]]]:
    """The log with the base state the residuals should use, and the estimated one.

    Args:
        robot: the robot of the log.
        log: the validated log.
        mode: ``"given"`` (the log's base state), ``"imu"`` (estimated by
            :class:`~contact_residuals.base_state.BaseStateEstimator` from the IMU, encoders
            and feet) or ``"auto"`` (estimated when the log has none).

    Returns:
        (log, estimated base keys; empty when the given base state is used).

    Raises:
        ContactResidualsError: unknown mode, no base state and no IMU, or ``given`` without one.
    """
    if mode not in BASE_STATE_MODES:
        raise ContactResidualsError(f"base state must be one of {', '.join(BASE_STATE_MODES)}")
    if mode == "given" or (mode == "auto" and log.base_given):
        if not log.base_given:
            raise ContactResidualsError("the log has no base state (use --base-state imu)")
        return log, {}
    if log.imu_frame is None or log.imu_angular_velocity is None:
        raise ContactResidualsError("the log has no IMU keys: cannot estimate the base state")
    if log.imu_linear_acceleration is None:  # pragma: no cover (io checks them together)
        raise ContactResidualsError("missing key 'imu_linear_acceleration'")
    init_q = log.base_quaternion[0] if log.base_given else None
    init_p = log.base_position[0] if log.base_given and log.base_position is not None else None
    est = estimate_base_state(
        robot, log.time, log.q, log.dq, log.imu_frame, log.imu_angular_velocity,
        log.imu_linear_acceleration, log.ft_frames, log.ft_force,
        initial_quaternion=init_q, initial_position=init_p, ft_moment=log.ft_moment,
    )  # fmt: skip
    est.pop("stance")
    new = dataclasses.replace(
        log,
        base_quaternion=est["base_quaternion"],
        base_angular_velocity=est["base_angular_velocity"],
        base_linear_velocity=est["base_linear_velocity"],
        base_position=est["base_position"],
        base_given=True,
    )
    return new, est


def noise_for_base_state(
    noise: SensorNoise, base_est: dict[str, NDArray[Any]], cov: EstimatorCovariance | None = None
) -> SensorNoise:
    """The noise model of the residuals' inputs given the base state they use.

    A measured (given) base state keeps ``noise`` (white base-velocity noise of its profile).
    An estimated one (``base_est``, from :func:`with_base_state`) has a slow error, not the
    profile's white noise: :func:`~contact_residuals.observers.noise.with_estimated_base`
    takes its random-walk part from the estimate's own high-frequency content and, with
    ``cov`` (:func:`estimator_covariance`), its white part from the estimator's covariance
    (velocity and gyro-bias std in F0): the error's level, as white noise an upper bound on
    what it passes at the observer's bandwidth. Measured (Kalman on the estimated base state,
    the 18 pushes per robot of ``benchmark-noise`` seeds 0-5, r_ext force / moment): the
    random walk alone 11.8 / 10.6 % on Talos, 15.5 / 14.3 % on G1 (its high gains pass the
    estimator's slow error during strong pushes, and a squatting Talos is flagged at the
    squat's start: the estimator's tracking lag); with the covariance's velocity std
    12.9 / 10.7 % and 14.3 / 12.8 %; the standard profile's white noise 13.4 / 10.9 % and
    14.3 / 12.1 %.
    """
    if not base_est:
        return noise
    out = with_estimated_base(
        noise, base_est["base_angular_velocity"], base_est["base_linear_velocity"]
    )
    if cov is None:
        return out
    return dataclasses.replace(
        out,
        base_angular_velocity=cov.angular_velocity_std.copy(),
        base_linear_velocity=cov.velocity_std.copy(),
        source=f"{out.source} (covariance)",
    )


@dataclasses.dataclass(frozen=True)
class EstimatorCovariance:
    """What the base-state estimator's covariance says about its output.

    Attributes:
        accel_bias_force: (T0, 3) per sample from the log's start, ``m √((R P_ba Rᵀ)_cc)``
            per F0 axis c (R = 0_R_I, P_ba the accelerometer-bias block): the force on the
            momentum of the estimated base acceleration's error while the bias converges.
        velocity_std: (3,) std of the velocity error in F0 at the end of the horizon
            (√diag(R_0W P_v R_0Wᵀ), the IMU velocity's block).
        angular_velocity_std: (3,) std of ω0's error in F0 then (the gyro-bias block).
    """

    accel_bias_force: NDArray[np.float64]
    velocity_std: NDArray[np.float64]
    angular_velocity_std: NDArray[np.float64]


def estimator_covariance(
    robot: RobotModel, log: RobotLog, horizon: float = TRANSIENT_HORIZON_S
) -> EstimatorCovariance:
    """Run :class:`~contact_residuals.base_state.BaseStateEstimator` over the first
    ``horizon`` s of a log (with its IMU keys and the *estimated* base state) and read its
    covariance (:class:`EstimatorCovariance`)."""
    if log.imu_frame is None or log.imu_angular_velocity is None:
        raise ContactResidualsError("the log has no IMU keys: no base-state covariance")
    assert log.imu_linear_acceleration is not None
    est = BaseStateEstimator(robot, log.imu_frame, feet=list(log.ft_frames), dt=log.dt)
    T0 = max(1, min(len(log), int(round(horizon / log.dt))))
    force = np.zeros((T0, 3))
    m = robot.total_mass
    base_R_imu = np.eye(3)
    world_R_base = np.eye(3)
    for k in range(T0):
        est.update(
            log.q[k], log.dq[k], log.imu_angular_velocity[k], log.imu_linear_acceleration[k],
            log.ft_force[k], t=float(log.time[k]),
        )  # fmt: skip
        world_R_base = quaternion_to_rotation(log.base_quaternion[k])
        base_R_imu = world_R_base.T @ est.imu_state[0]
        P_ba = est.covariance[-3:, -3:]
        var = np.einsum("ij,jk,ik->i", base_R_imu, P_ba, base_R_imu)
        force[k] = m * np.sqrt(np.maximum(var, 0.0))
    P = est.covariance
    var_v = np.einsum("ji,jk,ki->i", world_R_base, P[3:6, 3:6], world_R_base)
    var_w = np.einsum("ij,jk,ik->i", base_R_imu, P[-6:-3, -6:-3], base_R_imu)
    return EstimatorCovariance(
        force, np.sqrt(np.maximum(var_v, 0.0)), np.sqrt(np.maximum(var_w, 0.0))
    )


def base_state_transient(
    robot: RobotModel, cov: EstimatorCovariance, sigma: ArrayLike
) -> NDArray[np.float64]:
    """Std of the residuals' transient error while an estimated base state converges.

    The estimator learns its accelerometer bias from the leg kinematics over the first
    second; until then the bias error δb is an error of the estimated base acceleration, i.e.
    a force m δb on the momentum: per r_ext force channel ``cov.accel_bias_force`` (the
    correlation with the tilt error, which cancels part of the horizontal bias, is neglected:
    an upper bound). Measured: the r_ext force z error on standing Talos / G1 logs is 1-1.5 ×
    it at 0.1-0.3 s. Other channels: 0.

    Args:
        robot: the robot; cov: :func:`estimator_covariance` of the log.
        sigma: (n + 6,) the residuals' noise std (after the detector's smoothing): the
            transient is followed until it is < 0.1 σ on every force channel.

    Returns:
        (T0, n + 6) extra std per sample from the log's start.
    """
    n = robot.n
    s_force = np.asarray(sigma, dtype=float)[n + 3 : n + 6]
    f = cov.accel_bias_force
    small = np.flatnonzero(np.all(f < 0.1 * s_force, axis=1))
    T0 = int(small[0]) + 1 if small.size else f.shape[0]
    out = np.zeros((T0, n + 6))
    out[:, n + 3 :] = f[:T0]
    return out


def base_tracker_lag(
    robot: RobotModel,
    log: RobotLog,
    smoothing: int,
    window: float = 0.0,
    bandwidth: float = TRACKER_BANDWIDTH_HZ,
) -> NDArray[np.float64]:
    """Predicted error of the r_ext channels from the lag of the estimator's output tracker.

    The estimated ν0 = [ω0; v0] (F0) leaves :class:`~contact_residuals.base_state.
    BaseStateEstimator` through a critically damped α-β tracker of natural frequency
    w = 2π ``bandwidth``: its error to a base that accelerates is δν = −s²/(s + w)² ν
    (a rate change is followed only after ≈ 2/w), and the residuals, which differentiate the
    momentum, see ≈ d/dt(I0c δν) on r_ext (a robot swaying at 4 Hz after a push release:
    ≈ 0.2 of ν's amplitude, the 1-3 N on r_ext measured on G1 / Talos). Predicted from the
    estimate itself (the same tracker run on it gives −δν, up to a second-order error),
    differentiated, low-passed (:data:`LAG_LOWPASS`) and averaged over ``smoothing`` samples
    as the detector does. Assumed:
    I0c of the first sample (the composite inertia of a standing / pushed robot changes little)
    and the tracker's standing bandwidth (3× faster while a foot rolls: then an upper bound).

    Args:
        robot: the robot; log: the log with the *estimated* base state (F0: ω0, v0).
        smoothing: the detector's moving-average length (samples).
        window: the result is the maximum of |predicted error| over the last ``window`` s
            (causal envelope; 0: none).
        bandwidth: the tracker's natural frequency (Hz).

    Returns:
        (T, 6) |predicted error| of the smoothed r_ext [moment; force] channels (F0).
    """
    nu = np.hstack([log.base_angular_velocity, log.base_linear_velocity])
    T = nu.shape[0]
    w = 2.0 * np.pi * bandwidth
    dt = log.dt
    a, b = 2.0 * w * dt, w * w * dt
    x, rate = nu[0].copy(), np.zeros(6)
    lag = np.zeros_like(nu)
    for k in range(1, T):  # the estimator's tracker (filter_step._smooth) on its own output
        pred = x + rate * dt
        e = nu[k] - pred
        x = pred + a * e
        rate += b * e
        lag[k] = nu[k] - x
    I0c = floating_base_terms(robot, log.state(0)).I0c
    d_lag = np.zeros_like(lag)
    d_lag[1:] = np.diff(lag, axis=0) / dt
    # the estimate's own noise, differentiated, is no lag (the noise model covers it): a
    # critically damped low-pass at LAG_LOWPASS × w (a 4 Hz sway: 0.94 passed)
    g = LAG_LOWPASS * w * dt / (1.0 + LAG_LOWPASS * w * dt)
    for _ in range(2):
        d_lag = lfilter([g], [1.0, g - 1.0], d_lag, axis=0)
    err = np.abs(moving_average(d_lag @ I0c.T, smoothing))
    m = int(round(window / dt))
    if m > 1:
        from numpy.lib.stride_tricks import sliding_window_view

        padded = np.vstack([np.zeros((m - 1, 6)), err])
        err = sliding_window_view(padded, m, axis=0).max(axis=-1)
    return err


def detect(
    robot: RobotModel,
    log: RobotLog,
    R: NDArray[np.float64],
    sigma: ArrayLike,
    cov: EstimatorCovariance | None,
    settle: float = 0.0,
    config: DetectorConfig | None = None,
) -> tuple[NDArray[np.bool_], ContactDetector]:
    """Contact flags of a log's residuals with noise thresholds (``estimate``'s detection).

    Thresholds from the propagated noise (:meth:`ContactDetector.from_noise`); with an
    estimated base state they are raised while the estimator converges
    (:func:`base_state_transient`, on and off thresholds) and while its output tracker lags a
    base that accelerates (:data:`LAG_MARGIN` × :func:`base_tracker_lag` on r_ext, the
    on-threshold only: such an error starts no detection but does not end one, e.g. the sway
    after a push is released, which raised 10 false detections on 32 pushes 0.1-0.3 s after
    their release without it), and the detector starts after ``settle`` s (nothing is
    flagged before; the observers are warm by then, so no further warm-up is skipped).

    Args:
        robot, log: the robot and the log (with the base state the residuals used).
        R: (T, n + 6) residuals [r_int, r_ext moment, r_ext force].
        sigma: (n + 6,) their noise std after the detector's smoothing.
        cov: the estimator's covariance when the base state was estimated (None: given).
        settle: seconds not evaluated at the start.
        config: detector parameters.

    Returns:
        (flags (T,), the detector as used after ``settle``: thresholds, bias, config).
    """
    cfg = config or DetectorConfig()
    T = R.shape[0]
    k0 = int(np.searchsorted(log.time, log.time[0] + settle, side="left")) if settle > 0 else 0
    if k0:
        cfg = dataclasses.replace(cfg, ignore_first=0)
    det = ContactDetector.from_noise(sigma, cfg)
    if cov is not None:
        n = robot.n
        conv = np.zeros((T, n + 6))
        c = base_state_transient(robot, cov, sigma)[:T]
        conv[: c.shape[0]] = c
        extra = conv.copy()
        lag = base_tracker_lag(robot, log, cfg.smoothing, LAG_WINDOW_S)
        extra[:, n:] = np.hypot(conv[:, n:], (LAG_MARGIN / cfg.n_sigma) * lag)
        det = det.with_transient(extra[k0:], conv[k0:])
    flags = np.zeros(T, dtype=bool)
    if k0 < T:
        flags[k0:] = det.run(R[k0:])
    return flags, det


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
            estimate's measured random-walk error (:func:`noise_for_base_state`): the Kalman
            gains and the detection thresholds follow the estimator.
        calibration: detection thresholds from the propagated noise ("noise") or from the
            log's first second ("window", refused with a warning when it holds a contact).
        base_state: ``"auto"``, ``"given"`` or ``"imu"`` (see :func:`with_base_state`).
        settle_s: seconds at the log's start not evaluated for contacts (default:
            :data:`BASE_STATE_SETTLE_S` with an estimated base state, else 0; recorded in
            the metadata as ``detection_settle_s``). After it, with an estimated base state,
            the thresholds follow the estimator's covariance (:func:`detect`).

    Returns:
        The estimate dictionary (DESIGN.md keys).
    """
    log, base_est = with_base_state(robot, log, base_state)
    settle = settle_s if settle_s is not None else (BASE_STATE_SETTLE_S if base_est else 0.0)
    hold = torque_hold or torque_hold_of(log)
    dt = log.dt
    T, n = len(log), robot.n
    kind = observer or ("kalman" if noise is not None else "first-order")
    cov = estimator_covariance(robot, log) if base_est else None
    sensor_noise = noise_for_base_state(
        resolve_noise(noise, log, robot.joint_names, log.ft_frames), base_est, cov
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
    sigma = observer_noise_std(obs, m_noise, smoothing)
    out["residual_noise_std"] = observer_noise_std(obs, m_noise)
    out["metadata"] = np.array(
        json.dumps(
            {
                "observer": kind,
                "noise_model": sensor_noise.as_dict(),
                "gains_L1": obs.L1.tolist() if isinstance(obs, KalmanResidualObserver) else None,
                "gains_L2": obs.L2.tolist() if isinstance(obs, KalmanResidualObserver) else None,
                "gains_L3": obs.L3.tolist() if isinstance(obs, KalmanResidualObserver) else None,
                "base_state": "estimated" if base_est else "given",
                "detection_settle_s": settle,
            }
        )
    )
    if localize:
        from contact_residuals.contacts.log_localization import localize_log

        flags, detector = (None, None)
        if calibration == "noise":
            flags, detector = detect(robot, log, R, sigma, cov, settle)
        loc = localize_log(
            robot,
            log,
            out,
            contact_detected=flags,
            detector=detector,
            progress=progress,
            residual_noise=sigma,
            calibration=calibration,
            force_window=KALMAN_FORCE_WINDOW if kind.startswith("kalman") else None,
            settle_time=settle,
        )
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
) -> Iterator[dict[str, NDArray[Any]]]:
    """:func:`estimate_log` on a log given as consecutive chunks, in memory of one chunk.

    Args:
        robot: the robot (chunks in its joint order).
        chunks: (segment, chunk) pairs as yielded by :func:`~contact_residuals.io.bags.iter_bag`;
            a new segment restarts the observers (warm start), chunks of one segment continue
            them.
        gain_internal, gain_external, classical, friction, torque_hold, wrench_hold,
        gain_classical: as :func:`estimate_log`.

    Yields:
        One estimate dictionary per chunk (``time``, ``r_int``, ``r_ext_force``,
        ``r_ext_moment``, ``r_classical`` when classical), equal to the rows of
        :func:`estimate_log` on the joined segment.
    """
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
