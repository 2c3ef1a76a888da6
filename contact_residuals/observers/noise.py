"""Per-channel sensor noise: given (standard profile, TOML file, log metadata) or estimated
from the log itself, and its propagation to the momenta and inputs of the residuals.

A :class:`SensorNoise` holds Gaussian per-sample standard deviations of every measured
channel. :func:`estimate_noise` reads them off a log: the third difference
``x_k+3 − 3 x_k+2 + 3 x_k+1 − x_k`` of white noise of std σ has std σ √20, while a smooth
signal sampled at 1 kHz contributes ~dt³ x⃛ to it; its median absolute deviation (×1.4826)
is unaffected by the few samples where a contact starts or stops, so the estimate holds on
a log that contains (or starts in) contact.

:func:`momentum_noise` propagates the noise to what the observers see (eq. 11, 16), at one
representative state: the measured momenta ``p_int = H_fb q̇`` and ``h0 = I0c v0 + F q̇``
(per-sample noise σ_p, from q̇ and v0 noise) and the integrands' known inputs
(``τ − τ_μ + τ̄_c`` and ``f̄_sum``, per-sample noise σ_u, from τ and F/T noise).
Channels: the n joints, then the 6 external ones [moment; force] in F0.
"""

from __future__ import annotations

import sys
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_residuals.dynamics.floating_base import floating_base_terms
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.dynamics.momentum import (
    WORK_COLUMNS,
    fixed_base_momentum_kernel,
    momentum_terms_kernel,
)
from contact_residuals.dynamics.state import RobotState
from contact_residuals.errors import ContactResidualsError
from contact_residuals.observers.ft_sensors import FTSensors

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "STANDARD_PROFILE",
    "SensorNoise",
    "MomentumNoise",
    "standard_noise",
    "noise_from_mapping",
    "read_noise_file",
    "noise_from_metadata",
    "estimate_noise",
    "robust_sigma",
    "momentum_noise",
    "resolve_noise",
    "velocity_walk",
    "with_estimated_base",
]

Array = NDArray[np.float64]

#: The standard noise profile of DESIGN.md (per-sample Gaussian standard deviations, 1 kHz).
STANDARD_PROFILE: dict[str, float] = {
    "q": 1e-4,
    "dq": 1e-3,
    "tau_motor": 0.05,
    "ft_force": 0.5,
    "ft_moment": 0.05,
    "base_angular_velocity": 1e-3,
    "base_linear_velocity": 1e-3,
}
JOINT_KEYS = ("q", "dq", "tau_motor")
FT_KEYS = ("ft_force", "ft_moment")
BASE_KEYS = ("base_angular_velocity", "base_linear_velocity")
WALK_KEYS = ("base_angular_velocity_walk", "base_linear_velocity_walk")


@dataclass(frozen=True)
class SensorNoise:
    """Per-sample Gaussian noise standard deviations of a log's channels.

    Attributes:
        q, dq, tau_motor: per joint (n,), rad, rad/s, N·m.
        ft_force, ft_moment: per sensor and axis (k, 3), N, N·m (sensor frames).
        base_angular_velocity, base_linear_velocity: per axis (3,), rad/s, m/s (F0).
        source: where the levels come from ("standard", a file, "metadata", "estimated").
        base_angular_velocity_walk, base_linear_velocity_walk: per axis (3,) per-sample
            increment std of a random-walk error of the base velocities (rad/s, m/s, F0):
            an *estimated* base state (:func:`with_estimated_base`); 0 for a measured one.
    """

    q: Array
    dq: Array
    tau_motor: Array
    ft_force: Array
    ft_moment: Array
    base_angular_velocity: Array
    base_linear_velocity: Array
    source: str = ""
    base_angular_velocity_walk: Array = field(default_factory=lambda: np.zeros(3))
    base_linear_velocity_walk: Array = field(default_factory=lambda: np.zeros(3))

    @property
    def n(self) -> int:
        return int(self.dq.shape[0])

    @property
    def k(self) -> int:
        return int(self.ft_force.shape[0])

    def as_dict(self) -> dict[str, Any]:
        """JSON-serializable levels (lists), for metadata."""
        out: dict[str, Any] = {key: getattr(self, key).tolist() for key in STANDARD_PROFILE}
        out["source"] = self.source
        for key in WALK_KEYS:
            if np.any(getattr(self, key)):
                out[key] = getattr(self, key).tolist()
        return out


