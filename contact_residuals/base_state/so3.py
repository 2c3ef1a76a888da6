"""Small compiled helpers of the base-state filter: SO(3) exponential and left Jacobian,
skew products, 3×3 products, rotation → quaternion (x, y, z, w), a 3-D Mahalanobis distance.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from contact_residuals.dynamics import kernels as K

__all__ = [
    "skew_mul_left",
    "exp_so3",
    "exp_so3_left_jacobian",
    "left_jacobian",
    "left_jacobian_mul",
    "mat_mul",
    "mat_mul_t",
    "rotation_to_quaternion",
    "mahalanobis3",
]


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def skew_mul_left(a0, a1, a2, M, out):  # type: ignore[no-untyped-def]
    """out = [a]× M for 3×3 row-major M (out may not alias M)."""
    for c in range(3):
        m0, m1, m2 = M[c], M[3 + c], M[6 + c]
        out[c] = a1 * m2 - a2 * m1
        out[3 + c] = a2 * m0 - a0 * m2
        out[6 + c] = a0 * m1 - a1 * m0


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def _rodrigues(a, b, w0, w1, w2, R):  # type: ignore[no-untyped-def]
    """R = I + a [w]× + b [w]×², row-major (9,)."""
    R[0] = 1.0 - b * (w1 * w1 + w2 * w2)
    R[1] = -a * w2 + b * w0 * w1
    R[2] = a * w1 + b * w0 * w2
    R[3] = a * w2 + b * w0 * w1
    R[4] = 1.0 - b * (w0 * w0 + w2 * w2)
    R[5] = -a * w0 + b * w1 * w2
    R[6] = -a * w1 + b * w0 * w2
    R[7] = a * w0 + b * w1 * w2
    R[8] = 1.0 - b * (w0 * w0 + w1 * w1)


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def _exp_coefficients(th2):  # type: ignore[no-untyped-def]
    """(sin θ / θ, (1 − cos θ) / θ²) of Rodrigues' formula from θ², series below 1e-12."""
    if th2 < 1e-12:
        return 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    th = np.sqrt(th2)
    return np.sin(th) / th, (1.0 - np.cos(th)) / th2


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def exp_so3(w0, w1, w2, R):  # type: ignore[no-untyped-def]
    """Rodrigues: R = Exp([w]×), row-major (9,)."""
    a, b = _exp_coefficients(w0 * w0 + w1 * w1 + w2 * w2)
    _rodrigues(a, b, w0, w1, w2, R)


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def exp_so3_left_jacobian(w0, w1, w2, R):  # type: ignore[no-untyped-def]
    """R = Exp([w]×) as :func:`exp_so3` and the coefficients (b, c) of the left Jacobian
    J_l(w) = I + b [w]× + c [w]×² as :func:`left_jacobian` (one sine and cosine for both)."""
    th2 = w0 * w0 + w1 * w1 + w2 * w2
    if th2 < 1e-10:
        jb = 0.5 - th2 / 24.0
        jc = 1.0 / 6.0 - th2 / 120.0
        a, b = _exp_coefficients(th2)
    else:
        th = np.sqrt(th2)
        sn = np.sin(th)
        a = sn / th
        b = (1.0 - np.cos(th)) / th2
        jb = b
        jc = (th - sn) / (th2 * th)
    _rodrigues(a, b, w0, w1, w2, R)
    return jb, jc


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def left_jacobian_mul(b, c, w0, w1, w2, x0, x1, x2):  # type: ignore[no-untyped-def]
    """J_l(w) x = x + b w × x + c w × (w × x) with (b, c) from :func:`exp_so3_left_jacobian`."""
    c0, c1, c2 = K.cross(w0, w1, w2, x0, x1, x2)
    d0, d1, d2 = K.cross(w0, w1, w2, c0, c1, c2)
    return x0 + b * c0 + c * d0, x1 + b * c1 + c * d1, x2 + b * c2 + c * d2


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def left_jacobian(w0, w1, w2, x0, x1, x2):  # type: ignore[no-untyped-def]
    """J_l(w) x, the SO(3) left Jacobian applied to x."""
    th2 = w0 * w0 + w1 * w1 + w2 * w2
    if th2 < 1e-10:
        b = 0.5 - th2 / 24.0
        c = 1.0 / 6.0 - th2 / 120.0
    else:
        th = np.sqrt(th2)
        b = (1.0 - np.cos(th)) / th2
        c = (th - np.sin(th)) / (th2 * th)
    return left_jacobian_mul(b, c, w0, w1, w2, x0, x1, x2)


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def mat_mul(A, B, out):  # type: ignore[no-untyped-def]
    """out = A B, 3×3 row-major."""
    for a in range(3):
        for b in range(3):
            out[3 * a + b] = A[3 * a] * B[b] + A[3 * a + 1] * B[3 + b] + A[3 * a + 2] * B[6 + b]


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def mat_mul_t(A, B, out):  # type: ignore[no-untyped-def]
    """out = A Bᵀ, 3×3 row-major."""
    for a in range(3):
        for b in range(3):
            out[3 * a + b] = (
                A[3 * a] * B[3 * b] + A[3 * a + 1] * B[3 * b + 1] + A[3 * a + 2] * B[3 * b + 2]
            )


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def rotation_to_quaternion(R, out):  # type: ignore[no-untyped-def]
    """(x, y, z, w) of a row-major rotation R (9,), w ≥ 0 (Shepperd)."""
    tr = R[0] + R[4] + R[8]
    if tr > 0.0:
        s = 2.0 * np.sqrt(tr + 1.0)
        w, x, y, z = 0.25 * s, (R[7] - R[5]) / s, (R[2] - R[6]) / s, (R[3] - R[1]) / s
    elif R[0] > R[4] and R[0] > R[8]:
        s = 2.0 * np.sqrt(1.0 + R[0] - R[4] - R[8])
        w, x, y, z = (R[7] - R[5]) / s, 0.25 * s, (R[1] + R[3]) / s, (R[2] + R[6]) / s
    elif R[4] > R[8]:
        s = 2.0 * np.sqrt(1.0 + R[4] - R[0] - R[8])
        w, x, y, z = (R[2] - R[6]) / s, (R[1] + R[3]) / s, 0.25 * s, (R[5] + R[7]) / s
    else:
        s = 2.0 * np.sqrt(1.0 + R[8] - R[0] - R[4])
        w, x, y, z = (R[3] - R[1]) / s, (R[2] + R[6]) / s, (R[5] + R[7]) / s, 0.25 * s
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = np.sqrt(w * w + x * x + y * y + z * z)
    out[0], out[1], out[2], out[3] = x / n, y / n, z / n, w / n


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def mahalanobis3(C, z0, z1, z2):  # type: ignore[no-untyped-def]
    """zᵀ C⁻¹ z for a symmetric positive 3×3 C (row-major)."""
    a, b, c = C[0], C[1], C[2]
    d, e, f = C[4], C[5], C[8]
    A00 = d * f - e * e
    A01 = c * e - b * f
    A02 = b * e - c * d
    A11 = a * f - c * c
    A12 = b * c - a * e
    A22 = a * d - b * b
    det = a * A00 + b * A01 + c * A02
    if det <= 0.0:
        return np.inf
    q = (
        A00 * z0 * z0 + A11 * z1 * z1 + A22 * z2 * z2
        + 2.0 * (A01 * z0 * z1 + A02 * z0 * z2 + A12 * z1 * z2)
    )  # fmt: skip
    return q / det
