"""Floating-base dynamics of the paper: Alg. 1, Alg. 2, eq. 9 and eq. 13.

Everything is expressed in the base frame F0 and in [angular; linear] order. The joint
space model (9) is

    [I0c  F   ] [a0]   [p0c ]   [0    ]        [1      ]
    [0    H_fb] [q̈ ] + [C_fb] = [τ − τμ] + Σ_c [J_fb,cᵀ] 0X*_ref f_c

with ``H_fb = H − Fᵀ I0c⁻¹ F`` and ``C_fb = C_hat − Fᵀ I0c⁻¹ p0c``; the full mass matrix of
the free-floating robot (base velocity v0 in F0) is ``M = [[I0c, F], [Fᵀ, H]]``.

:func:`floating_base_terms` returns the matrices (tests, force estimation, localization);
the residual observers use the O(n) product kernels of :mod:`contact_residuals.momentum`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from . import _kernels as K
from .errors import ContactResidualsError
from .model import RobotModel
from .spatial import crf, crm, motion_transform, quaternion_to_rotation, skew
from .state import RobotState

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
    R = quaternion_to_rotation(np.asarray(base_quaternion, dtype=float))
    a = np.zeros(6)
    a[3:] = R.T @ np.array([0.0, 0.0, -GRAVITY])
    return a


@njit(cache=True)
def _joint_transforms(ti, tf, q, Xup, E, r):  # type: ignore[no-untyped-def]
    """iX_λ(i) for all bodies (Alg. 1/2, line 3-5): 6×6 into Xup, compact (E, r)."""
    nb = ti.shape[0]
    for i in range(1, nb):
        K.jcalc(ti, tf, i, q[i - 1], E[i], r[i])
        Xup[i] = motion_transform(E[i].reshape(3, 3), r[i])


@njit(cache=True)
def _algorithm1(ti, tf, Xup, dq, v0, a0_vp):  # type: ignore[no-untyped-def]
    """Alg. 1: joint-level bias force Ĉ (n,) and composite bias force p̂0c (6,), in F0.

    ``a0_vp = −⁰a_g`` folds gravity into the base acceleration. The paper's line
    ``f0 = I0 a0 + v0 ×* I0 v_i`` reads ``v0 ×* I0 v0`` (a slip in the paper).
    """
    nb = ti.shape[0]
    n = nb - 1
    v = np.zeros((nb, 6))
    a = np.zeros((nb, 6))
    f = np.zeros((nb, 6))
    v[0] = v0
    a[0] = a0_vp
    for i in range(1, nb):  # lines 2-9
        lam = ti[i, 0]
        S = tf[i, K.OFF_S : K.OFF_S + 6]
        vJ = S * dq[i - 1]
        v[i] = Xup[i] @ v[lam] + vJ
        a[i] = Xup[i] @ a[lam] + crm(v[i]) @ vJ
        I = tf[i, K.OFF_I : K.OFF_I + 36].reshape(6, 6)
        f[i] = I @ a[i] + crf(v[i]) @ (I @ v[i])
    I0 = tf[0, K.OFF_I : K.OFF_I + 36].reshape(6, 6)
    f[0] = I0 @ a[0] + crf(v[0]) @ (I0 @ v[0])  # line 10
    C_hat = np.zeros(n)
    for i in range(nb - 1, 0, -1):  # lines 11-14
        S = tf[i, K.OFF_S : K.OFF_S + 6]
        C_hat[i - 1] = S @ f[i]
        lam = ti[i, 0]
        f[lam] = f[lam] + Xup[i].T @ f[i]
    return C_hat, f[0].copy()  # line 15: p̂0c = f0


@njit(cache=True)
def _algorithm2(ti, tf, Xup, dq):  # type: ignore[no-untyped-def]
    """Alg. 2: H, F, I0c and their time derivatives Ḣ, Ḟ, İ0c (F and I0c in F0).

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
    Xd = np.zeros((nb, 6, 6))
    Ic = np.zeros((nb, 6, 6))
    Icd = np.zeros((nb, 6, 6))
    for i in range(1, nb):  # lines 2-8
        S = tf[i, K.OFF_S : K.OFF_S + 6]
        vJ = S * dq[i - 1]
        Xd[i] = -crm(vJ) @ Xup[i]  # line 6: iẊ_λ = −vJ × iX_λ
        Ic[i] = tf[i, K.OFF_I : K.OFF_I + 36].reshape(6, 6)
    Ic[0] = tf[0, K.OFF_I : K.OFF_I + 36].reshape(6, 6)  # line 9
    for i in range(nb - 1, 0, -1):  # line 10
        lam = ti[i, 0]
        X = Xup[i]
        Ic[lam] = Ic[lam] + X.T @ Ic[i] @ X  # line 11
        Icd[lam] = Icd[lam] + X.T @ Icd[i] @ X + Xd[i].T @ Ic[i] @ X + X.T @ Ic[i] @ Xd[i]
        S = tf[i, K.OFF_S : K.OFF_S + 6].copy()
        Fi = Ic[i] @ S  # line 14
        Fdi = Icd[i] @ S
        H[i - 1, i - 1] = S @ Fi  # line 15
        Hd[i - 1, i - 1] = S @ Fdi
        j = i
        while ti[j, 0] != 0:  # line 17
            Fdi = Xup[j].T @ Fdi + Xd[j].T @ Fi  # line 18
            Fi = Xup[j].T @ Fi
            j = ti[j, 0]  # line 19
            Sj = tf[j, K.OFF_S : K.OFF_S + 6].copy()
            H[i - 1, j - 1] = Sj @ Fi  # line 20 (S_j, see docstring)
            Hd[i - 1, j - 1] = Sj @ Fdi
            H[j - 1, i - 1] = H[i - 1, j - 1]  # line 21
            Hd[j - 1, i - 1] = Hd[i - 1, j - 1]
        # line 23: j is now the chain's top body, jX_0 = jX_λ(j)
        F[:, i - 1] = Xup[j].T @ Fi
        Fd[:, i - 1] = Xup[j].T @ Fdi + Xd[j].T @ Fi
    return H, Hd, F, Fd, Ic[0].copy(), Icd[0].copy()


