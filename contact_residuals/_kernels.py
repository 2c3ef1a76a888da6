"""Numba kernels shared by the dynamics algorithms (private).

3- and 6-vectors inside the kernels are tuples of scalars (kept in registers, no heap
allocation); 6-vectors are [angular; linear]. A Plücker transform ``iX_λ`` is ``(E, r)``:
``E`` rotates λ-coordinates into i-coordinates, ``r`` is i's origin in λ (RBDA eq. 2.24).

Packed tree (see ``RobotModel.tree_int`` / ``tree_float``): ``ti[i] = (λ(i), jtype)``,
``tf[i] = S(6) | E_T(9) | r_T(3) | I(36)``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# IEEE-safe fast-math subset: fused multiply-add and reassociation, but NaN/Inf stay
# meaningful (the observers test their inputs for non-finite values).
FASTMATH = {"contract", "reassoc", "nsz", "arcp"}

REVOLUTE = 1
PRISMATIC = 2

OFF_S = 0
OFF_ET = 6
OFF_RT = 15
OFF_I = 18


@njit(inline="always", cache=True, fastmath=FASTMATH)
def cross(a0, a1, a2, b0, b1, b2):  # type: ignore[no-untyped-def]
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(inline="always", cache=True, fastmath=FASTMATH)
def rot(E, x0, x1, x2):  # type: ignore[no-untyped-def]
    """E @ x for E stored row-major in a length-9 view."""
    return (
        E[0] * x0 + E[1] * x1 + E[2] * x2,
        E[3] * x0 + E[4] * x1 + E[5] * x2,
        E[6] * x0 + E[7] * x1 + E[8] * x2,
    )


@njit(inline="always", cache=True, fastmath=FASTMATH)
def rot_t(E, x0, x1, x2):  # type: ignore[no-untyped-def]
    """Eᵀ @ x for E stored row-major in a length-9 view."""
    return (
        E[0] * x0 + E[3] * x1 + E[6] * x2,
        E[1] * x0 + E[4] * x1 + E[7] * x2,
        E[2] * x0 + E[5] * x1 + E[8] * x2,
    )


@njit(inline="always", cache=True, fastmath=FASTMATH)
def xmotion(E, r, v):  # type: ignore[no-untyped-def]
    """iX_λ v for a motion vector v (6-tuple) in λ coordinates."""
    w0, w1, w2 = rot(E, v[0], v[1], v[2])
    c0, c1, c2 = cross(r[0], r[1], r[2], v[0], v[1], v[2])
    l0, l1, l2 = rot(E, v[3] - c0, v[4] - c1, v[5] - c2)
    return (w0, w1, w2, l0, l1, l2)


@njit(inline="always", cache=True, fastmath=FASTMATH)
def xforce_t(E, r, f):  # type: ignore[no-untyped-def]
    """iX_λᵀ f: a force in i coordinates expressed in λ coordinates."""
    f0, f1, f2 = rot_t(E, f[3], f[4], f[5])
    n0, n1, n2 = rot_t(E, f[0], f[1], f[2])
    c0, c1, c2 = cross(r[0], r[1], r[2], f0, f1, f2)
    return (n0 + c0, n1 + c1, n2 + c2, f0, f1, f2)


@njit(inline="always", cache=True, fastmath=FASTMATH)
def crm(v, u):  # type: ignore[no-untyped-def]
    """v × u (motion cross product)."""
    a0, a1, a2 = cross(v[0], v[1], v[2], u[0], u[1], u[2])
    b0, b1, b2 = cross(v[0], v[1], v[2], u[3], u[4], u[5])
    c0, c1, c2 = cross(v[3], v[4], v[5], u[0], u[1], u[2])
    return (a0, a1, a2, b0 + c0, b1 + c1, b2 + c2)


@njit(inline="always", cache=True, fastmath=FASTMATH)
def crf(v, f):  # type: ignore[no-untyped-def]
    """v ×* f (force cross product)."""
    a0, a1, a2 = cross(v[0], v[1], v[2], f[0], f[1], f[2])
    b0, b1, b2 = cross(v[3], v[4], v[5], f[3], f[4], f[5])
    c0, c1, c2 = cross(v[0], v[1], v[2], f[3], f[4], f[5])
    return (a0 + b0, a1 + b1, a2 + b2, c0, c1, c2)


@njit(inline="always", cache=True, fastmath=FASTMATH)
def inertia_mul(I, v):  # type: ignore[no-untyped-def]
    """I v for a 6×6 spatial inertia stored row-major in a length-36 view."""
    o0 = I[0] * v[0] + I[1] * v[1] + I[2] * v[2] + I[3] * v[3] + I[4] * v[4] + I[5] * v[5]
    o1 = I[6] * v[0] + I[7] * v[1] + I[8] * v[2] + I[9] * v[3] + I[10] * v[4] + I[11] * v[5]
    o2 = I[12] * v[0] + I[13] * v[1] + I[14] * v[2] + I[15] * v[3] + I[16] * v[4] + I[17] * v[5]
    o3 = I[18] * v[0] + I[19] * v[1] + I[20] * v[2] + I[21] * v[3] + I[22] * v[4] + I[23] * v[5]
    o4 = I[24] * v[0] + I[25] * v[1] + I[26] * v[2] + I[27] * v[3] + I[28] * v[4] + I[29] * v[5]
    o5 = I[30] * v[0] + I[31] * v[1] + I[32] * v[2] + I[33] * v[3] + I[34] * v[4] + I[35] * v[5]
    return (o0, o1, o2, o3, o4, o5)


@njit(inline="always", cache=True, fastmath=FASTMATH)
def dot6(a, b):  # type: ignore[no-untyped-def]
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] + a[4] * b[4] + a[5] * b[5]


@njit(inline="always", cache=True, fastmath=FASTMATH)
def add6(a, b):  # type: ignore[no-untyped-def]
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3], a[4] + b[4], a[5] + b[5])


@njit(inline="always", cache=True, fastmath=FASTMATH)
def scale6(a, s):  # type: ignore[no-untyped-def]
    return (a[0] * s, a[1] * s, a[2] * s, a[3] * s, a[4] * s, a[5] * s)


@njit(inline="always", cache=True, fastmath=FASTMATH)
def load6(a, i, o):  # type: ignore[no-untyped-def]
    return (a[i, o], a[i, o + 1], a[i, o + 2], a[i, o + 3], a[i, o + 4], a[i, o + 5])


@njit(inline="always", cache=True, fastmath=FASTMATH)
def store6(a, i, o, v):  # type: ignore[no-untyped-def]
    a[i, o] = v[0]
    a[i, o + 1] = v[1]
    a[i, o + 2] = v[2]
    a[i, o + 3] = v[3]
    a[i, o + 4] = v[4]
    a[i, o + 5] = v[5]


@njit(inline="always", cache=True, fastmath=FASTMATH)
def jcalc(ti, tf, i, qi, E_out, r_out):  # type: ignore[no-untyped-def]
    """Joint transform ``iX_λ = X_J(q_i) X_T(i)`` as (E, r) written into E_out (9,), r_out (3,).

    Revolute: child frame = joint frame rotated by q_i about the axis a (S = [a; 0]), so
    ``E = R_J(q)ᵀ E_T`` and ``r = r_T``. Prismatic (S = [0; a]): ``E = E_T`` and the origin
    moves by ``q_i a`` along the axis, ``r = r_T + E_Tᵀ a q_i``.
    """
    ET = tf[i, OFF_ET : OFF_ET + 9]
    if ti[i, 1] == REVOLUTE:
        a0, a1, a2 = tf[i, 0], tf[i, 1], tf[i, 2]
        c, s = np.cos(qi), np.sin(qi)
        t = 1.0 - c
        # R_J = c 1 + s a× + t a aᵀ; we need R_Jᵀ = c 1 − s a× + t a aᵀ
        R00 = c + t * a0 * a0
        R01 = t * a0 * a1 + s * a2
        R02 = t * a0 * a2 - s * a1
        R10 = t * a1 * a0 - s * a2
        R11 = c + t * a1 * a1
        R12 = t * a1 * a2 + s * a0
        R20 = t * a2 * a0 + s * a1
        R21 = t * a2 * a1 - s * a0
        R22 = c + t * a2 * a2
        for col in range(3):
            e0, e1, e2 = ET[col], ET[3 + col], ET[6 + col]
            E_out[col] = R00 * e0 + R01 * e1 + R02 * e2
            E_out[3 + col] = R10 * e0 + R11 * e1 + R12 * e2
            E_out[6 + col] = R20 * e0 + R21 * e1 + R22 * e2
        r_out[0] = tf[i, OFF_RT]
        r_out[1] = tf[i, OFF_RT + 1]
        r_out[2] = tf[i, OFF_RT + 2]
    else:
        for k in range(9):
            E_out[k] = ET[k]
        d0, d1, d2 = rot_t(ET, tf[i, 3] * qi, tf[i, 4] * qi, tf[i, 5] * qi)
        r_out[0] = tf[i, OFF_RT] + d0
        r_out[1] = tf[i, OFF_RT + 1] + d1
        r_out[2] = tf[i, OFF_RT + 2] + d2


@njit(cache=True)
def quat_to_rot(quat, R):  # type: ignore[no-untyped-def]
    """world_R_base (row-major into R (9,)) from a unit quaternion (x, y, z, w)."""
    x, y, z, w = quat[0], quat[1], quat[2], quat[3]
    R[0] = 1 - 2 * (y * y + z * z)
    R[1] = 2 * (x * y - z * w)
    R[2] = 2 * (x * z + y * w)
    R[3] = 2 * (x * y + z * w)
    R[4] = 1 - 2 * (x * x + z * z)
    R[5] = 2 * (y * z - x * w)
    R[6] = 2 * (x * z - y * w)
    R[7] = 2 * (y * z + x * w)
    R[8] = 1 - 2 * (x * x + y * y)
