"""The internal (eq. 11) and external (eq. 16) residuals of the floating base, in one
observer (the classical residual of eq. 7 is :mod:`~contact_residuals.observers.classical`).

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

Fixed base (``robot.floating`` False: an arm on its mount, the known contact at F0 whose
wrench is unknown): the same observer runs eq. 7 on the fixed base, De Luca's momentum
observer, ``p = M q̇``, ``β = τ_m + Cᵀ q̇ − g``
(:func:`~contact_residuals.dynamics.momentum.fixed_base_momentum_kernel`, O(n), no matrix),
so ``r_int → Σ Jᵀ f`` with the fixed-base Jacobians. The mount absorbs every wrench on the
base: r_ext is not observable and its channels stay zero (the estimate writes NaN).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit
from numba.core.errors import NumbaError
from numpy.typing import ArrayLike, NDArray

from contact_residuals.dynamics.model import RobotModel
from contact_residuals.dynamics.momentum import (
    WORK_COLUMNS,
    fixed_base_momentum_kernel,
    momentum_terms_kernel,
)
from contact_residuals.dynamics.state import RobotState
from contact_residuals.errors import ContactResidualsError
from contact_residuals.observers.friction import JointFriction, default_friction, friction_array
from contact_residuals.observers.ft_sensors import FTSensors
from contact_residuals.observers.momentum_filter import (
    BAD_FT,
    BAD_SIZE,
    BAD_TIME,
    BAD_VALUE,
    M_DT_NOMINAL,
    M_HOLD_FT,
    M_HOLD_TAU,
    M_T_PREV,
    OK,
    S_A,
    S_B,
    S_K,
    S_MISC,
    S_P,
    S_R,
    S_T,
    S_W,
    STATE_ROWS,
    float_array,
    gain_vector,
    hold_code,
    residual_update_kernel,
)

Array = NDArray[np.float64]

__all__ = ["ResidualObserver", "ResidualOutput"]


def pack_observer_constants(
    robot: RobotModel, sensors: FTSensors, fric: Array
) -> tuple[NDArray[np.int64], Array]:
    """Packed constants of :func:`observer_step_kernel`:
    ``ci = [nb, k, ti (nb×2), ftb (k), fixed]`` (``fixed`` 1 for a fixed-base robot) and
    ``cf = [tf (nb×54), ftX (k×36), friction (5×n)]`` (viscous, Coulomb, velocity scale,
    rotor inertia, torque bias: :func:`~contact_residuals.observers.friction.friction_array`;
    few arguments: numba's dispatch costs ~0.1 µs per array)."""
    nb, k = robot.n + 1, sensors.k
    fixed = [0 if robot.floating else 1]
    ci = np.concatenate([[nb, k], robot.tree_int.reshape(-1), sensors.bodies, fixed])
    ci = ci.astype(np.int64)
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
def observer_step_kernel(ci, cf, q, dq, base, tau, ftf, ftm, t, st, work):  # type: ignore[no-untyped-def]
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
    fric = cf[o + 36 * k : o + 36 * k + 5 * n].reshape((5, n))
    scratch = work[nb]
    pb = scratch[: 3 * n + 18]
    if ci[2 + 2 * nb + k] == 1:  # fixed base: eq. 7, the base channels stay zero
        fixed_base_momentum_kernel(
            ti, tf, q, dq, base[4:7], base[7:10], base[0:4], ftb, ftX, ftf, ftm, work, pb
        )
    else:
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
        # the drive train of a calibrated arm: torque bias τ_0, rotor momentum I_a q̇
        tau_m[j] = (
            tau[j] - fric[4, j] - (fric[0, j] * dq[j] + fric[1, j] * np.tanh(dq[j] / fric[2, j]))
        )
        wrench[j] = pb[2 * n + 12 + j]  # τ̄_c (eq. 10)
        p[j] = pb[j] + fric[3, j] * dq[j]
        beta[j] = pb[n + j]
    for c in range(6):
        p[n + c] = pb[2 * n + c]
        beta[n + c] = pb[2 * n + 6 + c]
        wrench[n + c] = pb[3 * n + 12 + c]  # f̄_sum (eq. 16)
    residual_update_kernel(st, p, beta, tau_m, wrench, dt)
    st[S_MISC, M_T_PREV] = t
    return OK


def observer_work_shape(n: int) -> tuple[int, int]:
    """Shape of the scratch array of :func:`observer_step_kernel` (n + 1 body rows + 1 row)."""
    return (n + 2, max(WORK_COLUMNS, 7 * n + 36))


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
            robot: the robot; on a fixed base r_int is the eq. 7 residual, r_ext stays 0.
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
        if not (np.isfinite(dt) and dt > 0):
            raise ContactResidualsError(f"dt must be positive, got {dt}")
        self.robot = robot
        self.dt = float(dt)
        n = robot.n
        self.n = n
        self.gain_internal = gain_vector("gain_internal", gain_internal, n)
        self.gain_external = gain_vector("gain_external", gain_external, 6)
        self.sensors = FTSensors.at(robot, ft_frames)
        friction = default_friction(robot, friction)
        self.friction = friction
        self.torque_hold = torque_hold
        self.wrench_hold = wrench_hold or torque_hold
        self._hold = (
            hold_code("torque_hold", torque_hold),
            hold_code("wrench_hold", self.wrench_hold),
        )
        cal = robot.calibration
        self._fric = friction_array(
            n,
            friction,
            None if cal is None else cal.armature,
            None if cal is None else cal.torque_bias,
        )
        self._ci, self._cf = pack_observer_constants(robot, self.sensors, self._fric)
        self._work = np.zeros(observer_work_shape(n))
        self._st = np.zeros((STATE_ROWS, n + 6))
        self._st[S_K, :n] = self.gain_internal
        self._st[S_K, n:] = self.gain_external
        self.reset()
        r = self._st[S_R]
        self._out = ResidualOutput(r[:n], r[n:], r[n + 3 :], r[n : n + 3])
        self._no_ft = np.zeros((0, 3))
        self._has_offsets = self.sensors.has_offsets  # a plain bool on the hot path
        self._ftf_buf = np.zeros((self.sensors.k, 3))
        self._ftm_buf = np.zeros((self.sensors.k, 3))

    def reset(self) -> None:
        """Forget the history: the next update is a warm start with r = 0."""
        self._st[[S_P, S_B, S_R, S_A, S_T, S_W, S_MISC]] = 0.0
        self._st[S_MISC, M_HOLD_TAU], self._st[S_MISC, M_HOLD_FT] = self._hold
        self._st[S_MISC, M_T_PREV] = np.nan
        self._st[S_MISC, M_DT_NOMINAL] = self.dt

    @property
    def kernel_arrays(self) -> tuple[NDArray[np.int64], Array, Array, Array]:
        """``(ci, cf, state, work)`` of :func:`observer_step_kernel` (for observers built on it)."""
        return self._ci, self._cf, self._st, self._work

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
        if self._has_offsets and ft_wrenches is not None:
            ftf, ftm = self.offset_corrected(ftf, ftm)
        tt = np.nan if t is None else t
        try:
            status = observer_step_kernel(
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
            status = observer_step_kernel(
                self._ci,
                self._cf,
                state.q,
                state.dq,
                state.packed_base,
                float_array("tau_motor", tau_motor, 1),
                float_array("ft forces", ftf, 2),
                float_array("ft moments", ftm, 2),
                float(tt),
                self._st,
                self._work,
            )
        if status:
            self._raise(status, state, tau_motor, ftf, ftm, t)
        self._out.time = self._st[S_MISC, M_T_PREV]
        return self._out

    def offset_corrected(self, ftf: Any, ftm: Any) -> tuple[Any, Any]:
        """Wrenches minus the calibrated sensor offsets, into preallocated buffers (shape
        errors are left to the compiled step, which reports them)."""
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
