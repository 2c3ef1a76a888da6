"""Regressors of the floating-base momentum equation, linear in the inertial parameters.

The generalized momentum of the full floating-base model (n + 6 coordinates, base first,
[angular; linear] in F0, then the joints) and the rate term of the momentum observer are
linear in the inertial parameters π (10 per body):

    p = M(q) ν = Y_p(q, ν) π,        ṗ = β + τ_ext,        β = Cᵀ ν − g = Y_β(q, ν) π,

with, per body b (h_b = I_b v_b its momentum, f_g,b = I_b a_g,b its weight, both in the
body frame) and per joint j (S_j, v_j in body j's frame):

    p_j = S_jᵀ H_j,      β_j = (v_j × S_j)ᵀ H_j + S_jᵀ G_j,
    p_0 = H_0,           β_0 = −v_0 ×* H_0 + G_0,

where H_j, G_j are the sums of h_b, f_g,b over the subtree of j expressed in frame j (the
composite momentum of eq. 16 and Alg. 1 of the paper, here with the parameters left
symbolic). Integrating ṗ = β + τ_ext over a window [t_a, t_b] gives an equation without
joint accelerations (the residual/momentum form of the paper's observers, eq. 7, 11, 16):

    (Y_p(t_b) − Y_p(t_a) − ∫ Y_β dt) π + ∫ Sᵀ τ_μ dt + ∫ J_ftᵀ w_off dt
        = ∫ Sᵀ τ dt + ∫ J_ftᵀ w_meas dt,

linear in π, in the joint friction τ_μ = b ⊙ q̇ + c ⊙ tanh(q̇ / s) and in the F/T offsets
w_off (measured wrench = true wrench + offset, sensor frame).

Parameters per body follow Pinocchio's ``Inertia.toDynamicParameters`` order, about the body
origin in body axes: ``[m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from contact_residuals.dynamics.floating_base import GRAVITY
from contact_residuals.dynamics.kernels import (
    FASTMATH,
    crf,
    crm,
    jcalc,
    load6,
    quat_to_rot,
    store6,
    xforce_t,
    xmotion,
)
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.dynamics.state import RobotState
from contact_residuals.errors import ContactResidualsError
from contact_residuals.observers.ft_sensors import FTSensors

__all__ = [
    "PARAMS_PER_BODY",
    "PARAM_NAMES",
    "momentum_regressor",
    "fixed_base_regressor",
    "generalized_ft_force",
    "WindowSystem",
    "window_system",
    "window_bounds",
    "friction_columns",
]

Array = NDArray[np.float64]

PARAMS_PER_BODY = 10
PARAM_NAMES = ("m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")
HOLD_TRAPEZOID, HOLD_PREVIOUS = 0, 1


@njit(inline="always", cache=True, fastmath=FASTMATH)
def _momentum_block(v0, v1, v2, v3, v4, v5, F):  # type: ignore[no-untyped-def]
    """F[c] = ∂(I v)/∂π_c (10, 6): the body momentum I v as a linear map of its parameters.

    ``I v = [Ī ω + h × u; m u − h × ω]`` for v = [ω; u], h = m c, Ī about the origin.
    """
    for c in range(10):
        for a in range(6):
            F[c, a] = 0.0
    F[0, 3], F[0, 4], F[0, 5] = v3, v4, v5  # m
    F[1, 1], F[1, 2], F[1, 4], F[1, 5] = -v5, v4, v2, -v1  # h_x: e_x × u ; ω × e_x
    F[2, 0], F[2, 2], F[2, 3], F[2, 5] = v5, -v3, -v2, v0  # h_y
    F[3, 0], F[3, 1], F[3, 3], F[3, 4] = -v4, v3, v1, -v0  # h_z
    F[4, 0] = v0  # Ixx
    F[5, 0], F[5, 1] = v1, v0  # Ixy
    F[6, 1] = v1  # Iyy
    F[7, 0], F[7, 2] = v2, v0  # Ixz
    F[8, 1], F[8, 2] = v2, v1  # Iyz
    F[9, 2] = v2  # Izz


@njit(cache=True, fastmath=FASTMATH)
def _kinematics(ti, tf, q, dq, base, kin):  # type: ignore[no-untyped-def]
    """Per body: kin[i] = E(9) | r(3) | v_i(6) | a_g,i(6) | v_i × S_i(6) (body frames).

    ``base`` = [quaternion xyzw | ω0 | v_lin] (RobotState.packed_base); a_g = [0; g] is the
    gravity field as a spatial acceleration.
    """
    nb = ti.shape[0]
    R = np.empty(9)
    quat_to_rot(base[0:4], R)
    g = -GRAVITY  # world z component
    kin[0, 12:18] = base[4:10]
    kin[0, 18], kin[0, 19], kin[0, 20] = 0.0, 0.0, 0.0
    kin[0, 21], kin[0, 22], kin[0, 23] = R[6] * g, R[7] * g, R[8] * g  # R0ᵀ (0, 0, g)
    for i in range(1, nb):
        lam = ti[i, 0]
        jcalc(ti, tf, i, q[i - 1], kin[i, 0:9], kin[i, 9:12])
        E = kin[i, 0:9]
        r = kin[i, 9:12]
        v = xmotion(E, r, load6(kin, lam, 12))
        s = load6(tf, i, 0)
        qd = dq[i - 1]
        v = (
            v[0] + s[0] * qd,
            v[1] + s[1] * qd,
            v[2] + s[2] * qd,
            v[3] + s[3] * qd,
            v[4] + s[4] * qd,
            v[5] + s[5] * qd,
        )
        store6(kin, i, 12, v)
        store6(kin, i, 18, xmotion(E, r, load6(kin, lam, 18)))
        store6(kin, i, 24, crm(v, s))


@njit(cache=True, fastmath=FASTMATH)
def _regressor_rows(ti, tf, kin, Yp, Yb, Fv, Fg, want_p):  # type: ignore[no-untyped-def]
    """Y_p (if want_p) and Y_β (n + 6, 10 nb) from the kinematics (module docstring)."""
    nb = ti.shape[0]
    Yb[:, :] = 0.0
    if want_p:
        Yp[:, :] = 0.0
    v0 = load6(kin, 0, 12)
    for b in range(nb):
        _momentum_block(kin[b, 12], kin[b, 13], kin[b, 14], kin[b, 15], kin[b, 16], kin[b, 17], Fv)
        _momentum_block(kin[b, 18], kin[b, 19], kin[b, 20], kin[b, 21], kin[b, 22], kin[b, 23], Fg)
        c0 = 10 * b
        i = b
        while i >= 1:
            row = 5 + i
            for c in range(10):
                fv = load6(Fv, c, 0)
                fg = load6(Fg, c, 0)
                sv = 0.0
                vs = 0.0
                sg = 0.0
                for a in range(6):
                    sv += tf[i, a] * fv[a]
                    vs += kin[i, 24 + a] * fv[a]
                    sg += tf[i, a] * fg[a]
                Yb[row, c0 + c] = vs + sg
                if want_p:
                    Yp[row, c0 + c] = sv
                E = kin[i, 0:9]
                r = kin[i, 9:12]
                store6(Fv, c, 0, xforce_t(E, r, fv))
                store6(Fg, c, 0, xforce_t(E, r, fg))
            i = ti[i, 0]
        for c in range(10):
            fv = load6(Fv, c, 0)
            cf = crf(v0, fv)
            for a in range(6):
                Yb[a, c0 + c] = Fg[c, a] - cf[a]
                if want_p:
                    Yp[a, c0 + c] = fv[a]


@njit(cache=True, fastmath=FASTMATH)
def _ft_generalized(ti, tf, kin, ftb, ftX, ftf, ftm, Qm, Qo):  # type: ignore[no-untyped-def]
    """Generalized forces (n + 6) of the measured F/T wrenches (Qm) and of unit offsets
    (Qo, (n + 6, 6 k): sensor s, component [moment xyz, force xyz] in the sensor frame).

    A wrench w at body b acts as J_bᵀ w: base rows = w in F0, joint rows S_jᵀ w^(j) for the
    joints j on b's path to the base.
    """
    Qm[:] = 0.0
    Qo[:, :] = 0.0
    k = ftb.shape[0]
    W = np.empty((7, 6))
    for s in range(k):
        X = ftX[s]
        for a in range(6):
            acc = 0.0
            for c in range(3):
                acc += X[6 * a + c] * ftm[s, c] + X[6 * a + 3 + c] * ftf[s, c]
            W[6, a] = acc
            for u in range(6):  # unit wrench u in the sensor frame → body frame: column u
                W[u, a] = X[6 * a + u]
        i = ftb[s]
        while i >= 1:
            row = 5 + i
            for u in range(7):
                w = load6(W, u, 0)
                acc = 0.0
                for a in range(6):
                    acc += tf[i, a] * w[a]
                if u == 6:
                    Qm[row] += acc
                else:
                    Qo[row, 6 * s + u] += acc
                store6(W, u, 0, xforce_t(kin[i, 0:9], kin[i, 9:12], w))
            i = ti[i, 0]
        for a in range(6):
            Qm[a] += W[6, a]
            for u in range(6):
                Qo[a, 6 * s + u] += W[u, a]


@njit(cache=True)
def _window_kernel(  # type: ignore[no-untyped-def]
    ti,
    tf,
    ftb,
    ftX,
    time,
    q,
    dq,
    base,
    tau,
    ftf,
    ftm,
    starts,
    stops,
    hold_tau,
    hold_ft,
    Wp,
    Wo,
    y,
):
    """Accumulate the window equations (module docstring) for windows [starts[w], stops[w]].

    Wp (nw, n+6, 10 nb), Wo (nw, n+6, 6k), y (nw, n+6). Integrals: β by the trapezoid rule
    (as the observers), torques and F/T terms by the trapezoid rule or held from the previous
    sample (``hold_* == 1``).
    """
    nb = ti.shape[0]
    n = nb - 1
    m = n + 6
    k6 = Wo.shape[2]
    kin = np.zeros((nb, 30))
    Yp = np.zeros((m, 10 * nb))
    Yb = np.zeros((m, 10 * nb))
    Yb_prev = np.zeros((m, 10 * nb))
    Fv = np.zeros((10, 6))
    Fg = np.zeros((10, 6))
    Qm = np.zeros(m)
    Qo = np.zeros((m, k6))
    Qm_prev = np.zeros(m)
    Qo_prev = np.zeros((m, k6))
    for w in range(starts.shape[0]):
        ka = starts[w]
        kb = stops[w]
        for kk in range(ka, kb + 1):
            _kinematics(ti, tf, q[kk], dq[kk], base[kk], kin)
            boundary = kk == ka or kk == kb
            _regressor_rows(ti, tf, kin, Yp, Yb, Fv, Fg, boundary)
            _ft_generalized(ti, tf, kin, ftb, ftX, ftf[kk], ftm[kk], Qm, Qo)
            if kk == ka:
                for r in range(m):
                    for c in range(10 * nb):
                        Wp[w, r, c] -= Yp[r, c]
            else:
                dt = time[kk] - time[kk - 1]
                h = 0.5 * dt
                for r in range(m):
                    for c in range(10 * nb):
                        Wp[w, r, c] -= h * (Yb[r, c] + Yb_prev[r, c])
                a_now = 0.0 if hold_tau == HOLD_PREVIOUS else 0.5
                f_now = 0.0 if hold_ft == HOLD_PREVIOUS else 0.5
                for j in range(n):
                    y[w, 6 + j] += dt * (a_now * tau[kk, j] + (1.0 - a_now) * tau[kk - 1, j])
                for r in range(m):
                    y[w, r] += dt * (f_now * Qm[r] + (1.0 - f_now) * Qm_prev[r])
                    for c in range(k6):
                        Wo[w, r, c] += dt * (f_now * Qo[r, c] + (1.0 - f_now) * Qo_prev[r, c])
            if kk == kb:
                for r in range(m):
                    for c in range(10 * nb):
                        Wp[w, r, c] += Yp[r, c]
            Yb_prev[:, :] = Yb
            Qm_prev[:] = Qm
            Qo_prev[:, :] = Qo


@njit(cache=True)
def _sample_kernel(ti, tf, ftb, ftX, q, dq, base, ftf, ftm, Yp, Yb, Qm, Qo):  # type: ignore[no-untyped-def]
    nb = ti.shape[0]
    kin = np.zeros((nb, 30))
    Fv = np.zeros((10, 6))
    Fg = np.zeros((10, 6))
    _kinematics(ti, tf, q, dq, base, kin)
    _regressor_rows(ti, tf, kin, Yp, Yb, Fv, Fg, True)
    _ft_generalized(ti, tf, kin, ftb, ftX, ftf, ftm, Qm, Qo)


def momentum_regressor(robot: RobotModel, state: RobotState) -> tuple[Array, Array]:
    """Y_p and Y_β of one state (module docstring).

    Args:
        robot: floating-base robot.
        state: the state (base velocities in F0).

    Returns:
        ``(Y_p, Y_β)``, each (n + 6, 10 (n + 1)): rows = base [angular; linear] in F0, then the
        joints; columns = the 10 parameters of each body (:data:`PARAM_NAMES`).
    """
    m, nb = robot.n + 6, robot.nbodies
    Yp, Yb = np.zeros((m, 10 * nb)), np.zeros((m, 10 * nb))
    z = np.zeros((0, 3))
    _sample_kernel(
        robot.tree_int,
        robot.tree_float,
        np.zeros(0, dtype=np.int64),
        np.zeros((0, 36)),
        np.ascontiguousarray(state.q, dtype=float),
        np.ascontiguousarray(state.dq, dtype=float),
        state.packed_base,
        z,
        z,
        Yp,
        Yb,
        np.zeros(m),
        np.zeros((m, 0)),
    )
    return Yp, Yb


def fixed_base_regressor(robot: RobotModel, q: Array, dq: Array) -> tuple[Array, Array]:
    """Y_p and Y_β of a fixed-base robot (eq. 7): p = M q̇ = Y_p π, Cᵀq̇ − g = Y_β π.

    Args:
        robot: fixed-base robot (``floating`` False; body 0 is the mount).
        q, dq: (n,) joint positions and velocities.

    Returns:
        ``(Y_p, Y_β)``, each (n, 10 (n + 1)): the joint rows of :func:`momentum_regressor`
        with the base at rest (the mount's columns are zero). The inverse-dynamics regressor
        is Y(q, q̇, q̈) = d/dt Y_p − Y_β.
    """
    if robot.floating:
        raise ContactResidualsError("fixed_base_regressor needs a fixed-base robot")
    state = RobotState(
        np.asarray(q, dtype=float), np.asarray(dq, dtype=float),
        np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3), np.zeros(3),
    )  # fmt: skip
    Yp, Yb = momentum_regressor(robot, state)
    return Yp[6:], Yb[6:]


def generalized_ft_force(
    robot: RobotModel, state: RobotState, sensors: FTSensors, forces: Array, moments: Array
) -> tuple[Array, Array]:
    """J_ftᵀ w of measured F/T wrenches (n + 6,) and of unit sensor-frame offsets (n + 6, 6k).

    Args:
        robot: the robot.
        state: the state (only q and the base orientation matter).
        sensors: the F/T sensors.
        forces, moments: (k, 3) each, sensor frames, moments about the sensor origins.
    """
    m, nb = robot.n + 6, robot.nbodies
    Qm, Qo = np.zeros(m), np.zeros((m, 6 * sensors.k))
    _sample_kernel(
        robot.tree_int,
        robot.tree_float,
        sensors.bodies,
        sensors.body_X_sensor,
        np.ascontiguousarray(state.q, dtype=float),
        np.ascontiguousarray(state.dq, dtype=float),
        state.packed_base,
        np.ascontiguousarray(forces, dtype=float).reshape(sensors.k, 3),
        np.ascontiguousarray(moments, dtype=float).reshape(sensors.k, 3),
        np.zeros((m, 10 * nb)),
        np.zeros((m, 10 * nb)),
        Qm,
        Qo,
    )
    return Qm, Qo


@dataclass(frozen=True)
class WindowSystem:
    """Stacked window equations of one log: ``[W_π | W_μ | W_off] θ = y`` per window.

    Rows are the n + 6 channels of a floating base (base [moment; force] in F0, then the
    joints) or the n joints of a fixed base (eq. 7 on the fixed base: the mount takes the
    base rows).

    Attributes:
        W_inertia: (nw, m, 10 nb).
        W_friction: (nw, m, 2 n), viscous then Coulomb columns.
        W_offset: (nw, m, 6 k), per sensor [moment xyz, force xyz] offsets, sensor frame.
        y: (nw, m) measured impulses ∫ Sᵀτ + J_ftᵀ w_meas.
        t0, t1: (nw,) window start and end times, s.
        ft_frames: the sensors of the offset columns.
        starts, stops: (nw,) first and last sample of each window.
    """

    W_inertia: Array
    W_friction: Array
    W_offset: Array
    y: Array
    t0: Array
    t1: Array
    ft_frames: tuple[str, ...]
    starts: NDArray[np.int64]
    stops: NDArray[np.int64]
    W_drive: Array | None = None

    @property
    def drive(self) -> Array:
        """(nw, m, 2 n): rotor inertia (armature) then torque-bias columns of the joint rows:
        the rotor momentum I_a,j q̇_j adds q̇_j(t_b) − q̇_j(t_a) times I_a,j to the window's
        momentum change (M + diag(I_a)); a constant bias τ_0,j of the measured torque adds
        (t_b − t_a) τ_0,j to its impulse."""
        if self.W_drive is None:
            nw, m, _ = self.W_inertia.shape
            return np.zeros((nw, m, 2 * (self.W_friction.shape[2] // 2)))
        return self.W_drive


def window_bounds(time: Array, window: float) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Contiguous windows of ≈ ``window`` seconds: (starts, stops) sample indices."""
    T = time.shape[0]
    if T < 3:
        raise ContactResidualsError("a calibration log needs at least 3 samples")
    edges = [0]
    t_next = time[0] + window
    for k in range(1, T):
        if time[k] >= t_next - 1e-12:
            edges.append(k)
            t_next = time[k] + window
    if edges[-1] != T - 1 and len(edges) > 1 and time[T - 1] - time[edges[-1]] < 0.5 * window:
        edges[-1] = T - 1
    elif edges[-1] != T - 1:
        edges.append(T - 1)
    e = np.array(edges, dtype=np.int64)
    return e[:-1].copy(), e[1:].copy()


def _hold(h: str) -> int:
    if h not in ("trapezoid", "previous"):
        raise ContactResidualsError(f"hold must be 'trapezoid' or 'previous', got {h!r}")
    return HOLD_PREVIOUS if h == "previous" else HOLD_TRAPEZOID


def window_system(
    robot: RobotModel,
    time: Array,
    q: Array,
    dq: Array,
    base_quaternion: Array,
    base_angular_velocity: Array,
    base_linear_velocity: Array,
    tau_motor: Array,
    ft_frames: Sequence[str],
    ft_force: Array,
    ft_moment: Array,
    window: float = 0.1,
    torque_hold: str = "trapezoid",
    wrench_hold: str | None = None,
    velocity_scale: float = 0.01,
) -> WindowSystem:
    """The window equations of one log (module docstring), in compiled code.

    On a fixed base (``robot.floating`` False) the base is at rest with world_R_base = I
    whatever the base arguments say (they may be None), and only the n joint rows are
    returned: the fixed-base regressor of eq. 7 (the joint rows of the floating equations
    with v0 = 0, a0 = 0).

    Args:
        robot: floating- or fixed-base robot (nominal parameters are not used: the equations
            are the regressor, linear in any parameters).
        time: (T,) s, strictly increasing.
        q, dq, tau_motor: (T, n), robot joint order.
        base_quaternion: (T, 4) (x, y, z, w) world_R_base.
        base_angular_velocity, base_linear_velocity: (T, 3) in F0.
        ft_frames: the k F/T frames; ft_force, ft_moment: (T, k, 3) sensor frames.
        window: window length, s.
        torque_hold, wrench_hold: "trapezoid" or "previous" (how τ and the wrenches act
            between samples, as for the observers).
        velocity_scale: s of the Coulomb term tanh(q̇ / s), rad/s.

    Returns:
        The :class:`WindowSystem`.
    """
    if not (np.isfinite(window) and window > 0):
        raise ContactResidualsError(f"window must be positive, got {window}")
    if not velocity_scale > 0:
        raise ContactResidualsError("velocity_scale must be positive")

    def c(a: Array) -> Array:
        return np.ascontiguousarray(a, dtype=float)

    time_ = c(time)
    T, n = time_.shape[0], robot.n
    if not robot.floating:  # the mount: at rest, world_R_base = I
        base_quaternion = np.tile([0.0, 0.0, 0.0, 1.0], (T, 1))
        base_angular_velocity = base_linear_velocity = np.zeros((T, 3))
    quat = c(base_quaternion)
    norms = np.linalg.norm(quat, axis=1)
    if np.any(np.abs(norms - 1.0) > 1e-3):
        raise ContactResidualsError("base_quaternion must have unit norm")
    base = np.ascontiguousarray(
        np.concatenate(
            [quat / norms[:, None], c(base_angular_velocity), c(base_linear_velocity)], 1
        )
    )
    sensors = FTSensors.at(robot, list(ft_frames))
    k = sensors.k
    ftf, ftm = c(ft_force), c(ft_moment)
    if ftf.shape != (T, k, 3) or ftm.shape != (T, k, 3):
        raise ContactResidualsError(f"ft_force and ft_moment must have shape ({T}, {k}, 3)")
    for name, a in (("q", q), ("dq", dq), ("tau_motor", tau_motor)):
        if np.shape(a) != (T, n):
            raise ContactResidualsError(f"{name} must have shape ({T}, {n})")
    starts, stops = window_bounds(time_, window)
    nw, m, nb = starts.shape[0], n + 6, robot.nbodies
    Wp = np.zeros((nw, m, 10 * nb))
    Wo = np.zeros((nw, m, 6 * k))
    y = np.zeros((nw, m))
    _window_kernel(
        robot.tree_int,
        robot.tree_float,
        sensors.bodies,
        sensors.body_X_sensor,
        time_,
        c(q),
        c(dq),
        base,
        c(tau_motor),
        ftf,
        ftm,
        starts,
        stops,
        _hold(torque_hold),
        _hold(wrench_hold or torque_hold),
        Wp,
        Wo,
        y,
    )
    Wf = np.zeros((nw, m, 2 * n))
    idx = np.arange(n)
    visc, coul = friction_columns(time_, c(dq), starts, stops, torque_hold, velocity_scale)
    Wf[:, 6 + idx, idx] = visc
    Wf[:, 6 + idx, n + idx] = coul
    dqc = c(dq)
    Wd = np.zeros((nw, m, 2 * n))
    Wd[:, 6 + idx, idx] = dqc[stops] - dqc[starts]
    Wd[:, 6 + idx, n + idx] = (time_[stops] - time_[starts])[:, None]
    rows = slice(0, m) if robot.floating else slice(6, m)
    return WindowSystem(
        Wp[:, rows], Wf[:, rows], Wo[:, rows], y[:, rows], time_[starts], time_[stops],
        tuple(sensors.frames), starts, stops, Wd[:, rows],
    )  # fmt: skip


def friction_columns(
    time: Array,
    dq: Array,
    starts: NDArray[np.int64],
    stops: NDArray[np.int64],
    hold: str,
    velocity_scale: float,
) -> tuple[Array, Array]:
    """Per window and joint: ∫ q̇ dt and ∫ tanh(q̇ / s) dt (nw, n) each, integrated as the
    motor torque is (``hold``: "trapezoid" or "previous")."""
    dt = np.diff(time)[:, None]
    out = []
    for x in (dq, np.tanh(dq / velocity_scale)):
        seg = dt * (x[:-1] if _hold(hold) == HOLD_PREVIOUS else 0.5 * (x[:-1] + x[1:]))
        cum = np.concatenate([np.zeros((1, x.shape[1])), np.cumsum(seg, axis=0)])
        out.append(cum[stops] - cum[starts])
    return out[0], out[1]