def _shape_of(key: str, n: int, k: int) -> tuple[int, ...]:
    if key in JOINT_KEYS:
        return (n,)
    if key in FT_KEYS:
        return (k, 3)
    return (3,)


def standard_noise(n: int, k: int) -> SensorNoise:
    """The DESIGN.md standard profile for n joints and k F/T sensors."""
    levels = {key: np.full(_shape_of(key, n, k), v) for key, v in STANDARD_PROFILE.items()}
    return SensorNoise(**levels, source="standard")


def noise_from_mapping(
    config: Mapping[str, Any],
    joint_names: Sequence[str],
    ft_frames: Sequence[str],
    source: str = "mapping",
) -> SensorNoise:
    """Noise levels from a mapping (a TOML file's content or a log's ``metadata["noise"]``).

    Keys are the log keys of :data:`STANDARD_PROFILE`; a value is one number for every
    channel, a list (one per joint / sensor axis / base axis), or, for the joint keys, a table
    ``{joint_name: σ}`` and for the F/T keys ``{frame: σ}``. ``profile = "standard"`` starts
    from the standard profile (default: every level 0); unknown keys are errors.
    """
    n, k = len(joint_names), len(ft_frames)
    allowed = {"profile", "source", *STANDARD_PROFILE, *WALK_KEYS}
    unknown = set(config) - allowed
    if unknown:
        raise ContactResidualsError(f"noise: unknown key {sorted(unknown)[0]!r}")
    profile = config.get("profile", "zero")
    if profile not in ("standard", "zero"):
        raise ContactResidualsError(f"noise: profile must be 'standard' or 'zero', got {profile!r}")
    base = standard_noise(n, k) if profile == "standard" else None
    levels: dict[str, Array] = {}
    for key in STANDARD_PROFILE:
        shape = _shape_of(key, n, k)
        arr = getattr(base, key).copy() if base is not None else np.zeros(shape)
        value = config.get(key)
        if value is None:
            levels[key] = arr
            continue
        if isinstance(value, Mapping):
            names = list(joint_names) if key in JOINT_KEYS else list(ft_frames)
            if key in BASE_KEYS:
                raise ContactResidualsError(f"noise: {key} must be a number or 3 numbers")
            for name, sigma in value.items():
                if name not in names:
                    raise ContactResidualsError(f"noise: {key} names unknown {name!r}")
                arr[names.index(name)] = _level(key, sigma)
        else:
            try:
                v = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                raise ContactResidualsError(f"noise: {key} must be numeric") from None
            if v.ndim == 0:
                arr[...] = _level(key, float(v))
            elif key in FT_KEYS and v.shape == (k,):
                arr[...] = v[:, None]
            elif v.shape == shape:
                arr[...] = v
            else:
                raise ContactResidualsError(
                    f"noise: {key} must be one number or have shape {shape}, got {v.shape}"
                )
            if not np.all(np.isfinite(arr)) or np.any(arr < 0):
                raise ContactResidualsError(f"noise: {key} must be finite and >= 0")
        levels[key] = arr
    for key in WALK_KEYS:
        if key in config:
            try:
                w = np.broadcast_to(np.asarray(config[key], dtype=float), (3,)).copy()
            except (TypeError, ValueError):
                raise ContactResidualsError(f"noise: {key} must be one number or 3") from None
            if not np.all(np.isfinite(w)) or np.any(w < 0):
                raise ContactResidualsError(f"noise: {key} must be finite and >= 0")
            levels[key] = w
    return SensorNoise(**levels, source=str(config.get("source", source)))


def _level(key: str, sigma: Any) -> float:
    try:
        s = float(sigma)
    except (TypeError, ValueError):
        raise ContactResidualsError(f"noise: {key} must be numeric") from None
    if not (np.isfinite(s) and s >= 0):
        raise ContactResidualsError(f"noise: {key} must be finite and >= 0, got {sigma!r}")
    return s


