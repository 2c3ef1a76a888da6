"""The virtual-joint floating-base model (8) of §II-C, and fixed-base dynamics.

Six massless virtual bodies connect the world to the base: three prismatic joints along
world x, y, z, then three revolute joints about z (yaw ψ), y (pitch θ), x (roll φ), so that
``world_R_base = Rz(ψ) Ry(θ) Rx(φ)``. The model has ``n + 6`` coordinates
``q_v = [x, y, z, ψ, θ, φ, q]`` and is a fixed-base tree, so the classical machinery applies:
``H_v`` (CRBA, Alg. 2's H part), ``g_v`` (Alg. 1 with zero velocity) and ``C_v`` built column
by column with ``n + 6`` calls of a modified Newton-Euler routine (the paper's O(n²) route,
De Luca & Ferrajoli 2009), whose C satisfies ``Ḣ_v = C_v + C_vᵀ`` (Christoffel form).

The same functions work on a fixed-base robot (``RobotModel.from_urdf(..., floating=False)``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numba import njit
from numpy.typing import NDArray

from contact_residuals.dynamics import kernels as K
from contact_residuals.dynamics.floating_base import (
    GRAVITY,
    algorithm1_kernel,
    algorithm2_kernel,
    joint_transforms_kernel,
    motion_matrices_kernel,
)
from contact_residuals.dynamics.model import JOINT_PRISMATIC, JOINT_REVOLUTE, RobotModel
from contact_residuals.dynamics.spatial import quaternion_to_rotation
from contact_residuals.dynamics.state import RobotState
from contact_residuals.errors import ContactResidualsError

__all__ = [
    "VirtualJointModel",
    "virtual_joint_model",
    "virtual_coordinates",
    "FixedBaseTerms",
    "fixed_base_terms",
    "coriolis_matrix",
    "modified_newton_euler",
    "wrench_generalized_force",
    "classical_terms_kernel",
    "CLASSICAL_WORK_COLUMNS",
    "classical_work_shape",
]

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class VirtualJointModel:
    """Packed fixed-base tree of model (8): 6 virtual joints, then the robot's joints.

    Attributes:
        robot: the floating-base robot it was built from.
        tree_int, tree_float: packed arrays (same layout as RobotModel's), n + 7 bodies;
            body 0 is the world, bodies 1-6 the virtual joints, body 6 carries the base.
    """

    robot: RobotModel
    tree_int: NDArray[np.int64]
    tree_float: Array

    @property
    def nv(self) -> int:
        return self.robot.n + 6


def _extended_tree(robot: RobotModel) -> tuple[NDArray[np.int64], Array]:
    n = robot.n
    nb = n + 7
    ti = np.zeros((nb, 2), dtype=np.int64)
    tf = np.zeros((nb, 54))
    eye9 = np.eye(3).reshape(9)
    ti[0] = (-1, 0)
    axes = np.eye(3)
    for k in range(6):
        b = k + 1
        ti[b, 0] = k
        tf[b, K.OFF_ET : K.OFF_ET + 9] = eye9
        if k < 3:  # prismatic along world x, y, z
            ti[b, 1] = JOINT_PRISMATIC
            tf[b, 3:6] = axes[k]
        else:  # revolute about z, y, x
            ti[b, 1] = JOINT_REVOLUTE
            tf[b, 0:3] = axes[5 - k]
    # body 6 is the last virtual body and carries the base's inertia
    tf[6, K.OFF_I : K.OFF_I + 36] = robot.inertia[0].reshape(36)
    src_ti, src_tf = robot.tree_int, robot.tree_float
    for i in range(1, n + 1):
        b = i + 6
        ti[b, 0] = src_ti[i, 0] + 6
        ti[b, 1] = src_ti[i, 1]
        tf[b] = src_tf[i]
    return ti, tf


@lru_cache(maxsize=16)
def _cached_virtual(robot: RobotModel) -> VirtualJointModel:
    ti, tf = _extended_tree(robot)
    return VirtualJointModel(robot, ti, tf)


def virtual_joint_model(robot: RobotModel) -> VirtualJointModel:
    """Model (8) of a floating-base robot (cached per robot)."""
    if not robot.floating:
        raise ContactResidualsError(f"robot {robot.name!r} is fixed-base; it has no virtual joints")
    return _cached_virtual(robot)


def virtual_coordinates(state: RobotState) -> tuple[Array, Array]:
    """``(q_v, q̇_v)`` of model (8) from a floating-base state.

    ``q_v = [x, y, z, ψ, θ, φ, q]`` with ZYX Euler angles of world_R_base, and
    ``q̇_v = [ẋ, ẏ, ż, ψ̇, θ̇, φ̇, q̇]`` where the translation rates are the world velocity of
    F0's origin and the Euler rates reproduce ω0.
    """
    R = quaternion_to_rotation(state.base_quaternion)
    theta = float(np.arcsin(np.clip(-R[2, 0], -1.0, 1.0)))
    psi = float(np.arctan2(R[1, 0], R[0, 0]))
    phi = float(np.arctan2(R[2, 1], R[2, 2]))
    pos = state.base_position if state.base_position is not None else np.zeros(3)
    qv = np.concatenate([pos, [psi, theta, phi], state.q])
    # ω0 (base frame) = Rxᵀ Ryᵀ e_z ψ̇ + Rxᵀ e_y θ̇ + e_x φ̇
    cph, sph, cth, sth = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)
    Tm = np.array(
        [
            [-sth, 0.0, 1.0],
            [cth * sph, cph, 0.0],
            [cth * cph, -sph, 0.0],
        ]
    )
    rates = np.linalg.solve(Tm, state.base_angular_velocity)
    dqv = np.concatenate([R @ state.base_linear_velocity, rates, state.dq])
    return qv, dqv


@njit(cache=True)
def _wrench_generalized_force(ti, tf, Xup, body, wrench_body):  # type: ignore[no-untyped-def]
    """Jᵀ w of a wrench on ``body`` given in the body's frame ([moment; force])."""
    nb = ti.shape[0]
    out = np.zeros(nb - 1)
    f = wrench_body.copy()
    i = body
    while i > 0:
        S = tf[i, K.OFF_S : K.OFF_S + 6]
        out[i - 1] = S @ f
        f = Xup[i].T @ f
        i = ti[i, 0]
    return out


@dataclass(frozen=True)
class FixedBaseTerms:
    """Terms of a fixed-base model (4) or the virtual-joint model (8).

    Attributes:
        H: inertia matrix (nv, nv).
        H_dot: its time derivative along q̇ (nv, nv).
        C: Christoffel-form Coriolis matrix, Ḣ = C + Cᵀ (nv, nv).
        g: gravity torques (nv,).
        q, dq: the model's coordinates and velocities (nv,).
        Xup: joint transforms (nv + 1, 6, 6), for Jacobian products.
        tree_int, tree_float: the packed tree the terms belong to.
    """

    H: Array
    H_dot: Array
    C: Array
    g: Array
    q: Array
    dq: Array
    Xup: Array
    tree_int: NDArray[np.int64]
    tree_float: Array


def fixed_base_terms(
    tree: VirtualJointModel | RobotModel,
    state: RobotState,
    gravity_world: Array | None = None,
) -> FixedBaseTerms:
    """H, Ḣ, C (n NE calls), g of model (8) (virtual joints) or of a fixed-base robot.

    Args:
        tree: :func:`virtual_joint_model` of a floating robot, or a fixed-base RobotModel.
        state: the robot state (for a fixed-base robot only q and dq are used).
        gravity_world: spatial gravity acceleration in the root frame (6,); default
            [0, 0, 0, 0, 0, −9.81] (the root frame is the world for both models).
    """
    if isinstance(tree, RobotModel):
        if tree.floating:
            raise ContactResidualsError(
                f"robot {tree.name!r} is floating; use virtual_joint_model(robot)"
            )
        ti, tf = tree.tree_int, tree.tree_float
        q, dq = state.q, state.dq
    else:
        ti, tf = tree.tree_int, tree.tree_float
        q, dq = virtual_coordinates(state)
    nb = ti.shape[0]
    Xup = np.zeros((nb, 6, 6))
    E = np.zeros((nb, 9))
    r = np.zeros((nb, 3))
    joint_transforms_kernel(ti, tf, q, E, r)
    motion_matrices_kernel(E, r, Xup)
    ag = np.zeros(6)
    if gravity_world is None:
        ag[5] = -GRAVITY
    else:
        ag = np.asarray(gravity_world, dtype=float)
    H, Hd, _, _, _, _ = algorithm2_kernel(ti, tf, E, r, dq)
    g, _ = algorithm1_kernel(ti, tf, E, r, np.zeros(nb - 1), np.zeros(6), -ag)
    C = coriolis_matrix(ti, tf, q, dq)
    return FixedBaseTerms(H=H, H_dot=Hd, C=C, g=g, q=q, dq=dq, Xup=Xup, tree_int=ti, tree_float=tf)


def wrench_generalized_force(terms: FixedBaseTerms, body: int, wrench_body: Array) -> Array:
    """``Jᵀ w`` (nv,) in the fixed-base / virtual model for a wrench on tree body ``body``.

    Args:
        terms: from :func:`fixed_base_terms`.
        body: body index in the model's own tree (virtual model: robot body + 6).
        wrench_body: [moment; force] in that body's frame, moment about its origin.
    """
    return _wrench_generalized_force(
        terms.tree_int, terms.tree_float, terms.Xup, body, np.asarray(wrench_body, dtype=float)
    )


# work columns of the compact fixed-base kernels
_CE, _CR, _CV, _CU, _CA, _CF, _CIV = 0, 9, 12, 18, 24, 30, 36
CLASSICAL_WORK_COLUMNS = 42


@njit(cache=True, fastmath=K.FASTMATH)
def _velocity_pass(ti, tf, qv, dqv, work):  # type: ignore[no-untyped-def]
    """Joint transforms, body velocities v_i and momenta I_i v_i of a fixed-base tree."""
    K.store6(work, 0, _CV, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    for i in range(1, ti.shape[0]):
        K.jcalc(ti, tf, i, qv[i - 1], work[i, _CE : _CE + 9], work[i, _CR : _CR + 3])
        lam = ti[i, 0]
        qd = dqv[i - 1]
        vJ = K.joint_motion(tf, i, qd)
        vi = K.add6(
            K.xmotion(work[i, _CE : _CE + 9], work[i, _CR : _CR + 3], K.load6(work, lam, _CV)), vJ
        )
        K.store6(work, i, _CV, vi)
        K.store6(work, i, _CIV, K.inertia_mul(tf[i, K.OFF_I : K.OFF_I + 36], vi))


@njit(cache=True, fastmath=K.FASTMATH)
def modified_newton_euler(ti, tf, work, x, out):  # type: ignore[no-untyped-def]
    """``C(q, q̇) x`` of a fixed-base tree by a modified Newton-Euler pass (no gravity).

    De Luca & Ferrajoli's modified NE in spatial form: with v_i the velocity from q̇ and
    u_i the velocity from x,
    ``a_i = iX_λ a_λ + v_i × S_i x_i`` (the J̇ x term) and
    ``f_i = I_i a_i + ½ [v_i ×* I_i u_i + u_i ×* I_i v_i − I_i (v_i × u_i)]``,
    then ``(C x)_i = S_iᵀ f_i^c``. For x = q̇ this is the usual bias force; the C it defines
    satisfies Ḣ = C + Cᵀ and is the Christoffel form (tested by finite differences).

    Args:
        ti, tf: packed fixed-base tree (body 0 is fixed).
        work: (nb, CLASSICAL_WORK_COLUMNS) after :func:`_velocity_pass` at (q, q̇).
        x: (nb − 1,) the vector to multiply; out: (nb − 1,) C x.
    """
    nb = ti.shape[0]
    zero6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    K.store6(work, 0, _CU, zero6)
    K.store6(work, 0, _CA, zero6)
    for i in range(1, nb):
        lam = ti[i, 0]
        E = work[i, _CE : _CE + 9]
        r = work[i, _CR : _CR + 3]
        xi = x[i - 1]
        Sx = K.joint_motion(tf, i, xi)
        vi = K.load6(work, i, _CV)
        ui = K.add6(K.xmotion(E, r, K.load6(work, lam, _CU)), Sx)
        ai = K.add6(K.xmotion(E, r, K.load6(work, lam, _CA)), K.crm(vi, Sx))
        K.store6(work, i, _CU, ui)
        K.store6(work, i, _CA, ai)
        I = tf[i, K.OFF_I : K.OFF_I + 36]
        t1 = K.crf(vi, K.inertia_mul(I, ui))
        t2 = K.crf(ui, K.load6(work, i, _CIV))
        t3 = K.inertia_mul(I, K.crm(vi, ui))
        half = K.scale6(K.add6(K.add6(t1, t2), K.scale6(t3, -1.0)), 0.5)
        K.store6(work, i, _CF, K.add6(K.inertia_mul(I, ai), half))
    for i in range(nb - 1, 0, -1):
        lam = ti[i, 0]
        fi = K.load6(work, i, _CF)
        out[i - 1] = K.dot6(tf[i, 0:6], fi)
        if lam > 0:
            up = K.xforce_t(work[i, _CE : _CE + 9], work[i, _CR : _CR + 3], fi)
            K.store6(work, lam, _CF, K.add6(K.load6(work, lam, _CF), up))


@njit(cache=True)
def coriolis_matrix(ti, tf, qv, dqv):  # type: ignore[no-untyped-def]
    """C(q, q̇) column by column: nv calls of :func:`modified_newton_euler` (O(n²))."""
    nv = ti.shape[0] - 1
    work = np.zeros((nv + 1, CLASSICAL_WORK_COLUMNS))
    _velocity_pass(ti, tf, qv, dqv, work)
    C = np.zeros((nv, nv))
    e = np.zeros(nv)
    col = np.zeros(nv)
    for j in range(nv):
        e[j] = 1.0
        modified_newton_euler(ti, tf, work, e, col)
        C[:, j] = col
        e[j] = 0.0
    return C


@njit(cache=True, fastmath=K.FASTMATH)
def classical_terms_kernel(ti, tf, qv, dqv, ag_lin, work, out):  # type: ignore[no-untyped-def]
    """``H q̇``, ``Cᵀ q̇`` and ``g`` of a fixed-base tree, allocation-free (eq. 7's integrand).

    ``C`` is built the paper's way, one column per call of the modified Newton-Euler
    routine (:func:`modified_newton_euler`): O(n²).

    Args:
        ti, tf: packed fixed-base tree (model (8) or a fixed-base robot), nv + 1 bodies.
        qv, dqv: coordinates and velocities (nv,).
        ag_lin: gravity acceleration in the root frame (3,), e.g. (0, 0, −9.81).
        work: scratch (nv + 2, max(CLASSICAL_WORK_COLUMNS, 2 nv)).
        out: (3 nv,) result ``[H q̇ | Cᵀ q̇ | g]``.
    """
    nb = ti.shape[0]
    nv = nb - 1
    if work.shape[0] < nb + 1 or work.shape[1] < max(CLASSICAL_WORK_COLUMNS, 2 * nv):
        raise ValueError("classical_terms_kernel: work too small")
    _velocity_pass(ti, tf, qv, dqv, work)
    # momentum H q̇ and gravity g (a_0 = −a_g)
    K.store6(work, 0, _CA, (0.0, 0.0, 0.0, -ag_lin[0], -ag_lin[1], -ag_lin[2]))
    for i in range(1, nb):
        lam = ti[i, 0]
        ai = K.xmotion(work[i, _CE : _CE + 9], work[i, _CR : _CR + 3], K.load6(work, lam, _CA))
        K.store6(work, i, _CA, ai)
        K.store6(work, i, _CF, K.inertia_mul(tf[i, K.OFF_I : K.OFF_I + 36], ai))
        K.store6(work, i, _CU, K.load6(work, i, _CIV))
    for i in range(nb - 1, 0, -1):
        lam = ti[i, 0]
        E = work[i, _CE : _CE + 9]
        r = work[i, _CR : _CR + 3]
        S = tf[i, 0:6]
        h = K.load6(work, i, _CU)
        fg = K.load6(work, i, _CF)
        out[i - 1] = K.dot6(S, h)
        out[2 * nv + i - 1] = K.dot6(S, fg)
        if lam > 0:
            K.store6(work, lam, _CU, K.add6(K.load6(work, lam, _CU), K.xforce_t(E, r, h)))
            K.store6(work, lam, _CF, K.add6(K.load6(work, lam, _CF), K.xforce_t(E, r, fg)))
    # Cᵀ q̇: column j of C from one modified Newton-Euler call with x = e_j
    e = work[nb, :nv]
    col = work[nb, nv : 2 * nv]
    for j in range(nv):
        e[:] = 0.0
        e[j] = 1.0
        modified_newton_euler(ti, tf, work, e, col)
        acc = 0.0
        for i in range(nv):
            acc += dqv[i] * col[i]
        out[nv + j] = acc


def classical_work_shape(nv: int) -> tuple[int, int]:
    """Scratch shape of :func:`classical_terms_kernel`."""
    return (nv + 2, max(CLASSICAL_WORK_COLUMNS, 2 * nv))


@njit(cache=True)
def virtual_coordinates_kernel(quat, pos, w0, vl0, q, dq, qv, dqv):  # type: ignore[no-untyped-def]
    """Allocation-free :func:`virtual_coordinates` (writes qv, dqv (n + 6,))."""
    R = np.empty(9)
    K.quat_to_rot(quat, R)
    s = -R[6]
    s = 1.0 if s > 1.0 else (-1.0 if s < -1.0 else s)
    theta = np.arcsin(s)
    psi = np.arctan2(R[3], R[0])
    phi = np.arctan2(R[7], R[8])
    qv[0], qv[1], qv[2] = pos[0], pos[1], pos[2]
    qv[3], qv[4], qv[5] = psi, theta, phi
    cph, sph, cth, sth = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)
    # ω0 = T [ψ̇, θ̇, φ̇] with T = [[-sθ, 0, 1], [cθ sφ, cφ, 0], [cθ cφ, -sφ, 0]]
    psid = (sph * w0[1] + cph * w0[2]) / cth
    thetad = cph * w0[1] - sph * w0[2]
    phid = w0[0] + sth * psid
    vw = K.rot(R, vl0[0], vl0[1], vl0[2])
    dqv[0], dqv[1], dqv[2] = vw[0], vw[1], vw[2]
    dqv[3], dqv[4], dqv[5] = psid, thetad, phid
    for j in range(q.shape[0]):
        qv[6 + j] = q[j]
        dqv[6 + j] = dq[j]


@njit(cache=True)
def add_path_wrench(ti, tf, work, body, wrench, out):  # type: ignore[no-untyped-def]
    """out += Jᵀ w for a wrench [moment; force] on ``body`` in its frame (classical work)."""
    f = (wrench[0], wrench[1], wrench[2], wrench[3], wrench[4], wrench[5])
    i = body
    while i > 0:
        out[i - 1] += K.dot6(tf[i, 0:6], f)
        f = K.xforce_t(work[i, _CE : _CE + 9], work[i, _CR : _CR + 3], f)
        i = ti[i, 0]
