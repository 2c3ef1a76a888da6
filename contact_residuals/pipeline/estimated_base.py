"""The estimated base state in the pipeline: a log without base state gets one from the IMU,
the encoders and the feet (:mod:`contact_residuals.base_state`), and the residuals' noise
model and contact detection then follow that estimate's own errors — its covariance while it
converges, the random walk of its slow error, the lag of its output tracker when the base
accelerates — instead of the white base-velocity noise of a given base state.
"""

from __future__ import annotations

import dataclasses
import inspect
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_residuals.base_state.estimator import (
    BaseStateEstimator,
    estimate_base_state,
    noise_from_log,
)
from contact_residuals.contacts.detection import ContactDetector, DetectorConfig, moving_average
from contact_residuals.dynamics.floating_base import floating_base_terms
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.dynamics.spatial import quaternion_to_rotation
from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.log import RobotLog
from contact_residuals.observers.noise import (
    SensorNoise,
    robust_sigma,
    with_estimated_base,
)

__all__ = [
    "BASE_STATE_MODES",
    "BASE_STATE_SETTLE_S",
    "EstimatorCovariance",
    "base_state_transient",
    "base_tracker_lag",
    "estimator_covariance",
    "detect",
    "noise_for_base_state",
    "tracker_bandwidth_for",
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
#: fewest samples from which the white level of an estimate is measured (robust_sigma)
MIN_NOISE_SAMPLES = 8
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


def tracker_bandwidth_for(observer: str) -> float:
    """Bandwidth (Hz) of the estimator's output tracker for the residuals of ``observer``.

    The first-order residual passes the white noise of its inputs up to far above its gain,
    so it gets ν0 through the tracker (:data:`TRACKER_BANDWIDTH_HZ`). The Kalman observers
    filter the momentum's white noise themselves, and a tracker's lag is a colored error
    their noise model does not hold: they get the filter's own ν0 (0: no tracker). Measured
    (``benchmarks/bench_base_state.py``, pushed Talos / G1, seeds 1-2, r_ext error with the
    estimated over the given base state, same Kalman gains): tracked 1.4 / 2.4 × on the
    force and 1.4 / 4.1 × on the moment (a tracked base that rocks lags), untracked
    0.95 / 0.82 and 1.25 / 1.09 ×.
    """
    return TRACKER_BANDWIDTH_HZ if observer == "first-order" else 0.0


def base_state_feet(
    robot: RobotModel, log: RobotLog, samples: int | None = None
) -> tuple[tuple[str, ...], NDArray[np.float64], NDArray[np.float64] | None, dict[str, Any]]:
    """The feet the base-state estimator anchors on and their loads: the log's F/T sensors,
    or on a robot without foot F/T (a log without ``ft_*`` keys) its feet with the loads
    their legs' joint torques hold
    (:func:`~contact_residuals.contacts.foot_reactions.static_foot_wrenches`, from the
    encoders, motor torques and accelerometer: the residuals, which would give them better,
    need the base state first).

    Args:
        robot, log: the robot and its log.
        samples: the first ``samples`` samples only (None: all of them).

    Returns:
        (foot frames, force (T, k, 3), moment (T, k, 3) or None) in the feet's frames (a
        point foot's force in its level contact frame, whose z is the ground normal), and
        the estimator's options they need: point feet have no sole to lie flat, so the
        level-ground constraint (a stance sole's normal is the world's z) is off for them.
    """
    T = len(log) if samples is None else min(len(log), samples)
    if log.k or log.imu_frame is None or log.imu_linear_acceleration is None:
        return tuple(log.ft_frames), log.ft_force[:T], log.ft_moment[:T], {}
    from contact_residuals.contacts.foot_reactions import static_foot_wrenches
    from contact_residuals.contacts.known_contacts import known_contacts

    feet = known_contacts(robot, ()).estimated
    if not feet:
        return (), log.ft_force[:T], log.ft_moment[:T], {}
    force, moment = static_foot_wrenches(
        robot, feet, log.q[:T], log.tau_motor[:T], log.imu_frame, log.imu_linear_acceleration[:T],
        level_point_feet=True,  # a point foot's normal: the ground's, not its shank's z
    )  # fmt: skip
    options = {"level_ground": False} if any(f.kind == "point" for f in feet) else {}
    return tuple(f.frame for f in feet), force, moment, options


def with_base_state(
    robot: RobotModel,
    log: RobotLog,
    mode: str = "auto",
    velocity_bandwidth: float = TRACKER_BANDWIDTH_HZ,
) -> tuple[RobotLog, dict[str, NDArray[Any]]]:
    """The log with the base state the residuals should use, and the estimated one.

    Args:
        robot: the robot of the log.
        log: the validated log.
        mode: ``"given"`` (the log's base state), ``"imu"`` (estimated by
            :class:`~contact_residuals.base_state.BaseStateEstimator` from the IMU, encoders
            and feet) or ``"auto"`` (estimated when the log has none).
        velocity_bandwidth: the estimator's output tracker on ω0, v0 (Hz; 0: none), see
            :func:`tracker_bandwidth_for`.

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
    frames, force, moment, feet_options = base_state_feet(robot, log)
    est = estimate_base_state(
        robot, log.time, log.q, log.dq, log.imu_frame, log.imu_angular_velocity,
        log.imu_linear_acceleration, frames, force,
        initial_quaternion=init_q, initial_position=init_p, ft_moment=moment,
        velocity_bandwidth=velocity_bandwidth, **feet_options,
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
    noise: SensorNoise,
    base_est: dict[str, NDArray[Any]],
    cov: EstimatorCovariance | None = None,
    velocity_bandwidth: float = TRACKER_BANDWIDTH_HZ,
) -> SensorNoise:
    """The noise model of the residuals' inputs given the base state they use.

    A measured (given) base state keeps ``noise`` (white base-velocity noise of its profile).
    An estimated one (``base_est``, from :func:`with_base_state`):

    * untracked (``velocity_bandwidth`` 0, what a Kalman observer gets,
      :func:`tracker_bandwidth_for`): the estimate carries the gyro's and the leg
      kinematics' white noise; per F0 axis its white level is measured from the estimate
      itself (:func:`~contact_residuals.observers.noise.robust_sigma`), the covariance's
      velocity and gyro-bias std (``cov``, :func:`estimator_covariance`: the slow error, as
      white noise) added in quadrature; no random walk.
    * tracked (the first-order observer's): a slow error, not white noise:
      :func:`~contact_residuals.observers.noise.with_estimated_base` takes its random-walk
      part from the estimate's own high-frequency content and, with ``cov``, its white part
      from the covariance (velocity and gyro-bias std in F0).
    """
    if not base_est:
        return noise
    w, v = base_est["base_angular_velocity"], base_est["base_linear_velocity"]
    short = len(w) < MIN_NOISE_SAMPLES  # too short to measure: the covariance's level alone
    if short and cov is None:
        raise ContactResidualsError(
            f"the estimated base state has {len(w)} samples: its noise level needs at "
            f"least {MIN_NOISE_SAMPLES} (or the estimator's covariance)"
        )
    if velocity_bandwidth <= 0.0:
        sw, sv = (np.zeros(3), np.zeros(3)) if short else (robust_sigma(w), robust_sigma(v))
        if cov is not None:
            sw, sv = np.hypot(sw, cov.angular_velocity_std), np.hypot(sv, cov.velocity_std)
        return dataclasses.replace(
            noise,
            base_angular_velocity=sw,
            base_linear_velocity=sv,
            base_angular_velocity_walk=np.zeros(3),
            base_linear_velocity_walk=np.zeros(3),
            source=f"{noise.source}+estimated base (untracked)",
        )
    if short:
        out = dataclasses.replace(
            noise,
            base_angular_velocity_walk=np.zeros(3),
            base_linear_velocity_walk=np.zeros(3),
            source=f"{noise.source}+estimated base",
        )
    else:
        out = with_estimated_base(noise, w, v)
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
        accel_bias_moment: (T0, 3) the same force's moment about F0's origin (it acts at the
            centre of mass c: ``√(Σ_j (m [c]×)_ij² (R P_ba Rᵀ)_jj)``, c from the composite
            inertia I0c of the first sample, per-axis errors taken independent).
    """

    accel_bias_force: NDArray[np.float64]
    velocity_std: NDArray[np.float64]
    angular_velocity_std: NDArray[np.float64]
    accel_bias_moment: NDArray[np.float64]


def estimator_covariance(
    robot: RobotModel, log: RobotLog, horizon: float = TRANSIENT_HORIZON_S
) -> EstimatorCovariance:
    """Run :class:`~contact_residuals.base_state.BaseStateEstimator` over the first
    ``horizon`` s of a log (with its IMU keys and the *estimated* base state) and read its
    covariance (:class:`EstimatorCovariance`), with the noise model
    :func:`~contact_residuals.base_state.estimate_base_state` measures from the log."""
    if log.imu_frame is None or log.imu_angular_velocity is None:
        raise ContactResidualsError("the log has no IMU keys: no base-state covariance")
    assert log.imu_linear_acceleration is not None
    noise = noise_from_log(log.imu_angular_velocity, log.imu_linear_acceleration, log.dq)
    T0 = max(1, min(len(log), int(round(horizon / log.dt))))
    frames, feet_force, _, feet_options = base_state_feet(robot, log, T0)
    est = BaseStateEstimator(
        robot, log.imu_frame, feet=list(frames), dt=log.dt, noise=noise, **feet_options
    )
    force = np.zeros((T0, 3))
    m = robot.total_mass
    base_R_imu = np.eye(3)
    world_R_base = np.eye(3)
    for k in range(T0):
        est.update(
            log.q[k], log.dq[k], log.imu_angular_velocity[k], log.imu_linear_acceleration[k],
            feet_force[k], t=float(log.time[k]),
        )  # fmt: skip
        world_R_base = quaternion_to_rotation(log.base_quaternion[k])
        base_R_imu = world_R_base.T @ est.imu_state[0]
        P_ba = est.covariance[-3:, -3:]
        var = np.einsum("ij,jk,ik->i", base_R_imu, P_ba, base_R_imu)
        force[k] = m * np.sqrt(np.maximum(var, 0.0))
    P = est.covariance
    var_v = np.einsum("ji,jk,ki->i", world_R_base, P[3:6, 3:6], world_R_base)
    var_w = np.einsum("ij,jk,ik->i", base_R_imu, P[-6:-3, -6:-3], base_R_imu)
    # I0c = [[Ī, m [c]×], [m [c]×ᵀ, m 1]] in F0 ([angular; linear]): the force m δb at the CoM
    lever = floating_base_terms(robot, log.state(0)).I0c[0:3, 3:6] / m
    moment = np.sqrt((force**2) @ (lever**2).T)
    return EstimatorCovariance(
        force, np.sqrt(np.maximum(var_v, 0.0)), np.sqrt(np.maximum(var_w, 0.0)), moment
    )


def base_state_transient(
    robot: RobotModel, cov: EstimatorCovariance, sigma: ArrayLike
) -> NDArray[np.float64]:
    """Std of the residuals' transient error while an estimated base state converges.

    The estimator learns its accelerometer bias from the leg kinematics over the first
    second; until then the bias error δb is an error of the estimated base acceleration, i.e.
    a force m δb at the centre of mass on the momentum: per r_ext force channel
    ``cov.accel_bias_force``, per moment channel its moment about F0's origin
    ``cov.accel_bias_moment`` (the correlation with the tilt error, which cancels part of
    the horizontal bias, is neglected: an upper bound). Measured: the r_ext force z error on
    standing Talos / G1 logs is 1-1.5 × it at 0.1-0.3 s; a Talos whose estimated v0 error
    fell from 7.6 to 4.1 mm/s over 0.15-0.225 s showed 7.3 N on r_ext force x and 1.3 N·m
    on moment y (CoM ≈ 0.17 m above F0's origin), flagged before the moment channels had
    this term. r_int channels: 0.

    Args:
        robot: the robot; cov: :func:`estimator_covariance` of the log.
        sigma: (n + 6,) the residuals' noise std (after the detector's smoothing): the
            transient is followed until it is < 0.1 σ on every r_ext channel.

    Returns:
        (T0, n + 6) extra std per sample from the log's start.
    """
    n = robot.n
    s_ext = np.asarray(sigma, dtype=float)[n : n + 6]
    f = np.hstack([cov.accel_bias_moment, cov.accel_bias_force])
    small = np.flatnonzero(np.all(f < 0.1 * s_ext, axis=1))
    T0 = int(small[0]) + 1 if small.size else f.shape[0]
    out = np.zeros((T0, n + 6))
    out[:, n:] = f[:T0]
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
    BaseStateEstimator` through a critically damped tracker of natural frequency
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
    steps = np.diff(log.time)
    x, rate = nu[0].copy(), np.zeros(6)
    lag = np.zeros_like(nu)
    for k in range(1, T):  # the estimator's tracker (filter_step.track_output) on its output
        h = steps[k - 1]
        ex = np.exp(-w * h)
        pred = x + rate * h
        e = nu[k] - pred
        x = pred + (1.0 - ex * ex) * e
        rate += (1.0 - ex) ** 2 / h * e
        lag[k] = nu[k] - x
    I0c = floating_base_terms(robot, log.state(0)).I0c
    d_lag = np.zeros_like(lag)
    d_lag[1:] = np.diff(lag, axis=0) / steps[:, None]
    # the estimate's own noise, differentiated, is no lag (the noise model covers it): a
    # critically damped low-pass at LAG_LOWPASS × w (a 4 Hz sway: 0.94 passed)
    g = LAG_LOWPASS * w * dt / (1.0 + LAG_LOWPASS * w * dt)
    from scipy.signal import lfilter  # lazily: scipy.signal takes ~1 s to import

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
    velocity_bandwidth: float = TRACKER_BANDWIDTH_HZ,
    jumps: tuple[ArrayLike, ArrayLike, float] | None = None,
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
        velocity_bandwidth: the estimator's output tracker (Hz) as :func:`with_base_state`
            ran it. 0 (untracked, the Kalman observers'): the lag term of an 8 Hz tracker
            (:data:`TRACKER_BANDWIDTH_HZ`) is kept as a bound on the untracked estimate's own
            error while the base accelerates (the sway after a release: feet turning in a
            compliant floor, the filter's response). Measured (``benchmark-localization
            --base-state imu``, Talos, seeds 1-2, 200 pushes each): false detections 1 / 8 →
            0 / 0, rises 0.06-0.25 s after a release 16 / 19 → 1 / 0, within 3 cm 96.0 / 96.0 %
            unchanged, detection delay max 31 / 26 → 36 / 27 ms.
        jumps: the Kalman observer's GLR evidence ``(statistic (T,), jumped level (T, n + 6),
            threshold)`` (:meth:`ContactDetector.with_jumps`), None: thresholds only.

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
        # untracked (Kalman): the term at the tracker's frequency bounds the estimate's own
        # error while the base accelerates (see the docstring)
        bw = velocity_bandwidth if velocity_bandwidth > 0.0 else TRACKER_BANDWIDTH_HZ
        lag = base_tracker_lag(robot, log, cfg.smoothing, LAG_WINDOW_S, bandwidth=bw)
        extra[:, n:] = np.hypot(conv[:, n:], (LAG_MARGIN / cfg.n_sigma) * lag)
        det = det.with_transient(extra[k0:], conv[k0:])
    flags = np.zeros(T, dtype=bool)
    if jumps is not None:
        det = det.with_jumps(jumps[2])
    if k0 < T:
        if jumps is None:
            flags[k0:] = det.run(R[k0:])
        else:
            st, lv = np.asarray(jumps[0]), np.asarray(jumps[1])
            flags[k0:] = det.run(R[k0:], st[k0:], lv[k0:])
    return flags, det
