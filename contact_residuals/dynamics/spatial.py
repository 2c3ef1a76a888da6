"""Spatial vector algebra (paper §II-A, eq. 1-3; Featherstone, RBDA ch. 2).

All 6-vectors are in Featherstone's order **[angular; linear]**: a motion vector is
``[ω; v]``, a force vector ``[n; f]``. Pinocchio uses [linear; angular]; the only
conversions between the two orders in the project are :func:`from_pinocchio_order` and
:func:`to_pinocchio_order` (and their matrix versions) in this module.

A Plücker transform ``B_X_A`` is stored compactly as ``(E, r)`` where ``E`` is the rotation
taking A-coordinates to B-coordinates (``E = A_R_Bᵀ``) and ``r`` is the position of B's
origin expressed in A (RBDA eq. 2.24). Its 6×6 form is ``[[E, 0], [-E r×, E]]``.

The functions are numba-compiled so that the dynamics kernels can call them; they also
work from plain Python on numpy arrays.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

__all__ = [
    "skew",
    "crm",
    "crf",
    "motion_transform",
    "force_transform",
    "transform_from_pose",
    "apply_motion",
    "apply_force_transpose",
    "spatial_inertia",
    "transform_inertia",
    "from_pinocchio_order",
    "to_pinocchio_order",
    "matrix_from_pinocchio_order",
    "rotation_about_axis",
    "quaternion_to_rotation",
    "rotation_to_quaternion",
]

Array = NDArray[np.float64]


@njit(cache=True)
def skew(p: Array) -> Array:
    """3×3 cross-product matrix ``p×`` of a 3-vector."""
    S = np.zeros((3, 3))
    S[0, 1] = -p[2]
    S[0, 2] = p[1]
    S[1, 0] = p[2]
    S[1, 2] = -p[0]
    S[2, 0] = -p[1]
    S[2, 1] = p[0]
    return S


@njit(cache=True)
def crm(v: Array) -> Array:
    """Motion cross-product matrix ``v×`` (RBDA eq. 2.31), v = [ω; v_lin]."""
    X = np.zeros((6, 6))
    W = skew(v[:3])
    X[:3, :3] = W
    X[3:, 3:] = W
    X[3:, :3] = skew(v[3:])
    return X


@njit(cache=True)
def crf(v: Array) -> Array:
    """Force cross-product matrix ``v×* = -(v×)ᵀ`` (RBDA eq. 2.32)."""
    return -crm(v).T


@njit(cache=True)
def motion_transform(E: Array, r: Array) -> Array:
    """6×6 ``B_X_A`` from E (A→B rotation) and r (B's origin in A), eq. 2."""
    X = np.zeros((6, 6))
    X[:3, :3] = E
    X[3:, 3:] = E
    X[3:, :3] = -E @ skew(r)
    return X


@njit(cache=True)
def force_transform(E: Array, r: Array) -> Array:
    """6×6 ``B_X_A^* = B_X_A^{-T}`` (eq. 1), for force vectors."""
    X = np.zeros((6, 6))
    X[:3, :3] = E
    X[3:, 3:] = E
    X[:3, 3:] = -E @ skew(r)
    return X


@njit(cache=True)
def transform_from_pose(A_R_B: Array, A_p_B: Array) -> tuple[Array, Array]:
    """(E, r) of ``B_X_A`` from the pose of frame B in frame A (rotation, origin)."""
    return A_R_B.T.copy(), A_p_B.copy()


@njit(cache=True)
def apply_motion(E: Array, r: Array, v: Array) -> Array:
    """``B_X_A v`` for a motion vector given in A, without forming the 6×6 matrix."""
    w = v[:3]
    out = np.empty(6)
    out[:3] = E @ w
    out[3:] = E @ (v[3:] - np.cross(r, w))
    return out


@njit(cache=True)
def apply_force_transpose(E: Array, r: Array, f: Array) -> Array:
    """``B_X_Aᵀ f``: a force given in B expressed in A (RBDA eq. 2.26 transposed)."""
    n_A = E.T @ f[:3]
    f_A = E.T @ f[3:]
    out = np.empty(6)
    out[:3] = n_A + np.cross(r, f_A)
    out[3:] = f_A
    return out


@njit(cache=True)
def spatial_inertia(mass: float, com: Array, inertia_com: Array) -> Array:
    """6×6 spatial inertia at the body origin (RBDA eq. 2.63), [angular; linear].

    Args:
        mass: body mass (kg).
        com: centre of mass in the body frame (3,).
        inertia_com: rotational inertia about the centre of mass, body axes (3, 3).
    """
    C = skew(com)
    I = np.zeros((6, 6))
    I[:3, :3] = inertia_com + mass * C @ C.T
    I[:3, 3:] = mass * C
    I[3:, :3] = mass * C.T
    for k in range(3):
        I[3 + k, 3 + k] = mass
    return I


@njit(cache=True)
def transform_inertia(X_B_A: Array, I_A: Array) -> Array:
    """Spatial inertia expressed in B: ``B_I = B_X_A^* A_I A_X_B`` (eq. 3).

    ``X_B_A`` is the 6×6 motion transform ``B_X_A``; ``A_X_B = B_X_A^{-1}`` and
    ``B_X_A^* = B_X_A^{-T}``, so ``B_I = X^{-T} I X^{-1}``.
    """
    Xinv = np.linalg.inv(X_B_A)
    return Xinv.T @ I_A @ Xinv


@njit(cache=True)
def rotation_about_axis(axis: Array, angle: float) -> Array:
    """Rotation matrix of ``angle`` about the unit ``axis`` (Rodrigues)."""
    K = skew(axis)
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


@njit(cache=True)
def quaternion_to_rotation(quat_xyzw: Array) -> Array:
    """world_R_base from a unit quaternion (x, y, z, w)."""
    x, y, z, w = quat_xyzw[0], quat_xyzw[1], quat_xyzw[2], quat_xyzw[3]
    R = np.empty((3, 3))
    R[0, 0] = 1 - 2 * (y * y + z * z)
    R[0, 1] = 2 * (x * y - z * w)
    R[0, 2] = 2 * (x * z + y * w)
    R[1, 0] = 2 * (x * y + z * w)
    R[1, 1] = 1 - 2 * (x * x + z * z)
    R[1, 2] = 2 * (y * z - x * w)
    R[2, 0] = 2 * (x * z - y * w)
    R[2, 1] = 2 * (y * z + x * w)
    R[2, 2] = 1 - 2 * (x * x + y * y)
    return R


def rotation_to_quaternion(R: Array) -> Array:
    """Unit quaternion (x, y, z, w), w ≥ 0, of a rotation matrix."""
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(np.asarray(R, dtype=float)).as_quat()
    return q if q[3] >= 0 else -q


# --- The one place where Pinocchio's [linear; angular] order meets ours. -------------------

_PIN_PERM = np.array([3, 4, 5, 0, 1, 2])


def from_pinocchio_order(x: Array) -> Array:
    """[linear; angular] (Pinocchio) → [angular; linear] (Featherstone), along axis 0."""
    return np.asarray(x)[_PIN_PERM]


def to_pinocchio_order(x: Array) -> Array:
    """[angular; linear] → [linear; angular], along axis 0 (the permutation is an involution)."""
    return np.asarray(x)[_PIN_PERM]


def matrix_from_pinocchio_order(M: Array, rows: bool = True, cols: bool = True) -> Array:
    """Reorder the 6-blocks of a matrix from Pinocchio's order to ours.

    Args:
        M: matrix whose first 6 rows and/or columns are a [linear; angular] block.
        rows: permute the first 6 rows.
        cols: permute the first 6 columns.
    """
    M = np.array(M, dtype=float, copy=True)
    if rows:
        M[:6] = M[_PIN_PERM]
    if cols:
        M[:, :6] = M[:, _PIN_PERM]
    return M
