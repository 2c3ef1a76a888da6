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

__all__ = [
    "FASTMATH",
    "REVOLUTE",
    "PRISMATIC",
    "OFF_S",
    "OFF_ET",
    "OFF_RT",
    "OFF_I",
    "cross",
    "rot",
    "rot_t",
    "xmotion",
    "xforce_t",
    "crm",
    "crf",
    "inertia_mul",
    "joint_motion",
    "dot6",
    "add6",
    "scale6",
    "load6",
    "store6",
    "jcalc",
    "quat_to_rot",
    "inertia_params",
    "params_transform_t",
    "params_transform_t_rate",
    "params_mul",
    "params_add",
    "params_matrix",
    "cholesky_factor",
    "cholesky_solve",
    "cholesky_substitute",
]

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
def joint_motion(tf, i, x):  # type: ignore[no-untyped-def]
    """S_i x: joint i's motion subspace (packed tree row) times a scalar, a 6-tuple."""
    return (tf[i, 0] * x, tf[i, 1] * x, tf[i, 2] * x, tf[i, 3] * x, tf[i, 4] * x, tf[i, 5] * x)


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


# --- spatial inertias as 10 parameters (m, h = m c, Ī about the origin: xx xy xz yy yz zz) ---
# The set of spatial inertia matrices [[Ī, h×], [h×ᵀ, m 1]] is a linear space closed under
# Xᵀ · X, so composite inertias and their time derivatives stay in it (RBDA §2.13).


@njit(inline="always", cache=True, fastmath=FASTMATH)
def inertia_params(I):  # type: ignore[no-untyped-def]
    """(m, hx, hy, hz, Ixx, Ixy, Ixz, Iyy, Iyz, Izz) of a row-major 6×6 spatial inertia."""
    return (I[21], I[16], I[5], I[9], I[0], I[1], I[2], I[7], I[8], I[14])


@njit(inline="always", cache=True, fastmath=FASTMATH)
def _sym_rot(E, a00, a01, a02, a11, a12, a22):  # type: ignore[no-untyped-def]
    """Eᵀ A E for a symmetric A (R A Rᵀ with R = Eᵀ), as 6 unique entries."""
    M0 = a00 * E[0] + a01 * E[3] + a02 * E[6]
    M1 = a00 * E[1] + a01 * E[4] + a02 * E[7]
    M2 = a00 * E[2] + a01 * E[5] + a02 * E[8]
    M3 = a01 * E[0] + a11 * E[3] + a12 * E[6]
    M4 = a01 * E[1] + a11 * E[4] + a12 * E[7]
    M5 = a01 * E[2] + a11 * E[5] + a12 * E[8]
    M6 = a02 * E[0] + a12 * E[3] + a22 * E[6]
    M7 = a02 * E[1] + a12 * E[4] + a22 * E[7]
    M8 = a02 * E[2] + a12 * E[5] + a22 * E[8]
    return (
        E[0] * M0 + E[3] * M3 + E[6] * M6,
        E[0] * M1 + E[3] * M4 + E[6] * M7,
        E[0] * M2 + E[3] * M5 + E[6] * M8,
        E[1] * M1 + E[4] * M4 + E[7] * M7,
        E[1] * M2 + E[4] * M5 + E[7] * M8,
        E[2] * M2 + E[5] * M5 + E[8] * M8,
    )


@njit(inline="always", cache=True, fastmath=FASTMATH)
def _sym_pair(a0, a1, a2, b0, b1, b2):  # type: ignore[no-untyped-def]
    """Sym(a, b) = −(a× b× + b× a×) = 2 (a·b) 1 − a bᵀ − b aᵀ (6 unique entries)."""
    d = 2.0 * (a0 * b0 + a1 * b1 + a2 * b2)
    return (
        d - 2.0 * a0 * b0,
        -(a0 * b1 + b0 * a1),
        -(a0 * b2 + b0 * a2),
        d - 2.0 * a1 * b1,
        -(a1 * b2 + b1 * a2),
        d - 2.0 * a2 * b2,
    )


