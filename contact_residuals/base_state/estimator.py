"""Base state from an IMU at any URDF frame, the joint encoders and the loaded feet.

:class:`BaseStateEstimator` is the contact-aided right-invariant EKF of Hartley, Ghaffari,
Eustice & Grizzle, *Contact-aided invariant extended Kalman filtering for robot state
estimation* (IJRR 2020), with two additions for humanoids with F/T-sensed flat feet:

* State (on the IMU frame I, as in the reference): world_R_I, the velocity and position of
  I's origin, the positions d_k of the stance feet (F/T frame origins), all in the world,
  as one element of SE_{2+K}(3); the gyro and accelerometer biases (Euclidean, "imperfect"
  InEKF). Error covariance of the right-invariant error η = X̂ X⁻¹ (15 + 3K).
* Process model: the IMU strapdown equations driven by the gyro and the accelerometer
  (bias-corrected), feet fixed up to a random walk, biases random walks. Φ = I + A dt +
  A² dt²/2 with Hartley's state-independent A (except the bias columns).
* Measurements: (1) each stance foot's position in I from the encoders, y = Rᵀ(d_k − p)
  (right-invariant, H = [0 0 I −I]); (2) *beyond the reference*: the sole normal of the stance
  feet in I from the encoders equals world up (level ground, flat foot): y = Rᵀ e_z, also
  right-invariant, H = −[e_z]× on ξ_R. (2) makes roll, pitch and the horizontal
  accelerometer bias observable: without it a 0.05 m/s² accelerometer bias is an
  unobservable 0.3° tilt error.
* Contacts: stance from the F/T normal force with hysteresis and a friction-cone test
  (:mod:`.stance`); a new contact is augmented as in the reference (d = p + R s, ξ_d = ξ_p);
  a stance foot whose position innovation fails a χ² test (slipping, rolling, wrong stance
  flag) is not fused and is re-anchored where it is now. A lifted foot is dropped.
* Rolling feet (*beyond the reference*, :mod:`.contact_point`): the anchored point of a
  stance foot is its centre of pressure on the sole (from the F/T force and moment), which
  is the still edge of a foot rocking on its heel or toe, and the anchor d_k follows the
  CoP through the rigid foot while it is flat; a foot whose world tilt rate (encoders +
  gyro) exceeds a threshold is left out of the sole-normal measurement and the ω0 fusion
  until 0.3 s after it stops rolling, and meanwhile (or while a foot is off) the output
  trackers run 3× faster.
  (Measured on G1 pushed, rocking on its heels for ≈ 10 s: roll/pitch RMS 0.14° → 0.02°,
  v0 2.9 → 1.8 mm/s; ``benchmarks/bench_base_state.py``.)
* Output ω0 (*beyond the reference*, which outputs the bias-corrected gyro): fused with each
  flat stance foot's encoder rate (−ω of the foot relative to F0) by inverse variances, the
  foot's variance raised by the square of its own low-passed world tilt rate (a foot turning
  in a compliant floor is not still); then an optional critically damped output tracker on
  ω0 and v0 (``velocity_bandwidth``; the pipeline uses it for the first-order residual only).

The IMU need not be on the base: the filter runs on the IMU frame and the base state is
obtained through the encoders (Talos's ``imu_link`` hangs on ``torso_2_link``). Outputs
follow DESIGN.md: quaternion (x, y, z, w) world_R_base, ω0 and the velocity of F0's origin
in F0, F0's origin in the world. Yaw and horizontal position are not observable: they
start at the given values (default: yaw 0, the stance feet centred on the world origin,
the lowest stance sole at z = 0).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba.core.errors import NumbaError
from numpy.typing import ArrayLike, NDArray

from contact_residuals.base_state import contact_point as CP
from contact_residuals.base_state import filter_step as F
from contact_residuals.base_state import inekf as I
from contact_residuals.base_state.kinematics import chain_bodies
from contact_residuals.base_state.stance import StanceThresholds
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.dynamics.spatial import quaternion_to_rotation
from contact_residuals.errors import ContactResidualsError

__all__ = [
    "BaseStateEstimator",
    "BaseStateNoise",
    "BaseStateOutput",
    "estimate_base_state",
    "noise_from_log",
    "white_level",
]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class BaseStateNoise:
    """Noise model of the filter (standard deviations).

    Attributes:
        gyro: gyroscope white noise per sample at ``dt`` (rad/s).
        accel: accelerometer white noise per sample at ``dt`` (m/s²).
        gyro_bias_walk: gyro bias random walk (rad/s/√s).
        accel_bias_walk: accelerometer bias random walk (m/s²/√s).
        foot_walk: random walk of a stance foot's position (m/√s): soft ground, rolling.
        kinematics: foot position measurement in I (m): encoder noise and model error.
        tilt: sole-normal measurement (rad): floor slope, sole rolling in a soft floor.
        foot_rate: angular velocity of a flat stance foot relative to the base from the
            encoders, per axis (rad/s; ≈ √2 × the dq noise).
        gyro_bias: prior std of the gyro bias (rad/s); accel_bias: of the accel bias (m/s²).
        initial_tilt, initial_yaw (rad), initial_velocity (m/s), initial_position (m):
            prior stds of the first sample's estimate.
    """

    gyro: float = 2e-3
    accel: float = 0.02
    gyro_bias_walk: float = 1e-4
    accel_bias_walk: float = 1e-3
    foot_walk: float = 2e-4
    kinematics: float = 1e-3
    tilt: float = 2e-2
    foot_rate: float = 1.5e-3
    gyro_bias: float = 2e-3
    accel_bias: float = 0.05
    initial_tilt: float = 0.02
    initial_yaw: float = 1e-3
    initial_velocity: float = 0.05
    initial_position: float = 1e-3


@dataclass
class BaseStateOutput:
    """The base state after an update (views, overwritten by the next update).

    Attributes:
        base_quaternion: (4,) x, y, z, w, world_R_base.
        base_angular_velocity: (3,) ω0 in F0.
        base_linear_velocity: (3,) velocity of F0's origin in F0.
        base_position: (3,) F0's origin in the world.
    """

    base_quaternion: Array
    base_angular_velocity: Array
    base_linear_velocity: Array
    base_position: Array


class BaseStateEstimator:
    """Contact-aided invariant EKF for the floating base (see the module docstring).

    Args:
        robot: the robot (floating base).
        imu_frame: URDF link or fixed frame of the IMU (its axes and origin).
        feet: F/T frames of the feet (z axis: sole normal into the foot); default the
            robot's feet.
        dt: nominal sample period (s), used when no timestamp is given and to scale the
            per-sample IMU noise.
        noise: the filter's noise model.
        stance: stance thresholds (default: 10 % / 4 % of the weight, μ = 0.6).
        level_ground: fuse the sole normals of stance feet as world up (flat feet on a
            level floor). Turn off on slopes or stairs: roll and pitch then rest on the
            accelerometer alone.
        gate: χ² threshold (3 dof) on a stance foot's position innovation.
        gate_tilt: χ² threshold (2 dof) on the sole-normal innovation (a rolling foot).
        slip: slip threshold (m) on a stance foot's position innovation low-passed over
            20 ms: a foot that slips is left out for 0.1 s, then re-anchored.
        rolling_feet: anchor each stance foot at its centre of pressure (needs the F/T
            moments, else the F/T origin) and gate rolling feet (see the module docstring);
            False: the reference's F/T-origin anchors, every stance foot taken as flat.
        sole_depth: distance (m) from the F/T frame origins down to the sole plane along
            their −z (0: the F/T frames lie on the soles, as the robots' sole frames).
        roll_rate: world tilt rate (rad/s, low-passed over 20 ms) above which a foot rolls.
        roll_hold: seconds a foot stays "rolling" after its last excess of ``roll_rate``.
        velocity_bandwidth: natural frequency (Hz) of the critically damped tracker on the
            output ω0 and v0 (0: off, ω0 is then the bias-corrected gyro as in the reference).
        linear_velocity_bandwidth: the v0 tracker's own (Hz; default: velocity_bandwidth).
        rolling_bandwidth_factor: both trackers' bandwidths are multiplied by it while a
            stance foot rolls or a foot is off (a rocking base accelerates fast; measured on
            G1 pushed: 3 gives v0 1.8 mm/s instead of 2.7, r_ext moment error ratio 0.85
            instead of 1.14; standing unchanged). 3.6 since the tracker's poles sit exactly
            at the bandwidth: its former first-order gains put them, at 1 kHz, at 0.72 and
            1.66 × 3 ω_n (mean 3.6 ω_n), where the figures above were measured.
        initial_yaw: yaw of the base at the first sample (rad); default 0.
        initial_position: base position at the first sample (world); default: the stance
            feet centred on the world origin, the lowest stance sole at z = 0.
    """

    def __init__(
        self,
        robot: RobotModel,
        imu_frame: str,
        feet: Sequence[str] | None = None,
        dt: float = 1e-3,
        noise: BaseStateNoise | None = None,
        stance: StanceThresholds | None = None,
        level_ground: bool = True,
        gate: float = 30.0,
        gate_tilt: float = 9.0,
        velocity_bandwidth: float = 8.0,
        linear_velocity_bandwidth: float | None = None,
        rolling_bandwidth_factor: float = 3.6,
        slip: float = 1.5e-3,
        rolling_feet: bool = True,
        sole_depth: float = 0.0,
        roll_rate: float = 0.01,
        roll_hold: float = 0.3,
        initial_yaw: float | None = None,
        initial_position: ArrayLike | None = None,
    ) -> None:
        if not robot.floating:
            raise ContactResidualsError("BaseStateEstimator needs a floating-base robot")
        if not (dt > 0 and np.isfinite(dt)):
            raise ContactResidualsError(f"dt must be > 0, got {dt}")
        feet = tuple(f for f in (robot.feet if feet is None else feet) if f)
        if not feet:
            raise ContactResidualsError("BaseStateEstimator needs at least one foot F/T frame")
        if isinstance(imu_frame, str) is False:
            raise ContactResidualsError("imu_frame must be a frame name")
        frames = [robot.frame(imu_frame), *(robot.frame(f) for f in feet)]
        self.robot = robot
        self.imu_frame = imu_frame
        self.feet = feet
        self.k = k = len(feet)
        self.noise = noise or BaseStateNoise()
        self.stance_thresholds = stance or StanceThresholds.for_weight(robot.total_mass * 9.81)
        nb = robot.nbodies
        bodies = [fr.body for fr in frames]
        chain = chain_bodies(robot, bodies)
        self._ci = np.ascontiguousarray(
            np.concatenate(
                [
                    [nb, k, len(chain)],
                    robot.tree_int.reshape(-1),
                    chain,
                    np.array(bodies, dtype=np.int64),
                ]
            ).astype(np.int64)
        )
        nz = self.noise
        th = self.stance_thresholds
        par = np.zeros(I.NPAR)
        par[I.P_GYRO], par[I.P_ACC] = nz.gyro, nz.accel
        par[I.P_BG], par[I.P_BA] = nz.gyro_bias_walk, nz.accel_bias_walk
        par[I.P_FOOT], par[I.P_KIN], par[I.P_TILT] = nz.foot_walk, nz.kinematics, nz.tilt
        par[I.P_ON], par[I.P_OFF], par[I.P_MU] = th.on, th.off, th.friction
        par[I.P_GATE], par[I.P_LEVEL], par[I.P_DT] = gate, float(level_ground), dt
        par[I.P_GATE_TILT] = gate_tilt
        par[I.P_FOOT_RATE] = nz.foot_rate
        par[I.P_WN] = 2.0 * np.pi * velocity_bandwidth
        par[I.P_SLIP], par[I.P_SLIP_TAU], par[I.P_SLIP_HOLD] = slip, 0.02, 0.1  # s
        par[I.P_TILT0], par[I.P_V0] = nz.initial_tilt, nz.initial_velocity
        par[I.P_BG0], par[I.P_BA0] = nz.gyro_bias, nz.accel_bias
        par[I.P_YAW0], par[I.P_P0] = nz.initial_yaw, nz.initial_position
        if initial_yaw is not None:
            par[I.P_HAS_YAW], par[I.P_YAW] = 1.0, float(initial_yaw)
        if initial_position is not None:
            pos = np.asarray(initial_position, dtype=float)
            if pos.shape != (3,) or not np.all(np.isfinite(pos)):
                raise ContactResidualsError("initial_position must be a finite 3-vector")
            par[I.P_HAS_POS] = 1.0
            par[I.P_POS : I.P_POS + 3] = pos
        if not np.all(np.isfinite(par)) or np.any(par[:7] <= 0):
            raise ContactResidualsError("noise standard deviations must be finite and > 0")
        rpar = np.zeros(CP.ROLL_PARAMETERS)
        rpar[CP.R_COP], rpar[CP.R_SOLE], rpar[CP.R_CMAX] = float(rolling_feet), sole_depth, 0.3
        rate = roll_rate if rolling_feet else 1e300  # off: no foot ever rolls
        rpar[CP.R_RATE], rpar[CP.R_TAU], rpar[CP.R_HOLD] = rate, 0.02, roll_hold  # s
        vbw = velocity_bandwidth if linear_velocity_bandwidth is None else linear_velocity_bandwidth
        rpar[CP.R_WN_V] = 2.0 * np.pi * vbw
        rpar[CP.R_WN_ROLL] = rolling_bandwidth_factor
        rpar[CP.R_SETTLE] = 0.5  # s
        rpar[CP.R_RATE_NOISE] = float(np.hypot(self.noise.gyro, self.noise.foot_rate))
        if not (
            np.isfinite(sole_depth)
            and roll_rate > 0
            and roll_hold >= 0
            and rolling_bandwidth_factor > 0
            and (linear_velocity_bandwidth is None or linear_velocity_bandwidth >= 0)
        ):
            raise ContactResidualsError(
                "sole_depth must be finite, roll_rate and rolling_bandwidth_factor > 0, "
                "roll_hold and linear_velocity_bandwidth >= 0"
            )
        self._no_moment = np.zeros((k, 3))
        self._cf = np.ascontiguousarray(
            np.concatenate(
                [
                    robot.tree_float.reshape(-1),
                    np.concatenate([fr.body_R_frame.reshape(-1) for fr in frames]),
                    np.concatenate([fr.body_p_frame.reshape(-1) for fr in frames]),
                    par,
                    rpar,
                ]
            )
        )
        # one packed memory (constants | state | covariance | work | output): one array argument
        self._mem = F.pack_memory(self._ci, self._cf)
        nc = F.constants_size(self._mem)
        ns, ne = I.state_size(k), I.error_size(k)
        self._xs = self._mem[nc : nc + ns]
        self._P = self._mem[nc + ns : nc + ns + ne * ne].reshape(ne, ne)
        self._outbuf = self._mem[-I.OUT_SIZE :]
        st = 15 + 3 * k + 11
        self._used = self._xs[st + 2 * k : st + 3 * k]
        self._out = BaseStateOutput(
            self._outbuf[0:4], self._outbuf[4:7], self._outbuf[7:10], self._outbuf[10:13]
        )
        self.reset()

    def reset(self) -> None:
        """Forget the state: the next update initializes the filter."""
        self._xs[:] = 0.0
        self._xs[15 + 3 * self.k + 6] = np.nan  # t_prev
        self._P[:] = 0.0

    # ------------------------------------------------------------------ state views
    @property
    def gyro_bias(self) -> Array:
        """(3,) estimated gyro bias, IMU frame (rad/s)."""
        o = 15 + 3 * self.k
        return self._xs[o : o + 3].copy()

    @property
    def accel_bias(self) -> Array:
        """(3,) estimated accelerometer bias, IMU frame (m/s²)."""
        o = 15 + 3 * self.k
        return self._xs[o + 3 : o + 6].copy()

    @property
    def covariance(self) -> Array:
        """(15 + 3K)² covariance of [ξ_R, ξ_v, ξ_p, ξ_d1..K, ζ_g, ζ_a] (right-invariant)."""
        return self._P.copy()

    @property
    def stance(self) -> NDArray[np.bool_]:
        """(K,) the feet whose kinematics were fused in the last update."""
        return self._used > 0.5

    @property
    def imu_state(self) -> tuple[Array, Array, Array]:
        """(world_R_I (3, 3), velocity (3,), position (3,)) of the IMU frame, world."""
        return self._xs[0:9].reshape(3, 3).copy(), self._xs[9:12].copy(), self._xs[12:15].copy()

    # ------------------------------------------------------------------ update
    def update(
        self,
        q: Array,
        dq: Array,
        gyro: Array,
        accel: Array,
        ft_force: Array,
        t: float | None = None,
        ft_moment: Array | None = None,
    ) -> BaseStateOutput:
        """Process one sample.

        Args:
            q, dq: joint positions and velocities (n,), robot order.
            gyro: (3,) angular velocity of the IMU frame w.r.t. the world, IMU frame (rad/s).
            accel: (3,) specific force of the IMU origin, IMU frame (m/s²).
            ft_force: (K, 3) foot F/T forces (the floor on the foot), sensor frames (N).
            t: timestamp (s); default the previous one plus the nominal dt.
            ft_moment: (K, 3) foot F/T moments (sensor frames, N·m) for the centres of
                pressure; default none (each foot anchored at its F/T origin).

        Returns:
            The base state (views, overwritten by the next update).

        Raises:
            ContactResidualsError: wrong sizes, NaN/Inf, or a timestamp that does not increase.
        """
        tt = np.nan if t is None else t
        ftm = self._no_moment if ft_moment is None else ft_moment
        try:
            status = F.estimator_step(q, dq, gyro, accel, ft_force, ftm, tt, self._mem)
        except (TypeError, ValueError, AttributeError, NumbaError):
            status = F.estimator_step(
                _floats("q", q, 1), _floats("dq", dq, 1), _floats("gyro", gyro, 1),
                _floats("accel", accel, 1), _floats("ft_force", ft_force, 2),
                _floats("ft_moment", ftm, 2), float(tt), self._mem,
            )  # fmt: skip
        if status:
            raise ContactResidualsError(_status_text(status, self.robot.n, self.k))
        return self._out

    def run(
        self,
        time: Array,
        q: Array,
        dq: Array,
        gyro: Array,
        accel: Array,
        ft_force: Array,
        chunk: int = 0,
        progress: Callable[[int], object] | None = None,
        ft_moment: Array | None = None,
    ) -> tuple[Array, NDArray[np.bool_]]:
        """Run over T samples in compiled code (after :meth:`reset`).

        Args:
            time: (T,) s, increasing; q, dq: (T, n); gyro, accel: (T, 3); ft_force: (T, K, 3).
            chunk: samples per compiled call (0: all); progress: called after each chunk.
            ft_moment: (T, K, 3) F/T moments (default none: feet anchored at the F/T origins).

        Returns:
            (T, 13) [quaternion xyzw | ω0 (F0) | v0 (F0) | base position (world)] and the
            (T, K) stance flags of the feet that were fused.
        """
        self.reset()
        c = np.ascontiguousarray
        time_ = c(time, dtype=float)
        T = time_.shape[0]
        ftm = np.zeros((T, self.k, 3)) if ft_moment is None else ft_moment
        arrs = [c(a, dtype=float) for a in (q, dq, gyro, accel, ft_force, ftm)]
        n = self.robot.n
        shapes = [(T, n), (T, n), (T, 3), (T, 3), (T, self.k, 3), (T, self.k, 3)]
        names = ("q", "dq", "gyro", "accel", "ft_force", "ft_moment")
        for name, a, s in zip(names, arrs, shapes, strict=True):
            if a.shape != s:
                raise ContactResidualsError(f"{name} must have shape {s}, got {a.shape}")
        out = np.zeros((T, I.OUT_SIZE))
        stance = np.zeros((T, self.k), dtype=np.bool_)
        step = chunk if chunk > 0 else max(T, 1)
        for k0 in range(0, T, step):
            k1 = min(T, k0 + step)
            q_, dq_, gyro_, accel_, ft_, ftm_ = arrs
            bad = F.run_batch(
                time_,
                q_,
                dq_,
                gyro_,
                accel_,
                ft_,
                ftm_,
                self._mem,
                out,
                stance,
                k0,
                k1,
            )
            if bad >= 0:
                sample, status = divmod(bad, 4)
                raise ContactResidualsError(f"{_status_text(status, n, self.k)} at sample {sample}")
            if progress is not None:
                progress(k1 - k0)
        return out, stance


def _floats(name: str, a: ArrayLike, ndim: int) -> Array:
    try:
        x = np.ascontiguousarray(a, dtype=float)
    except (TypeError, ValueError):
        raise ContactResidualsError(f"{name} must be numeric") from None
    if x.ndim != ndim:
        raise ContactResidualsError(f"{name} must have {ndim} dimension(s), got shape {x.shape}")
    return x


def _status_text(status: int, n: int, k: int) -> str:
    if status == I.BAD_SIZE:
        return (
            f"base state inputs have the wrong size (q, dq: ({n},), gyro, accel: (3,), "
            f"ft: ({k}, 3))"
        )
    if status == I.BAD_TIME:
        return "timestamps must increase strictly"
    return "non-finite input (NaN or Inf) to the base state estimator"


def estimate_base_state(
    robot: RobotModel,
    time: Array,
    q: Array,
    dq: Array,
    imu_frame: str,
    gyro: Array,
    accel: Array,
    ft_frames: Sequence[str],
    ft_force: Array,
    initial_quaternion: ArrayLike | None = None,
    initial_position: ArrayLike | None = None,
    ft_moment: Array | None = None,
    **options: object,
) -> dict[str, NDArray[Any]]:
    """Base state of every sample of a log (DESIGN.md ``base_*`` keys).

    Args:
        robot: the robot; time (T,); q, dq (T, n) in robot order.
        imu_frame: the IMU's URDF frame; gyro, accel (T, 3) in it.
        ft_frames: the F/T frames (the feet); ft_force (T, K, 3).
        initial_quaternion: optional (x, y, z, w): only its yaw is used (unobservable).
        initial_position: optional base position at the first sample (world). Without it
            the default anchor (stance feet centred on the origin, the lowest at z = 0) is
            taken at the first sample with a loaded foot, also when that is not the first.
        ft_moment: optional (T, K, 3) F/T moments: the feet's centres of pressure.
        options: further :class:`BaseStateEstimator` arguments; without ``noise``, the
            IMU's white noise is measured from the log (:func:`noise_from_log`).

    Returns:
        ``base_quaternion`` (T, 4), ``base_angular_velocity``, ``base_linear_velocity``
        (T, 3, F0), ``base_position`` (T, 3, world), ``stance`` (T, K) bool.
    """
    dt = float(np.median(np.diff(time))) if len(time) > 1 else 1e-3
    if "noise" not in options:
        options["noise"] = noise_from_log(gyro, accel, dq)
    yaw = None
    if initial_quaternion is not None:
        R = quaternion_to_rotation(np.asarray(initial_quaternion, dtype=float))
        yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    est = BaseStateEstimator(
        robot,
        imu_frame,
        feet=list(ft_frames),
        dt=dt,
        initial_yaw=yaw,
        initial_position=initial_position,
        **options,  # type: ignore[arg-type]
    )
    out, stance = est.run(time, q, dq, gyro, accel, ft_force, ft_moment=ft_moment)
    if initial_position is None and len(stance) and not stance[0].any():
        _anchor_at_first_stance(robot, list(ft_frames), q, out, stance)
    return {
        "base_quaternion": out[:, 0:4],
        "base_angular_velocity": out[:, 4:7],
        "base_linear_velocity": out[:, 7:10],
        "base_position": out[:, 10:13],
        "stance": stance,
    }


def white_level(x: ArrayLike) -> float:
    """Per-sample white-noise level of a sampled signal (T, c), the largest over its
    columns: the robust (MAD) standard deviation of its second differences / √6, on the
    samples that differ from their predecessor (a logger that repeats a stale sample adds no
    information). NaN when fewer than 8 such samples."""
    a = np.asarray(x, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    fresh = np.r_[True, np.any(np.diff(a, axis=0) != 0.0, axis=1)] if len(a) else []
    a = a[fresh]
    if len(a) < 8:
        return float("nan")
    d2 = a[2:] - 2.0 * a[1:-1] + a[:-2]
    mad = np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0)
    return float(np.max(1.4826 * mad / np.sqrt(6.0)))


def noise_from_log(
    gyro: ArrayLike, accel: ArrayLike, dq: ArrayLike | None = None
) -> BaseStateNoise:
    """The default noise model, with the gyro and accelerometer white noise raised to the
    levels the log's own IMU shows (:func:`white_level`) where they exceed the defaults (the
    standard IMU profile's) by more than :data:`NOISE_MARGIN` (within it the defaults stay:
    the simulated standard profile measures within 2 % of them). A real robot's IMU carries
    vibration and impacts the simulator's does not: the iCub recordings of
    ``benchmarks/bench_icub.py`` show 0.07 m/s² standing and 0.5 m/s² walking at 100 Hz
    against the default 0.02, and a filter that believes 0.02 trusts its own prediction too
    much to let the feet correct it (walking: velocity error 170 → 87 mm/s, end position
    40 → 7 cm). With ``dq`` (T, n), the feet's encoder rate noise ``foot_rate`` likewise
    (√2 × the noisiest joint's: iCub's quantized encoders read 0.01 rad/s standing)."""
    d = BaseStateNoise()
    g, a = white_level(gyro), white_level(accel)
    f = np.sqrt(2.0) * white_level(dq) if dq is not None and np.size(dq) else float("nan")
    return dataclasses.replace(
        d,
        gyro=g if g > NOISE_MARGIN * d.gyro else d.gyro,
        accel=a if a > NOISE_MARGIN * d.accel else d.accel,
        foot_rate=f if f > NOISE_MARGIN * d.foot_rate else d.foot_rate,
    )


#: a measured IMU noise level replaces the default one above this multiple of it
NOISE_MARGIN = 1.25


def _anchor_at_first_stance(
    robot: RobotModel, ft_frames: list[str], q: Array, out: Array, stance: NDArray[np.bool_]
) -> None:
    """No foot loaded at the first sample (lifted robot, a recording that starts in the air):
    the filter could not anchor the unobservable position and started it at the origin. The
    position is defined up to a constant, so it is shifted for the whole log to the default
    anchor (stance F/T origins centred on the world origin, the lowest at z = 0) at the first
    sample with a stance foot. ``out`` (T, 13) is modified in place."""
    import warnings

    import pinocchio as pin

    from contact_residuals.dynamics.state import RobotState

    loaded = np.flatnonzero(stance.any(axis=1))
    if loaded.size == 0:
        warnings.warn(
            "no foot is loaded anywhere in the log: the estimated base position and velocity "
            "rest on the IMU alone (no stance foot to anchor them)",
            stacklevel=3,
        )
        return
    k = int(loaded[0])
    state = RobotState(
        q[k], np.zeros(robot.n), out[k, 0:4], out[k, 4:7], out[k, 7:10], out[k, 10:13]
    )
    pm = robot.pinocchio_model
    pd = pm.createData()
    pin.framesForwardKinematics(pm, pd, robot.pinocchio_configuration(state)[0])
    feet = np.array(
        [
            pd.oMf[pm.getFrameId(f)].translation
            for f, on in zip(ft_frames, stance[k], strict=True)
            if on
        ]
    )
    shift = np.array([-feet[:, 0].mean(), -feet[:, 1].mean(), -feet[:, 2].min()])
    out[:, 10:13] += shift
