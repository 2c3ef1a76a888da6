"""Residual observers: classical (eq. 7, on model (8) or a fixed base), internal (eq. 11) and
external (eq. 16).

Each residual is a momentum observer ``r = K [p − ∫ (β + r) ds]`` whose rate is
``ṙ = K (τ_ext − r)``: a first-order filter of the unknown generalized force, because
``ṗ = β + τ_ext``. The discrete form used here (one step per sample, dt from the sample's
own timestamp) treats τ_ext as constant over a step, which gives the exact update

    τ̄_k = (p_k − p_{k−1}) / dt_k − ½ (β_k + β_{k−1}),     r_k = a r_{k−1} + (1 − a) τ̄_k,
    a = exp(−K dt_k)

stable for any gain and any dt (jitter and dropped samples only change dt_k). The first
sample is a warm start: it sets p and β and leaves r = 0.

Internal residual (eq. 11): ``p = H_fb q̇``, ``β = τ_m + Ḣ_fb q̇ − C_fb`` with
``τ_m = τ − τ_μ + τ̄_c`` (τ̄_c of the F/T wrenches, eq. 10); r_int → Σ J_fbᵀ f (eq. 12).
External residual (eq. 16): ``p = I0c v0 + F q̇``, ``β = İ0c v0 + Ḟ q̇ − p̂0c + f̄_sum``;
r_ext → the total unknown wrench in F0, [moment; force] about F0's origin (eq. 17).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit
from numba.core.errors import NumbaError
from numpy.typing import ArrayLike, NDArray

from .dynamics import GRAVITY
from .errors import ContactResidualsError
from .model import RobotModel
from .momentum import WORK_COLUMNS, momentum_terms_kernel
from .spatial import force_transform
from .state import RobotState
from .virtual_model import (
    add_path_wrench,
    classical_terms_kernel,
    classical_work_shape,
    virtual_coordinates_kernel,
    virtual_joint_model,
)

__all__ = [
    "JointFriction",
    "ResidualObserver",
    "ResidualOutput",
    "ClassicalResidualObserver",
    "FTSensors",
    "default_friction",
    "run_observers",
]

Array = NDArray[np.float64]

# rows of the observer state array: momentum, β without τ_m, residual, exp(−K dt), gain,
# misc (initialised flag, last dt, torque and wrench hold modes), previous motor torques
# (τ − τ_μ) and previous known-contact terms (τ̄_c, f̄_sum)
S_P, S_B, S_R, S_A, S_K, S_MISC, S_T, S_W = 0, 1, 2, 3, 4, 5, 6, 7
STATE_ROWS = 8
TORQUE_HOLDS = ("trapezoid", "previous")


@dataclass(frozen=True)
class JointFriction:
    """Joint friction τ_μ = viscous ⊙ q̇ + coulomb ⊙ tanh(q̇ / velocity_scale), per joint.

    Attributes:
        viscous: N·m·s/rad per joint (n,).
        coulomb: N·m per joint (n,).
        velocity_scale: rad/s, smoothing of the Coulomb sign (> 0).
    """

    viscous: Array
    coulomb: Array
    velocity_scale: float = 1e-3

    @classmethod
    def from_mapping(
        cls,
        robot: RobotModel,
        config: Mapping[str, Mapping[str, float]],
        velocity_scale: float = 1e-3,
    ) -> JointFriction:
        """Build from ``{joint_name: {"viscous": b, "coulomb": c}}`` (missing joints: 0)."""
        visc = np.zeros(robot.n)
        coul = np.zeros(robot.n)
        for name, params in config.items():
            j = robot.joint_index(name)
            unknown = set(params) - {"viscous", "coulomb"}
            if unknown:
                raise ContactResidualsError(
                    f"friction of joint {name!r}: unknown parameter {sorted(unknown)[0]!r}"
                )
            visc[j] = float(params.get("viscous", 0.0))
            coul[j] = float(params.get("coulomb", 0.0))
        if np.any(visc < 0) or np.any(coul < 0):
            raise ContactResidualsError("friction coefficients must be non-negative")
        if velocity_scale <= 0:
            raise ContactResidualsError("friction velocity_scale must be positive")
        return cls(visc, coul, float(velocity_scale))

    def torque(self, dq: Array) -> Array:
        """τ_μ(q̇) (n,)."""
        return self.viscous * dq + self.coulomb * np.tanh(dq / self.velocity_scale)


@dataclass(frozen=True)
class FTSensors:
    """Force/torque sensors at URDF frames, as packed arrays for the kernels.

    Attributes:
        frames: URDF frame of each sensor (k,).
        bodies: moving body of each sensor (k,).
        body_X_sensor: force transforms body_X*_sensor, row-major (k, 36).
        force_offset, moment_offset: (k, 3) offsets of a calibrated robot
            (``robot.calibration``), subtracted from the measured wrenches (zeros otherwise).
    """

    frames: tuple[str, ...]
    bodies: NDArray[np.int64]
    body_X_sensor: Array
    force_offset: Array | None = None
    moment_offset: Array | None = None

    @property
    def has_offsets(self) -> bool:
        return self.force_offset is not None and self.moment_offset is not None

    def corrected(self, forces: Array, moments: Array) -> tuple[Array, Array]:
        """Measured wrenches (..., k, 3) minus the sensor offsets (new arrays when offset)."""
        if self.force_offset is None or self.moment_offset is None:
            return forces, moments
        return forces - self.force_offset, moments - self.moment_offset

    @classmethod
    def at(cls, robot: RobotModel, frames: Sequence[str] | str) -> FTSensors:
        if isinstance(frames, str):  # one frame name, not its characters
            frames = [frames]
        frames = list(frames)
        bodies = np.zeros(len(frames), dtype=np.int64)
        X = np.zeros((len(frames), 36))
        for s, name in enumerate(frames):
            fr = robot.frame(name)
            bodies[s] = fr.body
            # body_X*_sensor: E = sensor→body rotation = body_R_sensor, r = body origin in sensor
            E = fr.body_R_frame
            r_sensor_to_body = -fr.body_R_frame.T @ fr.body_p_frame
            X[s] = force_transform(E, r_sensor_to_body).reshape(36)
        cal = robot.calibration
        if cal is not None and any(f in cal.ft_offsets for f in frames):
            zero = (np.zeros(3), np.zeros(3))
            off = [cal.ft_offsets.get(f, zero) for f in frames]
            return cls(
                tuple(frames),
                bodies,
                X,
                np.array([o[0] for o in off], dtype=float).reshape(-1, 3),
                np.array([o[1] for o in off], dtype=float).reshape(-1, 3),
            )
        return cls(tuple(frames), bodies, X)

    @property
    def k(self) -> int:
        return len(self.frames)


def _gain_vector(name: str, gain: float | ArrayLike, size: int) -> Array:
    g = np.asarray(gain, dtype=float)
    if g.ndim == 0:
        g = np.full(size, float(g))
    if g.shape != (size,):
        raise ContactResidualsError(
            f"{name} must be a scalar or have {size} entries, got {g.shape}"
        )
    if not np.all(np.isfinite(g)) or np.any(g <= 0):
        raise ContactResidualsError(f"{name} must be positive and finite")
    return g


@njit(cache=True)
def _residual_update(st, p, beta, tau, wrench, dt):  # type: ignore[no-untyped-def]
    """One exact first-order-filter step of the momentum observer (module docstring).

    The integrand is ``beta`` (state dependent, trapezoid rule) + ``tau`` (motor torques
    τ − τ_μ, the first ``tau.shape[0]`` channels) + ``wrench`` (known contacts τ̄_c, f̄_sum).
    Each input acts over the step as ½(x_k + x_{k−1}) in the "trapezoid" mode (measured
    signals) or as x_{k−1} in the "previous" mode (a value held from one sample to the next,
    as a simulator applies commands and computes contact forces at the start of a step).
    """
    m = p.shape[0]
    nt = tau.shape[0]
    if st[S_MISC, 0] == 0.0:  # warm start
        for c in range(m):
            st[S_P, c] = p[c]
            st[S_B, c] = beta[c]
            st[S_W, c] = wrench[c]
            st[S_R, c] = 0.0
        for c in range(nt):
            st[S_T, c] = tau[c]
        st[S_MISC, 0] = 1.0
        st[S_MISC, 1] = -1.0
        return
    if abs(dt - st[S_MISC, 1]) > 1e-12 * dt:  # timestamps jitter in the last bits
        for c in range(m):
            st[S_A, c] = np.exp(-st[S_K, c] * dt)
        st[S_MISC, 1] = dt
    wt = 0.0 if st[S_MISC, 2] == 1.0 else 0.5
    ww = 0.0 if st[S_MISC, 3] == 1.0 else 0.5
    for c in range(m):
        tau_bar = (p[c] - st[S_P, c]) / dt - 0.5 * (beta[c] + st[S_B, c])
        tau_bar -= ww * wrench[c] + (1.0 - ww) * st[S_W, c]
        st[S_W, c] = wrench[c]
        if c < nt:
            tau_bar -= wt * tau[c] + (1.0 - wt) * st[S_T, c]
            st[S_T, c] = tau[c]
        a = st[S_A, c]
        st[S_R, c] = a * st[S_R, c] + (1.0 - a) * tau_bar
        st[S_P, c] = p[c]
        st[S_B, c] = beta[c]


# status codes of the compiled steps
OK, BAD_VALUE, BAD_TIME, BAD_SIZE, BAD_FT = 0, 1, 2, 3, 4
# st[S_MISC] columns
M_INIT, M_DT, M_HOLD_TAU, M_HOLD_FT, M_T_PREV, M_DT_NOMINAL = 0, 1, 2, 3, 4, 5


def pack_observer_constants(
    robot: RobotModel, sensors: FTSensors, fric: Array
) -> tuple[NDArray[np.int64], Array]:
    """Packed constants of :func:`_observer_step`: ``ci = [nb, k, ti (nb×2), ftb (k)]`` and
    ``cf = [tf (nb×54), ftX (k×36), friction (3×n)]`` (few arguments: numba's dispatch costs
    ~0.1 µs per array)."""
    nb, k = robot.n + 1, sensors.k
    ci = np.concatenate([[nb, k], robot.tree_int.reshape(-1), sensors.bodies]).astype(np.int64)
    cf = np.concatenate(
        [robot.tree_float.reshape(-1), sensors.body_X_sensor.reshape(-1), fric.reshape(-1)]
    )
    return np.ascontiguousarray(ci), np.ascontiguousarray(cf)


@njit(inline="always", cache=True)
def _step_dt(st, t):  # type: ignore[no-untyped-def]
    """dt of this sample from its timestamp (NaN: nominal dt); −1 if time does not increase."""
    t_prev = st[S_MISC, M_T_PREV]
    dt_nom = st[S_MISC, M_DT_NOMINAL]
    if np.isnan(t):
        t = dt_nom if np.isnan(t_prev) else t_prev + dt_nom
        dt = dt_nom
    elif np.isnan(t_prev):
        dt = dt_nom
    else:
        dt = t - t_prev
        if not dt > 0.0:
            return -1.0, t
    return dt, t


@njit(cache=True)
def _observer_step(ci, cf, q, dq, base, tau, ftf, ftm, t, st, work):  # type: ignore[no-untyped-def]
    """Internal + external residual update (eq. 11, 16) for one sample.

    Args:
        ci, cf: packed constants (:func:`pack_observer_constants`).
        q, dq, tau: (n,); base: (10,) [quaternion xyzw | ω0 | v_lin] (RobotState.packed_base).
        ftf, ftm: F/T forces and moments (k, 3) in the sensor frames.
        t: timestamp (NaN: nominal dt after the previous sample).
        st: observer state (STATE_ROWS, n + 6); work: scratch (n + 2, ...).

    Returns:
        OK, or BAD_SIZE / BAD_FT / BAD_VALUE / BAD_TIME; nothing is updated on error.
    """
    nb = ci[0]
    k = ci[1]
    n = nb - 1
    if q.shape[0] != n or dq.shape[0] != n or tau.shape[0] != n or base.shape[0] != 10:
        return BAD_SIZE
    if ftf.shape[0] != k or ftm.shape[0] != k or ftf.shape[1] != 3 or ftm.shape[1] != 3:
        return BAD_FT
    for j in range(n):
        if not (np.isfinite(q[j]) and np.isfinite(dq[j]) and np.isfinite(tau[j])):
            return BAD_VALUE
    for c in range(10):
        if not np.isfinite(base[c]):
            return BAD_VALUE
    for s in range(k):
        for c in range(3):
            if not (np.isfinite(ftf[s, c]) and np.isfinite(ftm[s, c])):
                return BAD_VALUE
    dt, t = _step_dt(st, t)
    if dt < 0.0:
        return BAD_TIME
    ti = ci[2 : 2 + 2 * nb].reshape((nb, 2))
    ftb = ci[2 + 2 * nb : 2 + 2 * nb + k]
    o = nb * 54
    tf = cf[:o].reshape((nb, 54))
    ftX = cf[o : o + 36 * k].reshape((k, 36))
    fric = cf[o + 36 * k : o + 36 * k + 3 * n].reshape((3, n))
    scratch = work[nb]
    pb = scratch[: 3 * n + 18]
    momentum_terms_kernel(
        ti, tf, q, dq, base[4:7], base[7:10], base[0:4], ftb, ftX, ftf, ftm, work, pb
    )
    # pb = [p_int | β_int,state | h0 | β_ext,state | τ̄_c | f̄_sum] → p, β, wrench (n+6 each)
    o = 3 * n + 18
    p = scratch[o : o + n + 6]
    beta = scratch[o + n + 6 : o + 2 * n + 12]
    wrench = scratch[o + 2 * n + 12 : o + 3 * n + 18]
    tau_m = scratch[o + 3 * n + 18 : o + 4 * n + 18]
    # τ_m of eq. 11 = (τ − τ_μ) + τ̄_c, kept as two inputs with their own hold modes
    for j in range(n):
        tau_m[j] = tau[j] - (fric[0, j] * dq[j] + fric[1, j] * np.tanh(dq[j] / fric[2, j]))
        wrench[j] = pb[2 * n + 12 + j]  # τ̄_c (eq. 10)
        p[j] = pb[j]
        beta[j] = pb[n + j]
    for c in range(6):
        p[n + c] = pb[2 * n + c]
        beta[n + c] = pb[2 * n + 6 + c]
        wrench[n + c] = pb[3 * n + 12 + c]  # f̄_sum (eq. 16)
    _residual_update(st, p, beta, tau_m, wrench, dt)
    st[S_MISC, M_T_PREV] = t
    return OK


def observer_work_shape(n: int) -> tuple[int, int]:
    """Shape of the scratch array of :func:`_observer_step` (n + 1 body rows + 1 row)."""
    return (n + 2, max(WORK_COLUMNS, 7 * n + 36))


@njit(cache=True)
def _classical_step(ti, tf, ftb, ftX, fric, offset, qv, dqv, tau, ftf, ftm, dt, st, work, out):  # type: ignore[no-untyped-def]
    """Classical residual (eq. 7) update on a fixed-base tree. Returns 0, or 1 on bad input.

    ``offset`` is 6 for the virtual-joint model (8) (robot body b is tree body b + 6, the
    virtual joints get zero motor torque) and 0 for a fixed-base robot.
    """
    for a in (qv, dqv, tau):
        for x in a:
            if not np.isfinite(x):
                return 1
    for s in range(ftf.shape[0]):
        for c in range(3):
            if not (np.isfinite(ftf[s, c]) and np.isfinite(ftm[s, c])):
                return 1
    nv = qv.shape[0]
    n = nv - offset
    ag = np.zeros(3)
    ag[2] = -GRAVITY
    classical_terms_kernel(ti, tf, qv, dqv, ag, work, out)
    p = out[:nv]
    beta = out[nv : 2 * nv]  # Cᵀ q̇ − g
    for c in range(nv):
        beta[c] -= out[2 * nv + c]
    wrench = np.zeros(nv)  # τ̄_c; τ_m = [0; τ − τ_μ] + τ̄_c
    wr = np.empty(6)
    for s in range(ftb.shape[0]):
        X = ftX[s]
        for a in range(6):
            acc = 0.0
            for c in range(3):
                acc += X[6 * a + c] * ftm[s, c] + X[6 * a + 3 + c] * ftf[s, c]
            wr[a] = acc
        add_path_wrench(ti, tf, work, ftb[s] + offset, wr, wrench)
    tau_m = np.zeros(nv)
    for j in range(n):
        tau_m[offset + j] = tau[j] - (
            fric[0, j] * dqv[offset + j] + fric[1, j] * np.tanh(dqv[offset + j] / fric[2, j])
        )
    _residual_update(st, p, beta, tau_m, wrench, dt)
    return 0


def _check_dt(t: float | None, t_prev: float, dt_nominal: float) -> tuple[float, float]:
    if t is None:
        return dt_nominal, (0.0 if np.isnan(t_prev) else t_prev) + dt_nominal
    if np.isnan(t_prev):
        return dt_nominal, float(t)
    dt = float(t) - t_prev
    if not dt > 0:
        raise ContactResidualsError(f"timestamps must increase strictly: {t} after {t_prev}")
    return dt, float(t)


def _check_ft(
    sensors: FTSensors, ft_wrenches: tuple[Array, Array] | None, empty: Array
) -> tuple[Array, Array]:
    if ft_wrenches is None:
        if sensors.k:
            raise ContactResidualsError(f"ft_wrenches required for the {sensors.k} F/T frames")
        return empty, empty
    ftf, ftm = ft_wrenches
    if np.shape(ftf) != (sensors.k, 3) or np.shape(ftm) != (sensors.k, 3):
        raise ContactResidualsError(
            f"ft_wrenches must be two ({sensors.k}, 3) arrays (forces, moments), "
            f"got {np.shape(ftf)} and {np.shape(ftm)}"
        )
    return np.asarray(ftf, dtype=float), np.asarray(ftm, dtype=float)


def default_friction(robot: RobotModel, friction: JointFriction | None) -> JointFriction | None:
    """``friction``, or the calibrated friction of ``robot`` (``robot.calibration``) if None."""
    cal = robot.calibration
    if friction is None and cal is not None:
        return JointFriction(cal.viscous, cal.coulomb, cal.velocity_scale)
    return friction


def _friction_array(n: int, friction: JointFriction | None) -> Array:
    fric = np.zeros((3, n))
    fric[2] = 1.0
    if friction is not None:
        for name in ("viscous", "coulomb"):
            if np.shape(getattr(friction, name)) != (n,):
                raise ContactResidualsError(
                    f"friction {name} must have {n} entries (one per joint), "
                    f"got shape {np.shape(getattr(friction, name))}"
                )
        if not friction.velocity_scale > 0:
            raise ContactResidualsError("friction velocity_scale must be positive")
        fric[0] = friction.viscous
        fric[1] = friction.coulomb
        fric[2] = friction.velocity_scale
    return fric


def _hold_code(name: str, hold: str) -> float:
    if hold not in TORQUE_HOLDS:
        raise ContactResidualsError(
            f"{name} must be one of {', '.join(TORQUE_HOLDS)}, got {hold!r}"
        )
    return float(TORQUE_HOLDS.index(hold))


@dataclass
class ResidualOutput:
    """Residuals after one update; the arrays are views overwritten by the next update.

    Attributes:
        r_int: internal residual (n,), N·m or N, ≈ Σ J_fbᵀ f of the unknown contacts (eq. 12).
        r_ext: external residual in F0, [moment; force] about F0's origin (6,) (eq. 17).
        ext_force: r_ext[3:], the total unknown force in F0 (3,), N.
        ext_moment: r_ext[:3], its moment about F0's origin in F0 (3,), N·m.
        time: timestamp of the sample (s).
    """

    r_int: Array
    r_ext: Array
    ext_force: Array
    ext_moment: Array
    time: float = 0.0


class ResidualObserver:
    """Internal (eq. 11) and external (eq. 16) residuals of a floating-base robot.

    Example:
        >>> obs = ResidualObserver(robot, dt=1e-3, gain_internal=50.0, gain_external=50.0,
        ...                        ft_frames=robot.feet)
        >>> out = obs.update(state, tau_motor, (ft_forces, ft_moments), t=0.001)
        >>> out.r_int, out.ext_force
    """

    def __init__(
        self,
        robot: RobotModel,
        dt: float,
        gain_internal: float | ArrayLike = 50.0,
        gain_external: float | ArrayLike = 50.0,
        ft_frames: Sequence[str] = (),
        friction: JointFriction | None = None,
        torque_hold: str = "trapezoid",
        wrench_hold: str | None = None,
    ) -> None:
        """Create the observer.

        Args:
            robot: floating-base robot.
            dt: nominal sample period (s), used when ``update`` gets no timestamp.
            gain_internal: K_int, scalar or per joint (n,), 1/s.
            gain_external: K_ext, scalar or per channel (6,) [moment; force], 1/s.
            ft_frames: URDF frames of the F/T sensors whose wrenches ``update`` receives
                (a calibrated robot's sensor offsets are subtracted from them).
            friction: optional joint friction model τ_μ (default: the calibrated robot's,
                ``robot.calibration``, else none).
            torque_hold: how the motor torque acts between samples: "trapezoid" (measured
                torques, linear in between) or "previous" (a command held from sample k−1
                to sample k, as simulators apply it).
            wrench_hold: the same for the F/T wrenches (default: as ``torque_hold``).
                A simulator that computes contact forces at the start of each step (MuJoCo)
                is "previous".
        """
        if not robot.floating:
            raise ContactResidualsError(
                f"robot {robot.name!r} is fixed-base; use ClassicalResidualObserver"
            )
        if not (np.isfinite(dt) and dt > 0):
            raise ContactResidualsError(f"dt must be positive, got {dt}")
        self.robot = robot
        self.dt = float(dt)
        n = robot.n
        self.n = n
        self.gain_internal = _gain_vector("gain_internal", gain_internal, n)
        self.gain_external = _gain_vector("gain_external", gain_external, 6)
        self.sensors = FTSensors.at(robot, ft_frames)
        friction = default_friction(robot, friction)
        self.friction = friction
        self.torque_hold = torque_hold
        self.wrench_hold = wrench_hold or torque_hold
        self._hold = (
            _hold_code("torque_hold", torque_hold),
            _hold_code("wrench_hold", self.wrench_hold),
        )
        self._fric = _friction_array(n, friction)
        self._ci, self._cf = pack_observer_constants(robot, self.sensors, self._fric)
        self._work = np.zeros(observer_work_shape(n))
        self._st = np.zeros((STATE_ROWS, n + 6))
        self._st[S_K, :n] = self.gain_internal
        self._st[S_K, n:] = self.gain_external
        self.reset()
        r = self._st[S_R]
        self._out = ResidualOutput(r[:n], r[n:], r[n + 3 :], r[n : n + 3])
        self._no_ft = np.zeros((0, 3))
        self._ftf_buf = np.zeros((self.sensors.k, 3))
        self._ftm_buf = np.zeros((self.sensors.k, 3))

    def reset(self) -> None:
        """Forget the history: the next update is a warm start with r = 0."""
        self._st[[S_P, S_B, S_R, S_A, S_T, S_W, S_MISC]] = 0.0
        self._st[S_MISC, M_HOLD_TAU], self._st[S_MISC, M_HOLD_FT] = self._hold
        self._st[S_MISC, M_T_PREV] = np.nan
        self._st[S_MISC, M_DT_NOMINAL] = self.dt

    @property
    def r_int(self) -> Array:
        return self._out.r_int

    @property
    def r_ext(self) -> Array:
        return self._out.r_ext

    def update(
        self,
        state: RobotState,
        tau_motor: Array,
        ft_wrenches: tuple[Array, Array] | None = None,
        t: float | None = None,
    ) -> ResidualOutput:
        """Process one sample.

        Args:
            state: the robot state at this sample.
            tau_motor: joint torques applied by the actuators (n,).
            ft_wrenches: ``(forces, moments)``, each (k, 3), the wrench the environment
                applies at each F/T frame, in the sensor frame, moment about its origin.
            t: timestamp (s); dt is taken from consecutive timestamps. Without it the
                nominal dt is used.

        Returns:
            The updated residuals (views, overwritten by the next update).

        Raises:
            ContactResidualsError: wrong sizes, NaN/Inf, or a timestamp that does not increase.
        """
        ftf, ftm = (self._no_ft, self._no_ft) if ft_wrenches is None else ft_wrenches
        if self.sensors.has_offsets and ft_wrenches is not None:
            ftf, ftm = self._offset_corrected(ftf, ftm)
        tt = np.nan if t is None else t
        try:
            status = _observer_step(
                self._ci,
                self._cf,
                state.q,
                state.dq,
                state.packed_base,
                tau_motor,
                ftf,
                ftm,
                tt,
                self._st,
                self._work,
            )
        except (TypeError, ValueError, AttributeError, NumbaError):  # not float arrays
            status = _observer_step(
                self._ci,
                self._cf,
                state.q,
                state.dq,
                state.packed_base,
                _float_array("tau_motor", tau_motor, 1),
                _float_array("ft forces", ftf, 2),
                _float_array("ft moments", ftm, 2),
                float(tt),
                self._st,
                self._work,
            )
        if status:
            self._raise(status, state, tau_motor, ftf, ftm, t)
        self._out.time = self._st[S_MISC, M_T_PREV]
        return self._out

    def _offset_corrected(self, ftf: Any, ftm: Any) -> tuple[Any, Any]:
        """Wrenches minus the sensor offsets, into preallocated buffers (shape errors are left
        to the compiled step, which reports them)."""
        k = self.sensors.k
        f_off, m_off = self.sensors.force_offset, self.sensors.moment_offset
        if np.shape(ftf) != (k, 3) or np.shape(ftm) != (k, 3) or f_off is None or m_off is None:
            return ftf, ftm
        np.subtract(ftf, f_off, out=self._ftf_buf)
        np.subtract(ftm, m_off, out=self._ftm_buf)
        return self._ftf_buf, self._ftm_buf

    def _raise(self, status: int, state: RobotState, tau: Any, ftf: Any, ftm: Any, t: Any) -> None:
        k = self.sensors.k
        if status == BAD_SIZE:
            raise ContactResidualsError(
                f"state and tau_motor must have {self.n} joints, got {state.q.shape[0]} and "
                f"{np.shape(tau)}"
            )
        if status == BAD_FT:
            raise ContactResidualsError(
                f"ft_wrenches must be two ({k}, 3) arrays (forces, moments) for the F/T frames "
                f"{list(self.sensors.frames)}, got {np.shape(ftf)} and {np.shape(ftm)}"
            )
        if status == BAD_TIME:
            raise ContactResidualsError(
                f"timestamps must increase strictly: {t} after {self._st[S_MISC, M_T_PREV]}"
            )
        raise ContactResidualsError(f"non-finite input (NaN or Inf) at t={t}")


def _float_array(name: str, a: Any, ndim: int) -> Array:
    try:
        arr = np.ascontiguousarray(a, dtype=float)
    except (TypeError, ValueError):
        raise ContactResidualsError(f"{name} must be numeric") from None
    if arr.ndim != ndim:
        raise ContactResidualsError(f"{name} must have {ndim} dimension(s), got shape {arr.shape}")
    return arr


class ClassicalResidualObserver:
    """Classical residual (eq. 7) on the virtual-joint model (8) or on a fixed-base robot.

    For a floating robot ``r`` has ``n + 6`` entries, the 6 virtual joints first
    ([x, y, z, yaw, pitch, roll], see :mod:`virtual_model`); ``C_v`` comes from n + 6
    modified Newton-Euler calls (the paper's O(n²) route). For a fixed-base robot r has n
    entries.
    """

    def __init__(
        self,
        robot: RobotModel,
        dt: float,
        gain: float | ArrayLike = 50.0,
        ft_frames: Sequence[str] = (),
        friction: JointFriction | None = None,
        torque_hold: str = "trapezoid",
        wrench_hold: str | None = None,
    ) -> None:
        """Create the observer (arguments as :class:`ResidualObserver`, one gain K_i)."""
        if not (np.isfinite(dt) and dt > 0):
            raise ContactResidualsError(f"dt must be positive, got {dt}")
        self.robot = robot
        self.dt = float(dt)
        self.floating = robot.floating
        if robot.floating:
            vm = virtual_joint_model(robot)
            self._ti, self._tf = vm.tree_int, vm.tree_float
        else:
            self._ti, self._tf = robot.tree_int, robot.tree_float
        self.offset = 6 if robot.floating else 0
        self.nv = robot.n + self.offset
        self.gain = _gain_vector("gain", gain, self.nv)
        self.sensors = FTSensors.at(robot, ft_frames)
        friction = default_friction(robot, friction)
        self.friction = friction
        self._hold = (
            _hold_code("torque_hold", torque_hold),
            _hold_code("wrench_hold", wrench_hold or torque_hold),
        )
        self._fric = _friction_array(robot.n, friction)
        self._st = np.zeros((STATE_ROWS, self.nv))
        self._st[S_K] = self.gain
        self._st[S_MISC, 2:4] = self._hold
        self._work = np.zeros(classical_work_shape(self.nv))
        self._out = np.zeros(3 * self.nv)
        self._qv = np.zeros(self.nv)
        self._dqv = np.zeros(self.nv)
        self._no_ft = np.zeros((0, 3))
        self._t_prev = np.nan

    def reset(self) -> None:
        self._st[[S_P, S_B, S_R, S_A, S_T, S_W]] = 0.0
        self._st[S_MISC] = 0.0
        self._st[S_MISC, 2:4] = self._hold
        self._t_prev = np.nan

    @property
    def r(self) -> Array:
        """The residual (n + 6,) for a floating robot (virtual joints first), else (n,)."""
        return self._st[S_R]

    def update(
        self,
        state: RobotState,
        tau_motor: Array,
        ft_wrenches: tuple[Array, Array] | None = None,
        t: float | None = None,
    ) -> Array:
        """Process one sample (arguments as :meth:`ResidualObserver.update`); returns r."""
        dt, t = _check_dt(t, self._t_prev, self.dt)
        ftf, ftm = _check_ft(self.sensors, ft_wrenches, self._no_ft)
        ftf, ftm = self.sensors.corrected(ftf, ftm)
        n = self.robot.n
        if state.q.shape[0] != n or np.shape(tau_motor) != (n,):
            raise ContactResidualsError(f"state and tau_motor must have {n} joints")
        if self.floating:
            pos = state.base_position if state.base_position is not None else np.zeros(3)
            virtual_coordinates_kernel(
                state.base_quaternion,
                pos,
                state.base_angular_velocity,
                state.base_linear_velocity,
                state.q,
                state.dq,
                self._qv,
                self._dqv,
            )
        else:
            self._qv[:] = state.q
            self._dqv[:] = state.dq
        status = _classical_step(
            self._ti,
            self._tf,
            self.sensors.bodies,
            self.sensors.body_X_sensor,
            self._fric,
            self.offset,
            self._qv,
            self._dqv,
            np.asarray(tau_motor, dtype=float),
            ftf,
            ftm,
            dt,
            self._st,
            self._work,
            self._out,
        )
        if status:
            raise ContactResidualsError(f"non-finite input (NaN or Inf) at t={t}")
        self._t_prev = t
        return self._st[S_R]


@njit(cache=True)
def _run_batch(ci, cf, time, q, dq, base, tau, ftf, ftm, st, work, r_out, k0, k1):  # type: ignore[no-untyped-def]
    """Internal + external residuals for samples k0..k1−1.

    Returns −1, or the index of the first bad sample (status in ``st`` is not updated)."""
    for k in range(k0, k1):
        status = _observer_step(
            ci, cf, q[k], dq[k], base[k], tau[k], ftf[k], ftm[k], time[k], st, work
        )
        if status != OK:
            return k * 8 + status
        r_out[k] = st[S_R]
    return -1


@njit(cache=True)
def _run_classical_batch(  # type: ignore[no-untyped-def]
    ti,
    tf,
    ftb,
    ftX,
    fric,
    offset,
    time,
    q,
    dq,
    quat,
    w0,
    vl0,
    pos,
    tau,
    ftf,
    ftm,
    st,
    work,
    out,
    qv,
    dqv,
    r_out,
    k0,
    k1,
):
    """Classical residual for samples k0..k1−1; returns the first bad sample or −1."""
    for k in range(k0, k1):
        dt = time[k] - time[k - 1] if k > 0 else 1.0
        if offset == 6:
            virtual_coordinates_kernel(quat[k], pos[k], w0[k], vl0[k], q[k], dq[k], qv, dqv)
        else:
            qv[:] = q[k]
            dqv[:] = dq[k]
        status = _classical_step(
            ti, tf, ftb, ftX, fric, offset, qv, dqv, tau[k], ftf[k], ftm[k], dt, st, work, out
        )
        if status:
            return k
        r_out[k] = st[S_R]
    return -1


def run_observers(
    observer: ResidualObserver | ClassicalResidualObserver,
    time: Array,
    q: Array,
    dq: Array,
    base_quaternion: Array,
    base_angular_velocity: Array,
    base_linear_velocity: Array,
    tau_motor: Array,
    ft_force: Array,
    ft_moment: Array,
    base_position: Array | None = None,
    chunk: int = 0,
    progress: Callable[[int], object] | None = None,
) -> Array:
    """Run an observer over arrays of T samples in compiled code (batch mode).

    The observer is reset first; the first sample is its warm start. Arrays are in the
    robot's joint order; F/T arrays are (T, k, 3) in the observer's ``ft_frames`` order;
    times must increase strictly (the log reader checks it).

    Args:
        observer: the observer to run.
        time: timestamps (T,), s.
        q, dq, tau_motor: (T, n).
        base_quaternion: (T, 4) (x, y, z, w).
        base_angular_velocity, base_linear_velocity: (T, 3) in F0.
        ft_force, ft_moment: (T, k, 3) in the sensor frames.
        base_position: (T, 3) world, optional (the classical virtual coordinates use it).
        chunk: samples per compiled call (0: all), for progress reporting.
        progress: called with the number of samples done after each chunk.

    Returns:
        (T, n + 6) ``[r_int | r_ext]`` for a :class:`ResidualObserver` (r_ext as
        [moment; force] in F0), or (T, nv) for a :class:`ClassicalResidualObserver`.
    """
    observer.reset()
    T = int(np.shape(time)[0])

    def c(a: ArrayLike) -> Array:
        return np.ascontiguousarray(a, dtype=float)

    time_, q_, dq_, tau_ = c(time), c(q), c(dq), c(tau_motor)
    quat, w0, vl0 = c(base_quaternion), c(base_angular_velocity), c(base_linear_velocity)
    ftf, ftm = c(ft_force), c(ft_moment)
    pos = c(base_position) if base_position is not None else np.zeros((T, 3))
    base = np.ascontiguousarray(np.concatenate([quat, w0, vl0], axis=1))
    if base.shape != (T, 10):
        raise ContactResidualsError("base arrays must be (T, 4), (T, 3) and (T, 3)")
    norms = np.linalg.norm(quat, axis=1)
    off = np.abs(norms - 1.0) > 1e-3
    if np.any(off):
        raise ContactResidualsError(
            f"base_quaternion must have unit norm (sample {int(np.argmax(off))})"
        )
    base[:, :4] /= norms[:, None]
    k_ft = observer.sensors.k
    if ftf.shape != (T, k_ft, 3) or ftm.shape != (T, k_ft, 3):
        raise ContactResidualsError(f"ft_force and ft_moment must have shape ({T}, {k_ft}, 3)")
    ftf, ftm = observer.sensors.corrected(ftf, ftm)  # calibrated sensor offsets
    ftf, ftm = np.ascontiguousarray(ftf), np.ascontiguousarray(ftm)
    step = chunk if chunk > 0 else max(T, 1)
    if isinstance(observer, ResidualObserver):
        r_out = np.zeros((T, observer.n + 6))
    else:
        r_out = np.zeros((T, observer.nv))
    for k0 in range(0, T, step):
        k1 = min(T, k0 + step)
        if isinstance(observer, ResidualObserver):
            bad = _run_batch(
                observer._ci,
                observer._cf,
                time_,
                q_,
                dq_,
                base,
                tau_,
                ftf,
                ftm,
                observer._st,
                observer._work,
                r_out,
                k0,
                k1,
            )
        else:
            bad = _run_classical_batch(
                observer._ti,
                observer._tf,
                observer.sensors.bodies,
                observer.sensors.body_X_sensor,
                observer._fric,
                observer.offset,
                time_,
                q_,
                dq_,
                quat,
                w0,
                vl0,
                pos,
                tau_,
                ftf,
                ftm,
                observer._st,
                observer._work,
                observer._out,
                observer._qv,
                observer._dqv,
                r_out,
                k0,
                k1,
            )
        if bad >= 0:
            if isinstance(observer, ResidualObserver):
                sample, status = divmod(bad, 8)
                what = {
                    BAD_TIME: "timestamps must increase strictly",
                    BAD_SIZE: "joint arrays have the wrong size",
                    BAD_FT: "F/T arrays have the wrong shape",
                }.get(status, "non-finite input (NaN or Inf)")
                raise ContactResidualsError(f"{what} at sample {sample}")
            raise ContactResidualsError(f"non-finite input (NaN or Inf) at sample {bad}")
        if progress is not None:
            progress(k1 - k0)
    if T and isinstance(observer, ClassicalResidualObserver):
        observer._t_prev = float(time_[-1])
    return r_out