def read_noise_file(
    path: str | Path, joint_names: Sequence[str], ft_frames: Sequence[str]
) -> SensorNoise:
    """Noise levels from a TOML file (keys as :func:`noise_from_mapping`, top level or in a
    ``[noise]`` table)."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except OSError as exc:
        raise ContactResidualsError(f"cannot read noise file {str(p)!r}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ContactResidualsError(f"noise file {str(p)!r}: {exc}") from None
    table = data.get("noise", data)
    if not isinstance(table, Mapping):
        raise ContactResidualsError(f"noise file {str(p)!r}: [noise] must be a table")
    return noise_from_mapping(table, joint_names, ft_frames, source=str(p))


def noise_from_metadata(
    metadata: Mapping[str, Any], joint_names: Sequence[str], ft_frames: Sequence[str]
) -> SensorNoise | None:
    """The noise a log's metadata declares (``metadata["noise"]``, as ``simulate`` writes it),
    or None when it declares none."""
    table = metadata.get("noise")
    if not isinstance(table, Mapping) or not table:
        return None
    return noise_from_mapping(table, joint_names, ft_frames, source="metadata")


def robust_sigma(x: ArrayLike, axis: int = 0) -> Array:
    """White-noise std of each channel of ``x`` along ``axis`` from its third difference
    (median absolute deviation, robust to steps and the onset of a contact)."""
    a = np.asarray(x, dtype=float)
    if a.shape[axis] < 8:
        raise ContactResidualsError("noise estimation needs at least 8 samples")
    d3 = np.diff(a, n=3, axis=axis)
    med = np.median(d3, axis=axis, keepdims=True)
    mad = np.median(np.abs(d3 - med), axis=axis)
    return np.asarray(1.4826 * mad / np.sqrt(20.0), dtype=np.float64)


def estimate_noise(log: Any) -> SensorNoise:
    """Per-channel noise levels estimated from a log's own high-frequency content.

    Args:
        log: a :class:`~contact_residuals.io.RobotLog` (or any object with the log arrays
            ``q``, ``dq``, ``tau_motor`` (T, n), ``ft_force``, ``ft_moment`` (T, k, 3),
            ``base_angular_velocity``, ``base_linear_velocity`` (T, 3)).

    Returns:
        The estimated levels (``source = "estimated"``).
    """
    if np.shape(log.dq)[0] < 8:  # too short to tell: no noise
        zero = {key: np.zeros(np.shape(getattr(log, key))[1:]) for key in STANDARD_PROFILE}
        return SensorNoise(**zero, source="estimated (log too short: 0)")
    levels = {key: robust_sigma(getattr(log, key)) for key in STANDARD_PROFILE}
    return SensorNoise(**levels, source="estimated")


@dataclass(frozen=True)
class MomentumNoise:
    """Noise of the observers' inputs per channel (n joints, then [moment; force] in F0).

    Attributes:
        sigma_p: per-sample std of the measured momentum (H_fb q̇ and h0) (n + 6,).
        sigma_u: per-sample std of the known input rate (τ − τ_μ + τ̄_c, f̄_sum) (n + 6,).
        lever: per channel, the RMS generalized force of a unit force of random direction
            at a body origin (over the moving bodies: floating Jacobian rows, moments about
            F0's origin, 1/√3 for the force channels), m or 1 (n + 6,), used to scale a
            reference contact force to every channel.
    """

    sigma_p: Array
    sigma_u: Array
    lever: Array


def momentum_noise(
    robot: RobotModel,
    state: RobotState,
    noise: SensorNoise,
    ft_frames: Sequence[str],
    ft_force: ArrayLike | None = None,
    ft_moment: ArrayLike | None = None,
    samples: int = 400,
    dt: float = 1e-3,
) -> MomentumNoise:
    """Propagate sensor noise to the observers' momenta and inputs at one state (eq. 9-11, 16).

    Monte Carlo: ``samples`` noisy copies of the sample go through the momentum kernel of
    the observers (:func:`~contact_residuals.momentum.momentum_terms_kernel`); the std of
    its momenta is σ_p, that of its integrands (plus the τ noise) σ_u. On a fixed base the
    kernel is :func:`~contact_residuals.momentum.fixed_base_momentum_kernel` (eq. 7) and the
    six mount channels, identically zero, get unit placeholders.

    Args:
        robot: the robot.
        state: a representative state (e.g. the first sample of the log).
        noise: sensor noise levels (n joints, k sensors in ``ft_frames`` order).
        ft_frames: URDF frames of the F/T sensors.
        ft_force, ft_moment: the F/T wrenches at that state (k, 3) (default: zero; the
            foot loads matter through the q noise).
        samples: Monte Carlo samples.
        dt: sample period (s): a random-walk base-velocity error (``noise.base_*_walk``, an
            estimated base state) is white noise of std ``walk / dt`` on the momentum's rate,
            i.e. on the known input (σ_u), not on the measured momentum (σ_p).

    Returns:
        Per-channel noise of the measured momentum and of the known inputs (diagonal of their
        covariance; cross-channel correlations are neglected).
    """
    n = robot.n
    sensors = FTSensors.at(robot, ft_frames)
    if noise.n != n or noise.k != sensors.k:
        raise ContactResidualsError(
            f"noise model has {noise.n} joints and {noise.k} F/T sensors, expected {n} and "
            f"{sensors.k}"
        )
    terms = floating_base_terms(robot, state)
    # Monte Carlo through the observers' own O(n) kernel at the state: every channel's
    # noise, including what q noise does to the integrands (gravity and F/T Jacobians)
    rng = np.random.default_rng(samples)
    work = np.zeros((n + 1, WORK_COLUMNS))
    out = np.zeros(3 * n + 18)
    ftf0 = np.zeros((sensors.k, 3)) if ft_force is None else np.asarray(ft_force, dtype=float)
    ftm0 = np.zeros((sensors.k, 3)) if ft_moment is None else np.asarray(ft_moment, dtype=float)
    P = np.empty((samples, n + 6))
    U = np.empty((samples, n + 6))
    kernel = momentum_terms_kernel if robot.floating else fixed_base_momentum_kernel
    for i in range(samples):
        q = state.q + rng.normal(0.0, 1.0, n) * noise.q
        dq = state.dq + rng.normal(0.0, 1.0, n) * noise.dq
        w0 = state.base_angular_velocity + rng.normal(0.0, 1.0, 3) * noise.base_angular_velocity
        v0 = state.base_linear_velocity + rng.normal(0.0, 1.0, 3) * noise.base_linear_velocity
        ftf = ftf0 + rng.normal(0.0, 1.0, ftf0.shape) * noise.ft_force
        ftm = ftm0 + rng.normal(0.0, 1.0, ftm0.shape) * noise.ft_moment
        kernel(
            robot.tree_int, robot.tree_float, q, dq, w0, v0, state.base_quaternion,
            sensors.bodies, sensors.body_X_sensor, ftf, ftm, work, out,
        )  # fmt: skip
        P[i, :n] = out[:n]
        P[i, n:] = out[2 * n : 2 * n + 6]
        U[i, :n] = out[n : 2 * n] + out[2 * n + 12 : 3 * n + 12]
        U[i, n:] = out[2 * n + 6 : 2 * n + 12] + out[3 * n + 12 :]
    var_p = P.var(axis=0)
    var_u = U.var(axis=0)
    walk_w, walk_v = noise.base_angular_velocity_walk, noise.base_linear_velocity_walk
    if robot.floating and (np.any(walk_w) or np.any(walk_v)):
        var_u += _walk_rate_variance(robot, state, sensors, walk_w, walk_v, dt, samples, rng)
    var_u[:n] += noise.tau_motor**2
    if not robot.floating:  # the mount's channels carry nothing (r_ext ≡ 0): unit placeholders
        var_p[n:] = var_u[n:] = 1.0
    # RMS generalized force of a unit force of random direction (E[f_i²] = 1/3) at a body
    # origin, over the moving bodies: J_fbᵀ rows for the joints, (p × f)_i for the moments
    lever = np.full(n + 6, np.sqrt(1.0 / 3.0))
    jt2 = np.zeros(n)
    m2 = np.zeros(3)
    for b in range(1, n + 1):
        JT = terms.point_jacobian_transpose(b, terms.body_p[b])
        jt2 += (JT**2).sum(axis=1) / 3.0
        p2 = terms.body_p[b] ** 2
        m2 += (p2.sum() - p2) / 3.0
    lever[:n] = np.sqrt(jt2 / n)
    lever[n : n + 3] = np.sqrt(m2 / n)
    return MomentumNoise(np.sqrt(var_p), np.sqrt(var_u), np.maximum(lever, 1e-3))


def _walk_rate_variance(
    robot: RobotModel,
    state: RobotState,
    sensors: FTSensors,
    walk_w: Array,
    walk_v: Array,
    dt: float,
    samples: int,
    rng: np.random.Generator,
) -> Array:
    """Variance (n + 6,) of the momenta's rate from random-walk increments of ω0, v0 (F0)
    of per-sample std ``walk_w``, ``walk_v``: (p(v + δ) − p(v)) / dt, Monte Carlo."""
    n = robot.n
    work = np.zeros((n + 1, WORK_COLUMNS))
    out = np.zeros(3 * n + 18)
    ft0 = np.zeros((sensors.k, 3))

    def momenta(w0: Array, v0: Array) -> Array:
        momentum_terms_kernel(
            robot.tree_int, robot.tree_float, state.q, state.dq, w0, v0, state.base_quaternion,
            sensors.bodies, sensors.body_X_sensor, ft0, ft0, work, out,
        )  # fmt: skip
        return np.concatenate([out[:n], out[2 * n : 2 * n + 6]])

    p0 = momenta(state.base_angular_velocity, state.base_linear_velocity)
    D = np.empty((samples, n + 6))
    for i in range(samples):
        dw = rng.normal(0.0, 1.0, 3) * walk_w
        dv = rng.normal(0.0, 1.0, 3) * walk_v
        D[i] = momenta(state.base_angular_velocity + dw, state.base_linear_velocity + dv) - p0
    return np.asarray((D**2).mean(axis=0) / dt**2, dtype=np.float64)


def velocity_walk(velocity: ArrayLike) -> Array:
    """Per-axis increment std of a random walk with the same high-frequency content as the
    (T, 3) signal (its third difference: std √6 × increment std for a random walk).

    The error of an estimated base velocity (IMU integration corrected by leg kinematics) is
    slow, not white: above ≈ 1 Hz its increments are white (measured on the InEKF of
    :mod:`~contact_residuals.base_state`: the increments' std equals this figure within 11 %,
    their second difference is √2 × larger); true motion adds only dt³ × jerk.
    """
    return np.asarray(robust_sigma(velocity) * np.sqrt(20.0 / 6.0), dtype=np.float64)


def with_estimated_base(
    noise: SensorNoise, base_angular_velocity: ArrayLike, base_linear_velocity: ArrayLike
) -> SensorNoise:
    """The noise model of a log whose base state was *estimated* (not measured).

    The sensor levels of ``noise`` stay; the white base-velocity noise (the profile of a
    measured base state) is replaced by a random-walk error measured from the estimate's own
    output (:func:`velocity_walk`), which :func:`momentum_noise` puts on the momentum's rate.

    Args:
        noise: the sensor noise (q, q̇, τ, F/T levels are used as they are).
        base_angular_velocity, base_linear_velocity: (T, 3) the estimated ω0, v0 (F0).
    """
    return replace(
        noise,
        base_angular_velocity=np.zeros(3),
        base_linear_velocity=np.zeros(3),
        base_angular_velocity_walk=velocity_walk(base_angular_velocity),
        base_linear_velocity_walk=velocity_walk(base_linear_velocity),
        source=f"{noise.source}+estimated base",
    )


def resolve_noise(
    spec: str | SensorNoise | None,
    log: Any,
    joint_names: Sequence[str],
    ft_frames: Sequence[str],
) -> SensorNoise:
    """The noise model of a log: ``"standard"``, a TOML path, a :class:`SensorNoise`, or
    (None) the log's metadata when it declares one (raised, with a warning, where the log
    is noisier than declared), else estimated from the log."""
    if isinstance(spec, SensorNoise):
        return spec
    if spec == "standard":
        return standard_noise(len(joint_names), len(ft_frames))
    if spec:
        return read_noise_file(spec, joint_names, ft_frames)
    meta = getattr(log, "metadata", {}) or {}
    declared = noise_from_metadata(meta, joint_names, ft_frames)
    estimated = estimate_noise(log)
    if declared is None:
        return estimated
    # a log's metadata may understate its noise (noise added after the recording)
    floor = {"q": 1e-6, "dq": 1e-5, "tau_motor": 1e-3, "ft_force": 1e-2, "ft_moment": 1e-3}
    levels: dict[str, Array] = {}
    louder = []
    for key in STANDARD_PROFILE:
        d, e = getattr(declared, key), getattr(estimated, key)
        if np.any(e > 2.0 * d + floor.get(key, 1e-5)):
            louder.append(key)
        levels[key] = np.maximum(d, e) if key in louder else d
    if louder:
        warnings.warn(
            f"the log's metadata declares less noise than the log shows ({', '.join(louder)}):"
            " using the levels estimated from the log",
            stacklevel=2,
        )
        return SensorNoise(**levels, source="metadata+estimated")
    return declared
