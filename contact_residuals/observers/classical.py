"""Classical residual (eq. 7) on the virtual-joint model (8) of a floating base, or on a fixed
base: the paper's O(n²) baseline, C(q, q̇)ᵀq̇ by n modified Newton-Euler calls.

Same discrete momentum observer as :mod:`~contact_residuals.observers.residual` (the step of
:mod:`~contact_residuals.observers.momentum_filter`); r (n + 6,): 6 virtual joints, then the
joints.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from contact_residuals.dynamics.floating_base import GRAVITY
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.dynamics.state import RobotState
from contact_residuals.dynamics.virtual_model import (
    add_path_wrench,
    classical_terms_kernel,
    classical_work_shape,
    virtual_coordinates_kernel,
    virtual_joint_model,
)
from contact_residuals.errors import ContactResidualsError
from contact_residuals.observers.friction import JointFriction, default_friction, friction_array
from contact_residuals.observers.ft_sensors import FTSensors, check_ft_wrenches
from contact_residuals.observers.momentum_filter import (
    S_A,
    S_B,
    S_K,
    S_MISC,
    S_P,
    S_R,
    S_T,
    S_W,
    STATE_ROWS,
    check_dt,
    gain_vector,
    hold_code,
    residual_update_kernel,
)

Array = NDArray[np.float64]

__all__ = ["ClassicalResidualObserver"]


@njit(cache=True)
def classical_step_kernel(
    ti, tf, ftb, ftX, fric, offset, qv, dqv, tau, ftf, ftm, dt, st, work, out
):  # type: ignore[no-untyped-def]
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
        tau_m[offset + j] = (
            tau[j]
            - fric[4, j]
            - (fric[0, j] * dqv[offset + j] + fric[1, j] * np.tanh(dqv[offset + j] / fric[2, j]))
        )
        p[offset + j] += fric[3, j] * dqv[offset + j]  # rotor momentum: (M + diag(I_a)) q̇
    residual_update_kernel(st, p, beta, tau_m, wrench, dt)
    return 0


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
        self.gain = gain_vector("gain", gain, self.nv)
        self.sensors = FTSensors.at(robot, ft_frames)
        friction = default_friction(robot, friction)
        self.friction = friction
        self._hold = (
            hold_code("torque_hold", torque_hold),
            hold_code("wrench_hold", wrench_hold or torque_hold),
        )
        cal = robot.calibration
        self._fric = friction_array(
            robot.n,
            friction,
            None if cal is None else cal.armature,
            None if cal is None else cal.torque_bias,
        )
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
        dt, t = check_dt(t, self._t_prev, self.dt)
        ftf, ftm = check_ft_wrenches(self.sensors, ft_wrenches, self._no_ft)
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
        status = classical_step_kernel(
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