@njit(inline="always", cache=True, fastmath=FASTMATH)
def params_transform_t(E, r, P):  # type: ignore[no-untyped-def]
    """Parameters of ``iX_λᵀ I iX_λ`` (inertia of body i expressed in λ), eq. 3.

    With R = Eᵀ and p = r: m' = m, h' = R h + m p, Ī' = R Ī Rᵀ + ½ m Sym(p, p) + Sym(p, R h).
    """
    m = P[0]
    Rh0, Rh1, Rh2 = rot_t(E, P[1], P[2], P[3])
    A = _sym_rot(E, P[4], P[5], P[6], P[7], P[8], P[9])
    B = _sym_pair(r[0], r[1], r[2], r[0], r[1], r[2])
    C = _sym_pair(r[0], r[1], r[2], Rh0, Rh1, Rh2)
    return (
        m,
        Rh0 + m * r[0],
        Rh1 + m * r[1],
        Rh2 + m * r[2],
        A[0] + 0.5 * m * B[0] + C[0],
        A[1] + 0.5 * m * B[1] + C[1],
        A[2] + 0.5 * m * B[2] + C[2],
        A[3] + 0.5 * m * B[3] + C[3],
        A[4] + 0.5 * m * B[4] + C[4],
        A[5] + 0.5 * m * B[5] + C[5],
    )


@njit(inline="always", cache=True, fastmath=FASTMATH)
def params_transform_t_rate(E, r, w, rd, P):  # type: ignore[no-untyped-def]
    """Parameters of ``iẊ_λᵀ I X + Xᵀ I iẊ_λ``: the rate of :func:`params_transform_t` for a
    constant I while the joint moves (Alg. 2, line 12).

    ``w`` is the joint's angular velocity in i coordinates (Ṙ = R w×), ``rd`` = ṙ in λ:
    ḣ' = R (w × h) + m ṙ,
    Ī̇' = R (w×Ī − Īw×) Rᵀ + m Sym(ṙ, p) + Sym(ṙ, R h) + Sym(p, R (w × h)).
    """
    m = P[0]
    h0, h1, h2 = P[1], P[2], P[3]
    wh0, wh1, wh2 = cross(w[0], w[1], w[2], h0, h1, h2)
    Rwh0, Rwh1, Rwh2 = rot_t(E, wh0, wh1, wh2)
    Rh0, Rh1, Rh2 = rot_t(E, h0, h1, h2)
    # K = w×Ī − Īw× (symmetric): K = w×Ī + (w×Ī)ᵀ
    Ixx, Ixy, Ixz, Iyy, Iyz, Izz = P[4], P[5], P[6], P[7], P[8], P[9]
    # rows of w×Ī: (w × column_j of Ī)
    c00, c10, c20 = cross(w[0], w[1], w[2], Ixx, Ixy, Ixz)
    c01, c11, c21 = cross(w[0], w[1], w[2], Ixy, Iyy, Iyz)
    c02, c12, c22 = cross(w[0], w[1], w[2], Ixz, Iyz, Izz)
    A = _sym_rot(E, 2 * c00, c01 + c10, c02 + c20, 2 * c11, c12 + c21, 2 * c22)
    B = _sym_pair(rd[0], rd[1], rd[2], r[0], r[1], r[2])
    C = _sym_pair(rd[0], rd[1], rd[2], Rh0, Rh1, Rh2)
    D = _sym_pair(r[0], r[1], r[2], Rwh0, Rwh1, Rwh2)
    return (
        0.0,
        Rwh0 + m * rd[0],
        Rwh1 + m * rd[1],
        Rwh2 + m * rd[2],
        A[0] + m * B[0] + C[0] + D[0],
        A[1] + m * B[1] + C[1] + D[1],
        A[2] + m * B[2] + C[2] + D[2],
        A[3] + m * B[3] + C[3] + D[3],
        A[4] + m * B[4] + C[4] + D[4],
        A[5] + m * B[5] + C[5] + D[5],
    )