@njit(cache=True)
def _base_kinematics(ti, tf, Xup, E, r):  # type: ignore[no-untyped-def]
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
    R0[0] = np.eye(3)
    for i in range(1, nb):
        lam = ti[i, 0]
        lam_R_i = E[i].reshape(3, 3).T
        R0[i] = R0[lam] @ lam_R_i
        p0[i] = p0[lam] + R0[lam] @ r[i]
        S = tf[i, K.OFF_S : K.OFF_S + 6]
        w = R0[i] @ S[:3]
        vl = R0[i] @ S[3:] + np.cross(p0[i], w)
        S0[:3, i - 1] = w
        S0[3:, i - 1] = vl
    return R0, p0, S0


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
    return J0T - terms.F.T @ np.linalg.inv(terms.I0c)


def floating_base_terms(robot: RobotModel, state: RobotState) -> FloatingBaseTerms:
    """Alg. 1 + Alg. 2 + eq. 9 + eq. 13 at one state.

    Args:
        robot: floating-base robot model.
        state: joint positions/velocities, base orientation and base velocity (in F0).

    Returns:
        All the terms of model (9) as matrices in F0, [angular; linear].
    """
    if not robot.floating:
        raise ContactResidualsError(f"robot {robot.name!r} is fixed-base; floating base required")
    state.check_robot(robot.n)
    ti, tf = robot.tree_int, robot.tree_float
    nb = robot.n + 1
    Xup = np.zeros((nb, 6, 6))
    E = np.zeros((nb, 9))
    r = np.zeros((nb, 3))
    _joint_transforms(ti, tf, state.q, Xup, E, r)
    a0_vp = -gravity_in_base(state.base_quaternion)
    C_hat, p0c = _algorithm1(ti, tf, Xup, state.dq, state.v0, a0_vp)
    H, Hd, F, Fd, I0c, I0cd = _algorithm2(ti, tf, Xup, state.dq)
    I0c_inv = np.linalg.inv(I0c)
    G = F.T @ I0c_inv  # Fᵀ I0c⁻¹ (n, 6)
    H_fb = H - G @ F
    C_fb = C_hat - G @ p0c
    # eq. 13
    H_fb_dot = Hd - Fd.T @ I0c_inv @ F - G @ Fd + G @ I0cd @ I0c_inv @ F
    R0, p0, S0 = _base_kinematics(ti, tf, Xup, E, r)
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
    )
