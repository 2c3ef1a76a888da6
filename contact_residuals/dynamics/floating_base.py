"""Floating-base dynamics of the paper: Alg. 1, Alg. 2, eq. 9 and eq. 13.

Everything is expressed in the base frame F0 and in [angular; linear] order. The joint
space model (9) is

    [I0c  F   ] [a0]   [p0c ]   [0    ]        [1      ]
    [0    H_fb] [q̈ ] + [C_fb] = [τ − τμ] + Σ_c [J_fb,cᵀ] 0X*_ref f_c

with ``H_fb = H − Fᵀ I0c⁻¹ F`` and ``C_fb = C_hat − Fᵀ I0c⁻¹ p0c``; the full mass matrix of
the free-floating robot (base velocity v0 in F0) is ``M = [[I0c, F], [Fᵀ, H]]``.

:func:`floating_base_terms` returns the matrices (tests, force estimation, localization);
the residual observers use the O(n) product kernels of :mod:`contact_residuals.dynamics.momentum`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from contact_residuals.dynamics import kernels as K
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.dynamics.spatial import motion_transform, skew
from contact_residuals.dynamics.state import RobotState

__all__ = [
    "GRAVITY",
    "FloatingBaseTerms",
    "floating_base_terms",
    "gravity_in_base",
    "floating_jacobian_transpose",
    "base_wrench_of_point_force",
]

Array = NDArray[np.float64]

GRAVITY = 9.81  # m/s², along −z of the world


def gravity_in_base(base_quaternion: Array) -> Array:
    """Spatial gravity acceleration ⁰a_g = [0; world_R_baseᵀ (0, 0, −g)] in F0 (6,)."""
    return _gravity_in_base(np.asarray(base_quaternion, dtype=float))


@njit(cache=True)
def _gravity_in_base(quat):  # type: ignore[no-untyped-def]
    R = np.empty(9)
    K.quat_to_rot(quat, R)
    a = np.zeros(6)
    a[3] = -GRAVITY * R[6]  # (world_R_baseᵀ e_z) = third row of world_R_base
    a[4] = -GRAVITY * R[7]
    a[5] = -GRAVITY * R[8]
    return a


@njit(cache=True)
def joint_transforms_kernel(ti, tf, q, E, r):  # type: ignore[no-untyped-def]
    """iX_λ(i) = X_J(q_i) X_T(i) for all bodies (Alg. 1/2, lines 3-5), compact (E, r)."""
    for i in range(1, ti.shape[0]):
        K.jcalc(ti, tf, i, q[i - 1], E[i], r[i])


@njit(cache=True)
def motion_matrices_kernel(E, r, Xup):  # type: ignore[no-untyped-def]
    """6×6 iX_λ of compact transforms (for the matrix routines of the virtual model)."""
    for i in range(1, E.shape[0]):
        Xup[i] = motion_transform(E[i].reshape(3, 3), r[i])


@njit(cache=True, fastmath=K.FASTMATH)
def algorithm1_kernel(ti, tf, E, r, dq, v0, a0_vp):  # type: ignore[no-untyped-def]
    """Alg. 1: joint-level bias force Ĉ (n,) and composite bias force p̂0c (6,), in F0.

    Args:
        ti, tf: packed tree; E (nb, 9), r (nb, 3): joint transforms iX_λ (lines 3-5).
        dq: joint velocities (n,); v0: base velocity in F0 (6,).
        a0_vp: −⁰a_g, gravity folded into the base acceleration (line 1).

    The paper's line 10 ``f0 = I0 a0 + v0 ×* I0 v_i`` reads ``v0 ×* I0 v0`` (a slip).
    """
    nb = ti.shape[0]
    w = np.zeros((nb, 18))  # v | a_vp | f per body
    K.store6(w, 0, 0, (v0[0], v0[1], v0[2], v0[3], v0[4], v0[5]))
    K.store6(w, 0, 6, (a0_vp[0], a0_vp[1], a0_vp[2], a0_vp[3], a0_vp[4], a0_vp[5]))
    for i in range(1, nb):  # lines 2-9
        lam = ti[i, 0]
        qd = dq[i - 1]
        vJ = K.joint_motion(tf, i, qd)
        v = K.add6(K.xmotion(E[i], r[i], K.load6(w, lam, 0)), vJ)  # line 6
        a = K.add6(K.xmotion(E[i], r[i], K.load6(w, lam, 6)), K.crm(v, vJ))  # line 7
        I = tf[i, K.OFF_I : K.OFF_I + 36]
        f = K.add6(K.inertia_mul(I, a), K.crf(v, K.inertia_mul(I, v)))  # line 8
        K.store6(w, i, 0, v)
        K.store6(w, i, 6, a)
        K.store6(w, i, 12, f)
    I0 = tf[0, K.OFF_I : K.OFF_I + 36]
    v0t = K.load6(w, 0, 0)
    f0 = K.add6(K.inertia_mul(I0, K.load6(w, 0, 6)), K.crf(v0t, K.inertia_mul(I0, v0t)))  # 10
    K.store6(w, 0, 12, f0)
    C_hat = np.zeros(nb - 1)
    for i in range(nb - 1, 0, -1):  # lines 11-14
        f = K.load6(w, i, 12)
        C_hat[i - 1] = K.dot6(tf[i, 0:6], f)
        lam = ti[i, 0]
        K.store6(w, lam, 12, K.add6(K.load6(w, lam, 12), K.xforce_t(E[i], r[i], f)))
    p0c = np.empty(6)
    for c in range(6):
        p0c[c] = w[0, 12 + c]  # line 15
    return C_hat, p0c


@njit(cache=True, fastmath=K.FASTMATH)
def algorithm2_kernel(ti, tf, E, r, dq):  # type: ignore[no-untyped-def]
    """Alg. 2: H, F, I0c and their time derivatives Ḣ, Ḟ, İ0c (F and I0c in F0).

    Composite inertias are kept as 10 parameters (m, m c, Ī): line 11's ``Xᵀ I^c X`` and line
    12's ``Ẋᵀ I^c X + Xᵀ I^c Ẋ`` (with ``iẊ_λ = −vJ × iX_λ``, line 6) become 3×3 algebra.
    Corrections to the printed pseudo-code (checked against RBDA Table 6.2 and Pinocchio):
    inside the while loop ``H_ij = S_jᵀ F_i`` (not ``S_iᵀ``), and the final line maps F_i
    from the top body j of the chain to F0 with ``jX_0 = jX_λ(j)`` (λ(j) = 0).
    """
    nb = ti.shape[0]
    n = nb - 1
    H = np.zeros((n, n))
    Hd = np.zeros((n, n))
    F = np.zeros((6, n))
    Fd = np.zeros((6, n))
    Ic = np.zeros((nb, 10))
    Icd = np.zeros((nb, 10))
    for i in range(nb):  # lines 7, 9: I^c_i = I_i, İ^c_i = 0
        P = K.inertia_params(tf[i, K.OFF_I : K.OFF_I + 36])
        for c in range(10):
            Ic[i, c] = P[c]
    for i in range(nb - 1, 0, -1):  # line 10
        lam = ti[i, 0]
        qd = dq[i - 1]
        S = tf[i, 0:6]
        w = (S[0] * qd, S[1] * qd, S[2] * qd)  # joint angular velocity (body i)
        vl = K.rot_t(E[i], S[3] * qd, S[4] * qd, S[5] * qd)  # ṙ in λ (prismatic)
        Pi = (Ic[i, 0], Ic[i, 1], Ic[i, 2], Ic[i, 3], Ic[i, 4],
              Ic[i, 5], Ic[i, 6], Ic[i, 7], Ic[i, 8], Ic[i, 9])  # fmt: skip
        Pdi = (Icd[i, 0], Icd[i, 1], Icd[i, 2], Icd[i, 3], Icd[i, 4],
               Icd[i, 5], Icd[i, 6], Icd[i, 7], Icd[i, 8], Icd[i, 9])  # fmt: skip
        up = K.params_transform_t(E[i], r[i], Pi)  # line 11
        upd = K.params_add(
            K.params_transform_t(E[i], r[i], Pdi), K.params_transform_t_rate(E[i], r[i], w, vl, Pi)
        )  # line 12
        for c in range(10):
            Ic[lam, c] += up[c]
            Icd[lam, c] += upd[c]
        Fi = K.params_mul(Pi, S)  # line 14
        Fdi = K.params_mul(Pdi, S)
        H[i - 1, i - 1] = K.dot6(S, Fi)  # line 15
        Hd[i - 1, i - 1] = K.dot6(S, Fdi)
        j = i
        while ti[j, 0] != 0:  # line 17
            qdj = dq[j - 1]
            vJ = K.joint_motion(tf, j, qdj)
            Fdi = K.xforce_t(E[j], r[j], K.add6(Fdi, K.crf(vJ, Fi)))  # line 18: Xᵀ Ḟ + Ẋᵀ F
            Fi = K.xforce_t(E[j], r[j], Fi)
            j = ti[j, 0]  # line 19
            Sj = tf[j, 0:6]
            H[i - 1, j - 1] = K.dot6(Sj, Fi)  # line 20 (S_j, see docstring)
            Hd[i - 1, j - 1] = K.dot6(Sj, Fdi)
            H[j - 1, i - 1] = H[i - 1, j - 1]  # line 21
            Hd[j - 1, i - 1] = Hd[i - 1, j - 1]
        # line 23: j is the chain's top body, jX_0 = jX_λ(j)
        qdj = dq[j - 1]
        vJ = K.joint_motion(tf, j, qdj)
        Fd6 = K.xforce_t(E[j], r[j], K.add6(Fdi, K.crf(vJ, Fi)))
        F6 = K.xforce_t(E[j], r[j], Fi)
        for c in range(6):
            F[c, i - 1] = F6[c]
            Fd[c, i - 1] = Fd6[c]
    I0c = np.zeros((6, 6))
    I0cd = np.zeros((6, 6))
    K.params_matrix(Ic[0], I0c)
    K.params_matrix(Icd[0], I0cd)
    return H, Hd, F, Fd, I0c, I0cd


@njit(cache=True, fastmath=K.FASTMATH)
def _base_kinematics(ti, tf, E, r):  # type: ignore[no-untyped-def]
    """Body poses in F0 and joint axes in F0.

    Returns:
        R0 (nb,3,3): 0_R_i, orientation of body i in F0; p0 (nb,3): origin of body i in F0;
        S0 (6,n): joint motion axes 0X_i S_i in F0 ([angular; linear]), i.e. the columns of
        the base-relative Jacobian J_0 of each body.
    """
    nb = ti.shape[0]
    R0 = np.zeros((nb, 3, 3))
    p0 = np.zeros((nb, 3))
    S0 = np.zeros((6, nb - 1))
    for a in range(3):
        R0[0, a, a] = 1.0
    for i in range(1, nb):
        lam = ti[i, 0]
        Ei = E[i]
        # 0_R_i = 0_R_λ λ_R_i with λ_R_i = E_iᵀ;  0_p_i = 0_p_λ + 0_R_λ r_i
        for a in range(3):
            for b in range(3):
                R0[i, a, b] = (
                    R0[lam, a, 0] * Ei[3 * b]
                    + R0[lam, a, 1] * Ei[3 * b + 1]
                    + R0[lam, a, 2] * Ei[3 * b + 2]
                )
            p0[i, a] = (
                p0[lam, a]
                + R0[lam, a, 0] * r[i, 0]
                + R0[lam, a, 1] * r[i, 1]
                + R0[lam, a, 2] * r[i, 2]
            )
        S = tf[i, 0:6]
        for a in range(3):
            S0[a, i - 1] = R0[i, a, 0] * S[0] + R0[i, a, 1] * S[1] + R0[i, a, 2] * S[2]
        c0, c1, c2 = K.cross(p0[i, 0], p0[i, 1], p0[i, 2], S0[0, i - 1], S0[1, i - 1], S0[2, i - 1])
        cc = (c0, c1, c2)
        for a in range(3):
            S0[3 + a, i - 1] = R0[i, a, 0] * S[3] + R0[i, a, 1] * S[4] + R0[i, a, 2] * S[5] + cc[a]
    return R0, p0, S0


@njit(cache=True, fastmath=K.FASTMATH)
def _floating_projection(H, Hd, F, Fd, I0c, I0cd, C_hat, p0c):  # type: ignore[no-untyped-def]
    """eq. 9 and eq. 13: H_fb, C_fb, Ḣ_fb and G = Fᵀ I0c⁻¹ from the blocks of Alg. 1-2."""
    n = H.shape[0]
    Iinv = np.linalg.inv(I0c)
    G = F.T @ Iinv  # Fᵀ I0c⁻¹ (n, 6)
    Gd = Fd.T @ Iinv  # Ḟᵀ I0c⁻¹
    W = G @ (I0cd @ Iinv)  # Fᵀ I0c⁻¹ İ0c I0c⁻¹
    Gd -= W
    H_fb = H.copy()
    H_fb_dot = Hd.copy()
    for i in range(n):
        for j in range(n):
            a = 0.0
            b = 0.0
            for c in range(6):
                a += G[i, c] * F[c, j]
                b += Gd[i, c] * F[c, j] + G[i, c] * Fd[c, j]
            H_fb[i, j] -= a
            H_fb_dot[i, j] -= b  # Ḣ − Ḟᵀ I⁻¹ F − Fᵀ I⁻¹ Ḟ + Fᵀ I⁻¹ İ I⁻¹ F
    C_fb = C_hat - G @ p0c
    return H_fb, H_fb_dot, C_fb, G


@dataclass(frozen=True)
class FloatingBaseTerms:
    """Terms of the floating-base model (9) at one state; all in F0, [angular; linear].

    Attributes:
        I0c: composite inertia of the whole robot (6, 6).
        F: spatial forces at the base for unit joint accelerations (6, n).
        H: joint-space inertia with F0 fixed (n, n).
        I0c_dot, F_dot, H_dot: time derivatives along the motion (Alg. 2).
        p0c: composite bias force of the whole robot, gravity included (6,).
        C_hat: joint-level bias force, gravity included (n,).
        H_fb: floating inertia matrix H − Fᵀ I0c⁻¹ F (n, n) (eq. 9).
        H_fb_dot: its time derivative (eq. 13) (n, n).
        C_fb: floating bias force Ĉ − Fᵀ I0c⁻¹ p̂0c (n,) (eq. 9).
        body_R: orientation of every body in F0, 0_R_i (n+1, 3, 3).
        body_p: origin of every body in F0 (n+1, 3).
        joint_axes: joint motion axes in F0, 0X_i S_i (6, n).
        ancestors: (n+1, n) mask of the joints that move each body.
        FT_I0c_inv: Fᵀ I0c⁻¹ (n, 6), the base part of J_fbᵀ.
    """

    I0c: Array
    F: Array
    H: Array
    I0c_dot: Array
    F_dot: Array
    H_dot: Array
    p0c: Array
    C_hat: Array
    H_fb: Array
    H_fb_dot: Array
    C_fb: Array
    body_R: Array
    body_p: Array
    joint_axes: Array
    ancestors: NDArray[np.bool_]
    FT_I0c_inv: Array

    @property
    def mass_matrix(self) -> Array:
        """Full mass matrix M = [[I0c, F], [Fᵀ, H]] for ν = [v0; q̇] ((n+6, n+6))."""
        return np.block([[self.I0c, self.F], [self.F.T, self.H]])

    @property
    def mass_matrix_dot(self) -> Array:
        """Ṁ = [[İ0c, Ḟ], [Ḟᵀ, Ḣ]]."""
        return np.block([[self.I0c_dot, self.F_dot], [self.F_dot.T, self.H_dot]])

    @property
    def bias(self) -> Array:
        """[p̂0c; Ĉ]: generalized bias force (Coriolis, centrifugal, gravity) ((n+6,))."""
        return np.concatenate([self.p0c, self.C_hat])

    def point_jacobian_transpose(self, body: int, point_F0: Array) -> Array:
        """J_fbᵀ (n, 3) of a 3-D force (in F0) applied at a point (in F0) of ``body``."""
        return floating_jacobian_transpose(self, body) @ _point_wrench_map(point_F0)

    def wrench_jacobian_transpose(self, body: int) -> Array:
        """J_fbᵀ (n, 6) of a wrench on ``body`` given in F0 about F0's origin."""
        return floating_jacobian_transpose(self, body)


