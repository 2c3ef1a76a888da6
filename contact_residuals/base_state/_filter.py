"""Compiled right-invariant EKF step of :class:`BaseStateEstimator` (private).

Group state X ∈ SE_{2+K}(3) of the IMU frame I (Hartley et al., IJRR 2020):
world_R_I (R), velocity v and position p of I's origin, and the K foot (F/T frame) origins
d_k, all in the world frame, plus the gyro and accelerometer biases b_g, b_a. Error
ξ = [ξ_R, ξ_v, ξ_p, ξ_d1..ξ_dK] of the right-invariant η = X̂ X⁻¹ ≈ I + ξ^∧ and
ζ = b̂ − b, N = 15 + 3K in all.

Layouts (offsets in the Python wrapper):
  ci: [nb, K, nchain, ti (2 nb), chain, frame bodies (1 + K)]
  cf: [tf (54 nb), frame R (9 (1+K)), frame p (3 (1+K)), parameters (NPAR)]
  xs: [R (9) | v | p | d (3K) | b_g | b_a | t_prev | initialized | a_prev (3) |
       stance (K) | anchored (K) | used (K) | smoothed ω0, v0 (6) | their rates (6) |
       low-passed foot innovations (3K) | slip hold counters (K)]
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .. import _kernels as K
from .kinematics import frame_kinematics
from .stance import stance_step

__all__: list[str] = []

GRAVITY = 9.81

# parameter indices (tail of cf)
P_GYRO, P_ACC, P_BG, P_BA, P_FOOT, P_KIN, P_TILT = 0, 1, 2, 3, 4, 5, 6
P_ON, P_OFF, P_MU, P_GATE, P_LEVEL, P_DT = 7, 8, 9, 10, 11, 12
P_TILT0, P_V0, P_BG0, P_BA0, P_YAW0, P_P0 = 13, 14, 15, 16, 17, 18
P_HAS_YAW, P_YAW, P_HAS_POS, P_POS = 19, 20, 21, 22  # P_POS: 3 values
P_GATE_TILT, P_WN, P_SLIP, P_SLIP_TAU, P_SLIP_HOLD, P_FOOT_RATE = 25, 26, 27, 28, 29, 30
NPAR = 31

OK, BAD_SIZE, BAD_VALUE, BAD_TIME = 0, 1, 2, 3

OUT_SIZE = 13  # quaternion (x, y, z, w) | ω0 (F0) | v0 (F0) | base position (world)


def state_size(k: int) -> int:
    return 26 + 6 * k + 12 + 4 * k


def error_size(k: int) -> int:
    return 15 + 3 * k


def filter_rows(k: int) -> int:
    """Work rows used by the filter (the kinematics rows follow, see :func:`work_shape`)."""
    return 3 + 2 * error_size(k) + 3 * k + 11


def work_shape(nb: int, k: int) -> tuple[int, int]:
    rows = max(nb, filter_rows(k)) + 1 + k
    return (rows, max(33, error_size(k) + 3 * k + 2, 9 * (8 + k), 2 * (3 * k + 2)))


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def _skew_mul_left(a0, a1, a2, M, out):  # type: ignore[no-untyped-def]
    """out = [a]× M for 3×3 row-major M (out may not alias M)."""
    for c in range(3):
        m0, m1, m2 = M[c], M[3 + c], M[6 + c]
        out[c] = a1 * m2 - a2 * m1
        out[3 + c] = a2 * m0 - a0 * m2
        out[6 + c] = a0 * m1 - a1 * m0


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def _exp_so3(w0, w1, w2, R):  # type: ignore[no-untyped-def]
    """Rodrigues: R = Exp([w]×), row-major (9,)."""
    th2 = w0 * w0 + w1 * w1 + w2 * w2
    if th2 < 1e-12:
        a = 1.0 - th2 / 6.0
        b = 0.5 - th2 / 24.0
    else:
        th = np.sqrt(th2)
        a = np.sin(th) / th
        b = (1.0 - np.cos(th)) / th2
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
def _left_jacobian(w0, w1, w2, x0, x1, x2):  # type: ignore[no-untyped-def]
    """J_l(w) x, the SO(3) left Jacobian applied to x."""
    th2 = w0 * w0 + w1 * w1 + w2 * w2
    if th2 < 1e-10:
        b = 0.5 - th2 / 24.0
        c = 1.0 / 6.0 - th2 / 120.0
    else:
        th = np.sqrt(th2)
        b = (1.0 - np.cos(th)) / th2
        c = (th - np.sin(th)) / (th2 * th)
    c0, c1, c2 = K.cross(w0, w1, w2, x0, x1, x2)
    d0, d1, d2 = K.cross(w0, w1, w2, c0, c1, c2)
    return x0 + b * c0 + c * d0, x1 + b * c1 + c * d1, x2 + b * c2 + c * d2


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def _mat_mul(A, B, out):  # type: ignore[no-untyped-def]
    """out = A B, 3×3 row-major."""
    for a in range(3):
        for b in range(3):
            out[3 * a + b] = A[3 * a] * B[b] + A[3 * a + 1] * B[3 + b] + A[3 * a + 2] * B[6 + b]


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def _mat_mul_t(A, B, out):  # type: ignore[no-untyped-def]
    """out = A Bᵀ, 3×3 row-major."""
    for a in range(3):
        for b in range(3):
            out[3 * a + b] = (
                A[3 * a] * B[3 * b] + A[3 * a + 1] * B[3 * b + 1] + A[3 * a + 2] * B[3 * b + 2]
            )


@njit(cache=True, fastmath=K.FASTMATH)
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


@njit(cache=True, fastmath=K.FASTMATH)
def _propagate(xs, P, k, gyro, dt, par, work):  # type: ignore[no-untyped-def]
    """Hartley's IMU dynamics (mean, exact for constant inputs over dt) and the
    right-invariant error covariance P ← Φ P Φᵀ + Q dt, Φ = I + A dt + A² dt²/2."""
    N = 15 + 3 * k
    ig, ia = 9 + 3 * k, 12 + 3 * k
    xb = 15 + 3 * k
    R = xs[0:9]
    # --- Φ − I as 3×3 blocks (row block, column block) before the mean moves
    G = work[0]  # (n_blocks * 9) values
    Gi = work[1]  # (n_blocks * 2) block indices as floats
    gz = -GRAVITY
    tmp = work[2, 0:9]
    nbk = 0
    dt2 = 0.5 * dt * dt

    # (R, b_g) = −R dt
    for c in range(9):
        G[9 * nbk + c] = -R[c] * dt
    Gi[2 * nbk], Gi[2 * nbk + 1] = 0, ig
    nbk += 1
    # (v, b_g) = −[v]× R dt − [g]× R dt²/2
    _skew_mul_left(xs[9], xs[10], xs[11], R, tmp)
    t2 = work[2, 9:18]
    _skew_mul_left(0.0, 0.0, gz, R, t2)
    for c in range(9):
        G[9 * nbk + c] = -tmp[c] * dt - t2[c] * dt2
    Gi[2 * nbk], Gi[2 * nbk + 1] = 3, ig
    nbk += 1
    # (v, b_a) = −R dt
    for c in range(9):
        G[9 * nbk + c] = -R[c] * dt
    Gi[2 * nbk], Gi[2 * nbk + 1] = 3, ia
    nbk += 1
    # (p, b_g) = −[p]× R dt − [v]× R dt²/2   (tmp still holds [v]× R)
    _skew_mul_left(xs[12], xs[13], xs[14], R, t2)
    for c in range(9):
        G[9 * nbk + c] = -t2[c] * dt - tmp[c] * dt2
    Gi[2 * nbk], Gi[2 * nbk + 1] = 6, ig
    nbk += 1
    # (p, b_a) = −R dt²/2
    for c in range(9):
        G[9 * nbk + c] = -R[c] * dt2
    Gi[2 * nbk], Gi[2 * nbk + 1] = 6, ia
    nbk += 1
    # (d_j, b_g) = −[d_j]× R dt
    for j in range(k):
        o = 15 + 3 * j
        _skew_mul_left(xs[o], xs[o + 1], xs[o + 2], R, tmp)
        for c in range(9):
            G[9 * nbk + c] = -tmp[c] * dt
        Gi[2 * nbk], Gi[2 * nbk + 1] = 9 + 3 * j, ig
        nbk += 1

    # T = P + G P  (rows), then P = T + T Gᵀ (columns)
    T = work[3 : 3 + N, 0:N]
    for i in range(N):
        for j in range(N):
            T[i, j] = P[i, j]
    # the sparse blocks (v, R) = [g]× dt, (p, R) = [g]× dt²/2, g = (0, 0, gz), and
    # (p, v) = I dt, written out
    c1, c2 = -gz * dt, -gz * dt2
    for j in range(N):
        P0, P1 = P[0, j], P[1, j]
        T[3, j] += c1 * P1
        T[4, j] -= c1 * P0
        T[6, j] += c2 * P1 + dt * P[3, j]
        T[7, j] += dt * P[4, j] - c2 * P0
        T[8, j] += dt * P[5, j]
    for b in range(nbk):
        rb, cb = int(Gi[2 * b]), int(Gi[2 * b + 1])
        B = G[9 * b : 9 * b + 9]
        for a in range(3):
            B0, B1, B2 = B[3 * a], B[3 * a + 1], B[3 * a + 2]
            for j in range(N):
                T[rb + a, j] += B0 * P[cb, j] + B1 * P[cb + 1, j] + B2 * P[cb + 2, j]
    for i in range(N):
        T0, T1 = T[i, 0], T[i, 1]
        for j in range(N):
            P[i, j] = T[i, j]
        P[i, 3] += c1 * T1
        P[i, 4] -= c1 * T0
        P[i, 6] += c2 * T1 + dt * T[i, 3]
        P[i, 7] += dt * T[i, 4] - c2 * T0
        P[i, 8] += dt * T[i, 5]
    for b in range(nbk):
        rb, cb = int(Gi[2 * b]), int(Gi[2 * b + 1])
        B = G[9 * b : 9 * b + 9]
        for a in range(3):
            B0, B1, B2 = B[3 * a], B[3 * a + 1], B[3 * a + 2]
            for i in range(N):
                P[i, rb + a] += T[i, cb] * B0 + T[i, cb + 1] * B1 + T[i, cb + 2] * B2

    # Q dt: gyro noise through Ad_X̂ (levers 0, v, p, d_j), accelerometer, feet, biases
    dtn = par[P_DT]
    qg = par[P_GYRO] * par[P_GYRO] * dtn * dt
    qa = par[P_ACC] * par[P_ACC] * dtn * dt
    qf = par[P_FOOT] * par[P_FOOT] * dt
    qbg = par[P_BG] * par[P_BG] * dt
    qba = par[P_BA] * par[P_BA] * dt
    # blocks R (lever 0), v, p, d_j: Q_RR = I, Q_Rb = −[l_b]×, Q_aR = [l_a]×,
    # Q_ab = [l_a]× [l_b]×ᵀ = (l_a·l_b) I − l_b l_aᵀ (times q_g)
    nl = 3 + k
    P[0, 0] += qg
    P[1, 1] += qg
    P[2, 2] += qg
    for a in range(1, nl):
        ra = 3 * a if a < 3 else 9 + 3 * (a - 3)
        la = 9 if a == 1 else (12 if a == 2 else 15 + 3 * (a - 3))
        x0, x1, x2 = qg * xs[la], qg * xs[la + 1], qg * xs[la + 2]
        # Q_aR = q_g [l_a]× and Q_Ra = its transpose
        P[ra, 1] -= x2
        P[ra, 2] += x1
        P[ra + 1, 0] += x2
        P[ra + 1, 2] -= x0
        P[ra + 2, 0] -= x1
        P[ra + 2, 1] += x0
        P[1, ra] -= x2
        P[2, ra] += x1
        P[0, ra + 1] += x2
        P[2, ra + 1] -= x0
        P[0, ra + 2] -= x1
        P[1, ra + 2] += x0
        for b in range(1, nl):
            rb = 3 * b if b < 3 else 9 + 3 * (b - 3)
            lb = 9 if b == 1 else (12 if b == 2 else 15 + 3 * (b - 3))
            y0, y1, y2 = xs[lb], xs[lb + 1], xs[lb + 2]
            dot = x0 * y0 + x1 * y1 + x2 * y2
            P[ra, rb] += dot - y0 * x0
            P[ra, rb + 1] -= y0 * x1
            P[ra, rb + 2] -= y0 * x2
            P[ra + 1, rb] -= y1 * x0
            P[ra + 1, rb + 1] += dot - y1 * x1
            P[ra + 1, rb + 2] -= y1 * x2
            P[ra + 2, rb] -= y2 * x0
            P[ra + 2, rb + 1] -= y2 * x1
            P[ra + 2, rb + 2] += dot - y2 * x2
    for a in range(3):
        P[3 + a, 3 + a] += qa
        P[ig + a, ig + a] += qbg
        P[ia + a, ia + a] += qba
        for j in range(k):
            P[9 + 3 * j + a, 9 + 3 * j + a] += qf

    # --- mean: R ← R Exp(ω dt), v ← v + (R ã + g) dt, p ← p + v dt + (R ã + g) dt²/2
    bg = xs[xb : xb + 3]
    ba = xs[xb + 3 : xb + 6]
    ap = xs[xb + 8 : xb + 11]
    w0, w1, w2 = gyro[0] - bg[0], gyro[1] - bg[1], gyro[2] - bg[2]
    a0, a1, a2 = K.rot(R, ap[0] - ba[0], ap[1] - ba[1], ap[2] - ba[2])
    a2 += gz
    for c in range(3):
        xs[12 + c] += xs[9 + c] * dt
    xs[12] += a0 * dt2
    xs[13] += a1 * dt2
    xs[14] += a2 * dt2
    xs[9] += a0 * dt
    xs[10] += a1 * dt
    xs[11] += a2 * dt
    E = work[2, 0:9]
    _exp_so3(w0 * dt, w1 * dt, w2 * dt, E)
    Rn = work[2, 9:18]
    _mat_mul(R, E, Rn)
    for c in range(9):
        R[c] = Rn[c]


@njit(cache=True, fastmath=K.FASTMATH)
def _augment(xs, P, k, j, s, par):  # type: ignore[no-untyped-def]
    """New contact j (Hartley §VI-B): d_j = p + R s, ξ_d = ξ_p + R ν (ν kinematic noise)."""
    N = 15 + 3 * k
    o = 15 + 3 * j
    e = 9 + 3 * j
    R = xs[0:9]
    r0, r1, r2 = K.rot(R, s[0], s[1], s[2])
    xs[o] = xs[12] + r0
    xs[o + 1] = xs[13] + r1
    xs[o + 2] = xs[14] + r2
    for a in range(3):
        for i in range(N):
            if i < e or i >= e + 3:
                P[e + a, i] = P[6 + a, i]
                P[i, e + a] = P[i, 6 + a]
    sk = par[P_KIN] * par[P_KIN]
    for a in range(3):
        for b in range(3):
            P[e + a, e + b] = P[6 + a, 6 + b] + (sk if a == b else 0.0)


@njit(cache=True, fastmath=K.FASTMATH)
def _correct(xs, P, k, m, hidx, hval, z, noise, work):  # type: ignore[no-untyped-def]
    """EKF update with a sparse H (≤ 2 entries per row, z ≈ H ξ + ν) and the right-invariant
    correction X ← exp(−ξ̂^∧) X̂, b ← b̂ − ζ̂ (ξ̂ = P Hᵀ S⁻¹ z)."""
    N = 15 + 3 * k
    # rows of the (C-contiguous) work array: M = P Hᵀ then W = M L⁻ᵀ (N rows), S (m rows),
    # y, ξ̂; indexed in place (2-D slices would lose the contiguous layout)
    mo = 3
    so = 3 + N
    yo = 3 + N + m
    do = 4 + N + m
    for i in range(m):
        i0, i1 = int(hidx[i, 0]), int(hidx[i, 1])
        v0, v1 = hval[i, 0], hval[i, 1]
        for r in range(N):
            work[mo + r, i] = v0 * P[r, i0] + (v1 * P[r, i1] if i1 >= 0 else 0.0)
    for i in range(m):
        i0, i1 = int(hidx[i, 0]), int(hidx[i, 1])
        v0, v1 = hval[i, 0], hval[i, 1]
        for j in range(i + 1):
            s = v0 * work[mo + i0, j] + (v1 * work[mo + i1, j] if i1 >= 0 else 0.0)
            work[so + i, j] = s
        work[so + i, i] += noise[i]
    # Cholesky S = L Lᵀ (lower, in place)
    for j in range(m):
        d = work[so + j, j]
        for c in range(j):
            d -= work[so + j, c] * work[so + j, c]
        if d <= 0.0:
            return
        d = np.sqrt(d)
        work[so + j, j] = d
        for i in range(j + 1, m):
            s = work[so + i, j]
            for c in range(j):
                s -= work[so + i, c] * work[so + j, c]
            work[so + i, j] = s / d
    # y = L⁻¹ z ; W = M L⁻ᵀ (each row of M solved forward); 1 / L_ii kept in row `do`
    for i in range(m):
        work[do, N + i] = 1.0 / work[so + i, i]
    for i in range(m):
        s = z[i]
        for c in range(i):
            s -= work[so + i, c] * work[yo, c]
        work[yo, i] = s * work[do, N + i]
    for r in range(N):
        for i in range(m):
            s = work[mo + r, i]
            for c in range(i):
                s -= work[so + i, c] * work[mo + r, c]
            work[mo + r, i] = s * work[do, N + i]
    for r in range(N):
        s = 0.0
        for i in range(m):
            s += work[mo + r, i] * work[yo, i]
        work[do, r] = s
    for r in range(N):
        for c in range(r + 1):
            s = 0.0
            for i in range(m):
                s += work[mo + r, i] * work[mo + c, i]
            P[r, c] -= s
            if c != r:
                P[c, r] = P[r, c]
    # X ← exp(−ξ̂^∧) X̂
    f0, f1, f2 = -work[do, 0], -work[do, 1], -work[do, 2]
    E = work[2, 0:9]
    _exp_so3(f0, f1, f2, E)
    Rn = work[2, 9:18]
    _mat_mul(E, xs[0:9], Rn)
    for c in range(9):
        xs[c] = Rn[c]
    for blk in range(2 + k):
        o = 9 + 3 * blk
        x0, x1, x2 = K.rot(E, xs[o], xs[o + 1], xs[o + 2])
        j0, j1, j2 = _left_jacobian(
            f0, f1, f2, work[do, 3 + 3 * blk], work[do, 4 + 3 * blk], work[do, 5 + 3 * blk]
        )
        xs[o] = x0 - j0
        xs[o + 1] = x1 - j1
        xs[o + 2] = x2 - j2
    xb = 15 + 3 * k
    for c in range(6):
        xs[xb + c] -= work[do, 9 + 3 * k + c]


@njit(cache=True, fastmath=K.FASTMATH)
def _initialize(xs, P, k, kin, gyro, acc, par, work):  # type: ignore[no-untyped-def]
    """First sample: tilt from the level stance feet (else the accelerometer), the given
    yaw and position (else yaw 0 and the lowest stance sole at z = 0), velocity from the
    stance-foot kinematics, feet anchored, zero biases, diagonal prior."""
    N = 15 + 3 * k
    xb = 15 + 3 * k
    RI = kin[0, 0:9]  # 0_R_I
    st = xb + 11
    u0, u1, u2 = 0.0, 0.0, 0.0
    nst = 0
    for j in range(k):
        if xs[st + j] > 0.5:
            nst += 1
            # foot normal (column 2 of 0_R_F) in IMU coordinates: 0_R_Iᵀ 0_R_F e_z
            c0, c1, c2 = K.rot_t(RI, kin[1 + j, 2], kin[1 + j, 5], kin[1 + j, 8])
            u0 += c0
            u1 += c1
            u2 += c2
    if nst == 0 or par[P_LEVEL] < 0.5:
        u0, u1, u2 = acc[0], acc[1], acc[2]
    un = np.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    if un < 1e-9:
        u0, u1, u2, un = 0.0, 0.0, 1.0, 1.0
    u0, u1, u2 = u0 / un, u1 / un, u2 / un
    # smallest rotation taking u onto e_z: axis u × e_z
    a0, a1 = u1, -u0
    s = np.sqrt(a0 * a0 + a1 * a1)
    ang = np.arctan2(s, u2)
    R = xs[0:9]
    if s > 1e-12:
        _exp_so3(a0 / s * ang, a1 / s * ang, 0.0, R)
    else:
        _exp_so3(np.pi if u2 < 0 else 0.0, 0.0, 0.0, R)
    # yaw of world_R_0 = R 0_R_Iᵀ
    Rw0 = work[2, 0:9]
    _mat_mul_t(R, RI, Rw0)
    psi = np.arctan2(Rw0[3], Rw0[0])
    target = par[P_YAW] if par[P_HAS_YAW] > 0.5 else 0.0
    Ez = work[2, 9:18]
    _exp_so3(0.0, 0.0, target - psi, Ez)
    Rn = work[2, 18:27]
    _mat_mul(Ez, R, Rn)
    for c in range(9):
        R[c] = Rn[c]
    _mat_mul_t(R, RI, Rw0)
    # position of the base, then of the IMU origin: p_I = p_0 + world_R_0 0_p_I
    if par[P_HAS_POS] > 0.5:
        p0, p1, p2 = par[P_POS], par[P_POS + 1], par[P_POS + 2]
    else:
        p0, p1, p2 = 0.0, 0.0, 0.0
        zmin = np.inf
        for j in range(k):
            if xs[st + j] > 0.5:
                xf, yf, zf = K.rot(Rw0, kin[1 + j, 9], kin[1 + j, 10], kin[1 + j, 11])
                zmin = min(zmin, zf)
                p0 -= xf / nst
                p1 -= yf / nst
        if nst > 0:
            p2 = -zmin
    i0, i1, i2 = K.rot(Rw0, kin[0, 9], kin[0, 10], kin[0, 11])
    xs[12], xs[13], xs[14] = p0 + i0, p1 + i1, p2 + i2
    # velocity from the stance feet: v_I = −R (ω × s + ṡ)
    w0, w1, w2 = gyro[0], gyro[1], gyro[2]
    for c in range(3):
        xs[9 + c] = 0.0
    sv = work[2, 27:30]
    for j in range(k):
        if xs[st + j] > 0.5:
            _foot_in_imu(kin, j, sv, work[2, 0:3])  # sv = s_j
            c0, c1, c2 = K.cross(w0, w1, w2, sv[0], sv[1], sv[2])
            d = work[2, 0:3]
            r0, r1, r2 = K.rot(R, c0 + d[0], c1 + d[1], c2 + d[2])
            xs[9] -= r0 / nst
            xs[10] -= r1 / nst
            xs[11] -= r2 / nst
    for i in range(N):
        for j in range(N):
            P[i, j] = 0.0
    t0 = par[P_TILT0] ** 2
    P[0, 0], P[1, 1], P[2, 2] = t0, t0, par[P_YAW0] ** 2
    for c in range(3):
        P[3 + c, 3 + c] = par[P_V0] ** 2
        P[6 + c, 6 + c] = par[P_P0] ** 2
        P[9 + 3 * k + c, 9 + 3 * k + c] = par[P_BG0] ** 2
        P[12 + 3 * k + c, 12 + 3 * k + c] = par[P_BA0] ** 2
        xs[xb + c] = 0.0
        xs[xb + 3 + c] = 0.0
    for j in range(k):
        _foot_in_imu(kin, j, sv, work[2, 0:3])
        _augment(xs, P, k, j, sv, par)
        xs[st + k + j] = xs[st + j]


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def _foot_in_imu(kin, j, s, sd):  # type: ignore[no-untyped-def]
    """s = I_p_F (foot origin in the IMU frame), sd = its velocity relative to I, in I."""
    RI = kin[0, 0:9]
    f = 1 + j
    d0, d1, d2 = kin[f, 9] - kin[0, 9], kin[f, 10] - kin[0, 10], kin[f, 11] - kin[0, 11]
    s[0], s[1], s[2] = K.rot_t(RI, d0, d1, d2)
    c0, c1, c2 = K.cross(kin[0, 12], kin[0, 13], kin[0, 14], d0, d1, d2)
    sd[0], sd[1], sd[2] = K.rot_t(
        RI, kin[f, 15] - kin[0, 15] - c0, kin[f, 16] - kin[0, 16] - c1, kin[f, 17] - kin[0, 17] - c2
    )


@njit(cache=True, fastmath=K.FASTMATH)
def _outputs(xs, kin, gyro, k, scratch, out):  # type: ignore[no-untyped-def]
    """Base state from the IMU-frame state and the kinematics (DESIGN.md conventions)."""
    xb = 15 + 3 * k
    R = xs[0:9]
    RI = kin[0, 0:9]
    Rw0 = scratch
    _mat_mul_t(R, RI, Rw0)
    rotation_to_quaternion(Rw0, out[0:4])
    g0, g1, g2 = gyro[0] - xs[xb], gyro[1] - xs[xb + 1], gyro[2] - xs[xb + 2]
    w0, w1, w2 = K.rot(RI, g0, g1, g2)
    w0 -= kin[0, 12]
    w1 -= kin[0, 13]
    w2 -= kin[0, 14]
    out[4], out[5], out[6] = w0, w1, w2
    v0, v1, v2 = K.rot_t(Rw0, xs[9], xs[10], xs[11])
    c0, c1, c2 = K.cross(w0, w1, w2, kin[0, 9], kin[0, 10], kin[0, 11])
    out[7] = v0 - c0 - kin[0, 15]
    out[8] = v1 - c1 - kin[0, 16]
    out[9] = v2 - c2 - kin[0, 17]
    p0, p1, p2 = K.rot(Rw0, kin[0, 9], kin[0, 10], kin[0, 11])
    out[10], out[11], out[12] = xs[12] - p0, xs[13] - p1, xs[14] - p2


@njit(cache=True, fastmath=K.FASTMATH)
def _step(ci, cf, q, dq, gyro, acc, ftf, t, xs, P, work, out):  # type: ignore[no-untyped-def]
    """One sample of the contact-aided right-invariant EKF.

    Args:
        ci, cf: packed constants; q, dq: (n,); gyro, acc: (3,) IMU frame; ftf: (K, 3) F/T
            forces in the sensor frames; t: timestamp (NaN: nominal dt).
        xs, P: filter state and error covariance (updated in place); work: scratch.
        out: (13,) quaternion (x, y, z, w) world_R_0 | ω0 in F0 | v0 in F0 | p0 in world.

    Returns:
        OK, BAD_SIZE, BAD_VALUE or BAD_TIME (nothing updated on error).
    """
    nb = ci[0]
    k = ci[1]
    nch = ci[2]
    n = nb - 1
    if q.shape[0] != n or dq.shape[0] != n or gyro.shape[0] != 3 or acc.shape[0] != 3:
        return BAD_SIZE
    if ftf.shape[0] != k or ftf.shape[1] != 3:
        return BAD_SIZE
    for j in range(n):
        if not (np.isfinite(q[j]) and np.isfinite(dq[j])):
            return BAD_VALUE
    for c in range(3):
        if not (np.isfinite(gyro[c]) and np.isfinite(acc[c])):
            return BAD_VALUE
        for j in range(k):
            if not np.isfinite(ftf[j, c]):
                return BAD_VALUE
    o = 3
    ti = ci[o : o + 2 * nb].reshape((nb, 2))
    o += 2 * nb
    chain = ci[o : o + nch]
    o += nch
    fbody = ci[o : o + 1 + k]
    tf = cf[: 54 * nb].reshape((nb, 54))
    o = 54 * nb
    fR = cf[o : o + 9 * (1 + k)].reshape((1 + k, 9))
    o += 9 * (1 + k)
    fp = cf[o : o + 3 * (1 + k)].reshape((1 + k, 3))
    o += 3 * (1 + k)
    par = cf[o : o + NPAR]
    xb = 15 + 3 * k
    st = xb + 11
    t_prev = xs[xb + 6]
    if np.isnan(t):
        dt = par[P_DT]
        t = dt if np.isnan(t_prev) else t_prev + dt
    elif np.isnan(t_prev):
        dt = par[P_DT]
    else:
        dt = t - t_prev
        if not dt > 0.0:
            return BAD_TIME
    kr = max(nb, 3 + 2 * (15 + 3 * k) + 3 * k + 11)
    kin = work[kr : kr + 1 + k, 0:18]
    frame_kinematics(ti, tf, chain, fbody, fR, fp, q, dq, work, kin)
    # stance (hysteresis on the F/T normal force, friction cone)
    for j in range(k):
        was = xs[st + j] > 0.5
        now = stance_step(was, ftf[j, 0], ftf[j, 1], ftf[j, 2], par[P_ON], par[P_OFF], par[P_MU])
        xs[st + j] = 1.0 if now else 0.0
        if not now:
            xs[st + k + j] = 0.0  # anchor lost
        xs[st + 2 * k + j] = 0.0
    if xs[xb + 7] < 0.5:
        _initialize(xs, P, k, kin, gyro, acc, par, work)
        xs[xb + 7] = 1.0
    else:
        _propagate(xs, P, k, gyro, dt, par, work)
        # measurements: stance foot positions in I (3 rows each), level-sole tilt (2 rows)
        m = 0
        N = 15 + 3 * k
        base = 3 + 2 * N + 3 * k + 6
        hidx_f = work[base]  # stored as floats: 2 per row
        hval = work[base + 1]
        z = work[base + 2]
        noise = work[base + 3]
        s = work[2, 18:21]
        sd = work[2, 21:24]
        R = xs[0:9]
        sk = par[P_KIN] * par[P_KIN]
        u0, u1, u2 = 0.0, 0.0, 0.0
        nused = 0
        for j in range(k):
            if xs[st + j] < 0.5:
                continue
            _foot_in_imu(kin, j, s, sd)
            zf = xs[st + 3 * k + 12 + 3 * j : st + 3 * k + 15 + 3 * j]
            hold = st + 6 * k + 12 + j
            if xs[hold] > 0.0:  # slipped recently: not used, re-anchored once at rest
                xs[hold] -= 1.0
                continue
            if xs[st + k + j] < 0.5:
                _augment(xs, P, k, j, s, par)
                xs[st + k + j] = 1.0
                zf[0], zf[1], zf[2] = 0.0, 0.0, 0.0
                continue
            e = 9 + 3 * j
            o = 15 + 3 * j
            r0, r1, r2 = K.rot(R, s[0], s[1], s[2])
            z0 = r0 + xs[12] - xs[o]
            z1 = r1 + xs[13] - xs[o + 1]
            z2 = r2 + xs[14] - xs[o + 2]
            # χ² gate on this foot alone: a slipping foot is re-anchored, not fused
            C = work[2, 24:33]
            for a in range(3):
                for b in range(3):
                    C[3 * a + b] = (
                        P[6 + a, 6 + b] - P[6 + a, e + b] - P[e + a, 6 + b] + P[e + a, e + b]
                    )
                C[4 * a] += sk
            m2 = _mahalanobis3(C, z0, z1, z2)
            # slow slip: the low-passed innovation drifts away although each sample passes
            al = dt / (par[P_SLIP_TAU] + dt)
            zf[0] += al * (z0 - zf[0])
            zf[1] += al * (z1 - zf[1])
            zf[2] += al * (z2 - zf[2])
            drift = np.sqrt(zf[0] * zf[0] + zf[1] * zf[1] + zf[2] * zf[2])
            if m2 > par[P_GATE] or drift > par[P_SLIP]:
                xs[st + k + j] = 0.0
                xs[hold] = par[P_SLIP_HOLD]
                continue
            for a in range(3):
                hidx_f[2 * m] = 6 + a
                hidx_f[2 * m + 1] = e + a
                hval[2 * m] = 1.0
                hval[2 * m + 1] = -1.0
                noise[m] = sk
                m += 1
            z[m - 3], z[m - 2], z[m - 1] = z0, z1, z2
            xs[st + 2 * k + j] = 1.0
            nused += 1
            c0, c1, c2 = K.rot_t(kin[0, 0:9], kin[1 + j, 2], kin[1 + j, 5], kin[1 + j, 8])
            u0 += c0
            u1 += c1
            u2 += c2
        if nused > 0 and par[P_LEVEL] > 0.5:
            un = np.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
            n0, n1, _ = K.rot(R, u0 / un, u1 / un, u2 / un)
            st2 = par[P_TILT] * par[P_TILT]
            # χ² gate (2 dof): a sole rolling on an edge is not level
            s00, s01, s11 = P[1, 1] + st2, -P[1, 0], P[0, 0] + st2
            det = s00 * s11 - s01 * s01
            if (
                det <= 0.0
                or (s11 * n0 * n0 - 2.0 * s01 * n0 * n1 + s00 * n1 * n1) > par[P_GATE_TILT] * det
            ):
                nused = 0
        if nused > 0 and par[P_LEVEL] > 0.5:
            # R ū − e_z ≈ ξ_R × e_z = (ξ_R,y, −ξ_R,x, 0)
            hidx_f[2 * m], hidx_f[2 * m + 1], hval[2 * m], hval[2 * m + 1] = 1, -1, 1.0, 0.0
            z[m], noise[m] = n0, st2
            m += 1
            hidx_f[2 * m], hidx_f[2 * m + 1], hval[2 * m], hval[2 * m + 1] = 0, -1, -1.0, 0.0
            z[m], noise[m] = n1, st2
            m += 1
        if m > 0:
            hidx = hidx_f[0 : 2 * m].reshape((m, 2))
            _correct(xs, P, k, m, hidx, hval[0 : 2 * m].reshape((m, 2)), z, noise, work)
    for c in range(3):
        xs[xb + 8 + c] = acc[c]
    first = xs[xb + 7] < 1.5
    xs[xb + 6] = t
    xs[xb + 7] = 2.0
    _outputs(xs, kin, gyro, k, work[2, 0:9], out)
    if par[P_LEVEL] > 0.5:
        _fuse_foot_rates(xs, kin, k, st, par, out)
    _smooth(xs[st + 3 * k : st + 3 * k + 12], out, dt, par[P_WN], first)
    return OK


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def _fuse_foot_rates(xs, kin, k, st, par, out):  # type: ignore[no-untyped-def]
    """ω0 = −(angular velocity of a flat stance foot relative to F0), from the encoders,
    fused with the gyro's ω0 by inverse variances (σ_foot² = 2 σ_dq² per axis); a foot
    whose rate disagrees by more than 3σ (rolling) is left out."""
    vg = par[P_GYRO] * par[P_GYRO]
    vk = par[P_FOOT_RATE] * par[P_FOOT_RATE]
    lim = 9.0 * (vg + vk)
    r = vg / vk  # weight of a foot relative to the gyro
    s0, s1, s2 = out[4], out[5], out[6]
    wsum = 1.0
    for j in range(k):
        if xs[st + 2 * k + j] < 0.5:
            continue
        f0, f1, f2 = -kin[1 + j, 12], -kin[1 + j, 13], -kin[1 + j, 14]
        d0, d1, d2 = f0 - out[4], f1 - out[5], f2 - out[6]
        if d0 * d0 > lim or d1 * d1 > lim or d2 * d2 > lim:
            continue
        s0 += r * f0
        s1 += r * f1
        s2 += r * f2
        wsum += r
    iw = 1.0 / wsum
    out[4], out[5], out[6] = s0 * iw, s1 * iw, s2 * iw


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def _smooth(sm, out, dt, wn, first):  # type: ignore[no-untyped-def]
    """Critically damped α-β tracker (constant-rate model) on ω0 and v0 (out[4:10]): the
    gyro's white noise is not passed on to the momenta the residuals differentiate."""
    if wn <= 0.0:
        return
    for c in range(6):
        if first:
            sm[c] = out[4 + c]
            sm[6 + c] = 0.0
        else:
            pred = sm[c] + sm[6 + c] * dt
            e = out[4 + c] - pred
            sm[c] = pred + 2.0 * wn * dt * e
            sm[6 + c] += wn * wn * dt * e
        out[4 + c] = sm[c]


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def _mahalanobis3(C, z0, z1, z2):  # type: ignore[no-untyped-def]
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