@njit(inline="always", cache=True, fastmath=FASTMATH)
def params_mul(P, s):  # type: ignore[no-untyped-def]
    """I s for inertia parameters P and a motion 6-vector s: [Ī ω + h × v; m v − h × ω]."""
    m = P[0]
    w0, w1, w2, v0, v1, v2 = s[0], s[1], s[2], s[3], s[4], s[5]
    a0, a1, a2 = cross(P[1], P[2], P[3], v0, v1, v2)
    b0, b1, b2 = cross(P[1], P[2], P[3], w0, w1, w2)
    return (
        P[4] * w0 + P[5] * w1 + P[6] * w2 + a0,
        P[5] * w0 + P[7] * w1 + P[8] * w2 + a1,
        P[6] * w0 + P[8] * w1 + P[9] * w2 + a2,
        m * v0 - b0,
        m * v1 - b1,
        m * v2 - b2,
    )


@njit(inline="always", cache=True)
def params_add(P, Q):  # type: ignore[no-untyped-def]
    return (
        P[0] + Q[0], P[1] + Q[1], P[2] + Q[2], P[3] + Q[3], P[4] + Q[4],
        P[5] + Q[5], P[6] + Q[6], P[7] + Q[7], P[8] + Q[8], P[9] + Q[9],
    )  # fmt: skip


@njit(cache=True)
def params_matrix(P, out):  # type: ignore[no-untyped-def]
    """Write the 6×6 spatial inertia [[Ī, h×], [h×ᵀ, m 1]] of parameters P into out (6, 6)."""
    m, hx, hy, hz = P[0], P[1], P[2], P[3]
    out[:] = 0.0
    out[0, 0], out[0, 1], out[0, 2] = P[4], P[5], P[6]
    out[1, 0], out[1, 1], out[1, 2] = P[5], P[7], P[8]
    out[2, 0], out[2, 1], out[2, 2] = P[6], P[8], P[9]
    # h× in the top right, its transpose bottom left
    out[0, 4], out[0, 5] = -hz, hy
    out[1, 3], out[1, 5] = hz, -hx
    out[2, 3], out[2, 4] = -hy, hx
    for a in range(3):
        for b in range(3):
            out[3 + a, b] = out[b, 3 + a]
        out[3 + a, 3 + a] = m


@njit(cache=True)
def cholesky_factor(N, m, L, ridge=0.0):  # type: ignore[no-untyped-def]
    """Cholesky factor of N[:m, :m] + ridge·1 into L[:m, :m] (lower; a tiny floor on the
    diagonal keeps a semi-definite N defined), allocation-free."""
    for a in range(m):
        for c in range(a + 1):
            acc = N[a, c] + (ridge if a == c else 0.0)
            for k in range(c):
                acc -= L[a, k] * L[c, k]
            if a == c:
                L[a, a] = np.sqrt(max(acc, 1e-300))
            else:
                L[a, c] = acc / L[c, c]


@njit(cache=True)
def cholesky_substitute(L, m, b, x, z):  # type: ignore[no-untyped-def]
    """x = (L Lᵀ)⁻¹ b for the factor L[:m, :m] of :func:`cholesky_factor`: forward (into z)
    and back substitution, allocation-free."""
    for a in range(m):
        acc = b[a]
        for k in range(a):
            acc -= L[a, k] * z[k]
        z[a] = acc / L[a, a]
    for a in range(m - 1, -1, -1):
        acc = z[a]
        for k in range(a + 1, m):
            acc -= L[k, a] * x[k]
        x[a] = acc / L[a, a]


@njit(cache=True)
def cholesky_solve(N, rhs, x, ridge):  # type: ignore[no-untyped-def]
    """x = (N + ridge·1)⁻¹ rhs for a small symmetric positive (semi-)definite N (m, m):
    Cholesky factorization and two triangular solves, O(m³) scalar loops."""
    m = N.shape[0]
    L = np.zeros((m, m))
    cholesky_factor(N, m, L, ridge)
    cholesky_substitute(L, m, rhs, x, np.empty(m))