def _point_wrench_map(point: Array) -> Array:
    """6×3 map from a force at ``point`` to the wrench [p × f; f] about the origin."""
    return np.vstack([skew(np.asarray(point, dtype=float)), np.eye(3)])


def base_wrench_of_point_force(point_F0: Array, force_F0: Array) -> Array:
    """Wrench [p × f; f] in F0 about F0's origin of a force f at point p (both in F0)."""
    p = np.asarray(point_F0, dtype=float)
    f = np.asarray(force_F0, dtype=float)
    return np.concatenate([np.cross(p, f), f])


def floating_jacobian_transpose(terms: FloatingBaseTerms, body: int) -> Array:
    """Floating Jacobian transposed J_fbᵀ = J_0ᵀ − Fᵀ I0c⁻¹ for a wrench on ``body`` (eq. 9).

    Args:
        terms: floating-base terms at the current state.
        body: index of the moving body (0 = base).

    Returns:
        (n, 6) matrix mapping a wrench in F0 about F0's origin ([moment; force]) to the
        floating-base joint torques it causes (eq. 10, 12).
    """
    J0T = terms.joint_axes.T * terms.ancestors[body][:, None]
    return J0T - terms.FT_I0c_inv


def floating_base_terms(robot: RobotModel, state: RobotState) -> FloatingBaseTerms:
    """Alg. 1 + Alg. 2 + eq. 9 + eq. 13 at one state.

    A fixed-base robot is the limit of an infinitely heavy base (the mount absorbs every
    wrench on F0): v0 = 0 (the state's base velocity is ignored), ``Fᵀ I0c⁻¹ = 0``, so
    ``H_fb = H`` = M, ``C_fb = Ĉ`` = C q̇ + g and ``J_fb = J_0``, the fixed-base Jacobian
    (eq. 7, 15); the base orientation is the mount's (world_R_base).

    Args:
        robot: robot model (floating or fixed base).
        state: joint positions/velocities, base orientation and base velocity (in F0).

    Returns:
        All the terms of model (9) as matrices in F0, [angular; linear].
    """
    state.check_robot(robot.n)
    ti, tf = robot.tree_int, robot.tree_float
    nb = robot.n + 1
    E = np.zeros((nb, 9))
    r = np.zeros((nb, 3))
    joint_transforms_kernel(ti, tf, state.q, E, r)
    a0_vp = -gravity_in_base(state.base_quaternion)
    v0 = state.v0 if robot.floating else np.zeros(6)
    C_hat, p0c = algorithm1_kernel(ti, tf, E, r, state.dq, v0, a0_vp)
    H, Hd, F, Fd, I0c, I0cd = algorithm2_kernel(ti, tf, E, r, state.dq)
    if robot.floating:
        H_fb, H_fb_dot, C_fb, G = _floating_projection(H, Hd, F, Fd, I0c, I0cd, C_hat, p0c)
    else:  # the mount: an infinite base inertia
        H_fb, H_fb_dot, C_fb, G = H.copy(), Hd.copy(), C_hat.copy(), np.zeros((robot.n, 6))
    R0, p0, S0 = _base_kinematics(ti, tf, E, r)
    return FloatingBaseTerms(
        I0c=I0c,
        F=F,
        H=H,
        I0c_dot=I0cd,
        F_dot=Fd,
        H_dot=Hd,
        p0c=p0c,
        C_hat=C_hat,
        H_fb=H_fb,
        H_fb_dot=H_fb_dot,
        C_fb=C_fb,
        body_R=R0,
        body_p=p0,
        joint_axes=S0,
        ancestors=robot.ancestors,
        FT_I0c_inv=G,
    )