def memory_size(nb: int, k: int) -> int:
    """Length of the packed memory: state | covariance | work | output."""
    r, c = work_shape(nb, k)
    return state_size(k) + error_size(k) ** 2 + r * c + OUT_SIZE


@njit(inline="always", cache=True)
def _views(ci, mem):  # type: ignore[no-untyped-def]
    """xs, P, work, out inside the packed memory (layout of :func:`memory_size`)."""
    nb, k = ci[0], ci[1]
    N = 15 + 3 * k
    ns = 26 + 6 * k + 12 + 4 * k
    rows = max(nb, 3 + 2 * N + 3 * k + 11) + 1 + k
    cols = max(max(33, N + 3 * k + 2), max(9 * (8 + k), 2 * (3 * k + 2)))
    o = ns
    P = mem[o : o + N * N].reshape((N, N))
    o += N * N
    work = mem[o : o + rows * cols].reshape((rows, cols))
    o += rows * cols
    return mem[0:ns], P, work, mem[o : o + OUT_SIZE]


@njit(cache=True)
def estimator_step(ci, cf, q, dq, gyro, acc, ftf, t, mem):  # type: ignore[no-untyped-def]
    """One sample (see :func:`_step`) on the packed memory ``mem`` (:func:`memory_size`)."""
    xs, P, work, out = _views(ci, mem)
    return _step(ci, cf, q, dq, gyro, acc, ftf, t, xs, P, work, out)


@njit(cache=True)
def run_batch(ci, cf, time, q, dq, gyro, acc, ftf, mem, out, stance, k0, k1):  # type: ignore[no-untyped-def]
    """Samples k0..k1−1; returns −1 or 4 × (first bad sample) + status."""
    k = ci[1]
    st = 15 + 3 * k + 11
    xs, P, work, _ = _views(ci, mem)
    for i in range(k0, k1):
        status = _step(ci, cf, q[i], dq[i], gyro[i], acc[i], ftf[i], time[i], xs, P, work, out[i])
        if status != OK:
            return 4 * i + status
        for j in range(k):
            stance[i, j] = xs[st + 2 * k + j] > 0.5
    return -1
