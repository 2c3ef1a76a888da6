"""The contact-aided invariant EKF of Hartley et al. (IJRR 2020), compiled: state layout,
strapdown propagation (Φ = I + A dt + A² dt²/2, right-invariant error), augmentation with a
new stance foot (ξ_d = ξ_p) and the measurement update (foot positions from the encoders,
H = [0 0 I −I]; the level-ground sole normal). Used by
:mod:`~contact_residuals.base_state.filter_step`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from contact_residuals.base_state.so3 import (
    exp_so3,
    exp_so3_left_jacobian,
    left_jacobian_mul,
    mat_mul,
    mat_mul_t,
    skew_mul_left,
)
from contact_residuals.dynamics import kernels as K

__all__ = [
    "GRAVITY",
    "NPAR",
    "OUT_SIZE",
    "P_GYRO",
    "P_ACC",
    "P_BG",
    "P_BA",
    "P_FOOT",
    "P_KIN",
    "P_TILT",
    "P_ON",
    "P_OFF",
    "P_MU",
    "P_GATE",
    "P_LEVEL",
    "P_DT",
    "P_TILT0",
    "P_V0",
    "P_BG0",
    "P_BA0",
    "P_YAW0",
    "P_P0",
    "P_HAS_YAW",
    "P_YAW",
    "P_HAS_POS",
    "P_POS",
    "P_GATE_TILT",
    "P_WN",
    "P_SLIP",
    "P_SLIP_TAU",
    "P_SLIP_HOLD",
    "P_FOOT_RATE",
    "OK",
    "BAD_SIZE",
    "BAD_VALUE",
    "BAD_TIME",
    "foot_in_imu",
    "state_size",
    "error_size",
    "filter_rows",
    "work_shape",
    "propagate",
    "augment",
    "correct",
    "initialize",
]

GRAVITY = 9.81
NPAR = 31

OUT_SIZE = 13  # quaternion (x, y, z, w) | ω0 (F0) | v0 (F0) | base position (world)


#: indices of the packed parameter vector (par) and the kernels' status codes
P_GYRO, P_ACC, P_BG, P_BA, P_FOOT, P_KIN, P_TILT = 0, 1, 2, 3, 4, 5, 6
P_ON, P_OFF, P_MU, P_GATE, P_LEVEL, P_DT = 7, 8, 9, 10, 11, 12
P_TILT0, P_V0, P_BG0, P_BA0, P_YAW0, P_P0 = 13, 14, 15, 16, 17, 18
P_HAS_YAW, P_YAW, P_HAS_POS, P_POS = 19, 20, 21, 22  # P_POS: 3 values
P_GATE_TILT, P_WN, P_SLIP, P_SLIP_TAU, P_SLIP_HOLD, P_FOOT_RATE = 25, 26, 27, 28, 29, 30
OK, BAD_SIZE, BAD_VALUE, BAD_TIME = 0, 1, 2, 3


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def foot_in_imu(kin, j, s, sd):  # type: ignore[no-untyped-def]
    """s = I_p_F (foot origin in the IMU frame), sd = its velocity relative to I, in I."""
    RI = kin[0, 0:9]
    f = 1 + j
    d0, d1, d2 = kin[f, 9] - kin[0, 9], kin[f, 10] - kin[0, 10], kin[f, 11] - kin[0, 11]
    s[0], s[1], s[2] = K.rot_t(RI, d0, d1, d2)
    c0, c1, c2 = K.cross(kin[0, 12], kin[0, 13], kin[0, 14], d0, d1, d2)
    sd[0], sd[1], sd[2] = K.rot_t(
        RI, kin[f, 15] - kin[0, 15] - c0, kin[f, 16] - kin[0, 16] - c1, kin[f, 17] - kin[0, 17] - c2
    )


def state_size(k: int) -> int:
    return 26 + 6 * k + 12 + 4 * k + 10 * k  # the last 10 k: contact_point.ROLL_STATE k


def error_size(k: int) -> int:
    return 15 + 3 * k


def filter_rows(k: int) -> int:
    """Work rows used by the filter (the kinematics rows follow, see :func:`work_shape`)."""
    return 3 + 2 * error_size(k) + 3 * k + 11


def work_shape(nb: int, k: int) -> tuple[int, int]:
    rows = max(nb, filter_rows(k)) + 1 + k
    return (rows, max(33, error_size(k) + 3 * k + 2, 9 * (8 + k), 2 * (3 * k + 2)))


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def _phi_translation_rows(P, N, G, r, gb, hb, c, dv, ig, ia):  # type: ignore[no-untyped-def]
    """P[r:r+3] += (Φ − I) rows of the velocity (r = 3, gb = 9, hb = 18, c = g dt, dv = 0) or
    position block (r = 6, gb = 27, hb = 36, c = g dt²/2, dv = dt): the [g]× c column on R,
    dv × the velocity rows, G's gyro- and accel-bias blocks."""
    for a in range(3):
        e0 = -c if a == 1 else 0.0
        e1 = c if a == 0 else 0.0
        g0, g1, g2 = G[gb + 3 * a], G[gb + 1 + 3 * a], G[gb + 2 + 3 * a]
        h0, h1, h2 = G[hb + 3 * a], G[hb + 1 + 3 * a], G[hb + 2 + 3 * a]
        for j in range(N):
            P[r + a, j] += (
                dv * P[3 + a, j] + e0 * P[0, j] + e1 * P[1, j]
                + g0 * P[ig, j] + g1 * P[ig + 1, j] + g2 * P[ig + 2, j]
                + h0 * P[ia, j] + h1 * P[ia + 1, j] + h2 * P[ia + 2, j]
            )  # fmt: skip


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def _phi_rows(P, N, G, k, ig, ia, c1, c2, dt):  # type: ignore[no-untyped-def]
    """P ← Φ P in place, row by row: Φ − I is G's blocks (see :func:`propagate`) and the
    state-independent (v, R) = [g]× dt, (p, R) = [g]× dt²/2, (p, v) = I dt with
    g = (0, 0, −g) (c1 = g dt, c2 = g dt²/2). Rows go p, v, R, d: each reads only rows
    not yet updated (the bias rows of Φ are the identity's)."""
    _phi_translation_rows(P, N, G, 6, 27, 36, c2, dt, ig, ia)  # p: reads v before it moves
    _phi_translation_rows(P, N, G, 3, 9, 18, c1, 0.0, ig, ia)
    for blk in range(1 + k):
        r0 = 0 if blk == 0 else 9 + 3 * (blk - 1)
        o = 0 if blk == 0 else 45 + 9 * (blk - 1)
        for a in range(3):
            g0, g1, g2 = G[o + 3 * a], G[o + 3 * a + 1], G[o + 3 * a + 2]
            for j in range(N):
                P[r0 + a, j] += g0 * P[ig, j] + g1 * P[ig + 1, j] + g2 * P[ig + 2, j]


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def propagate(xs, P, k, gyro, dt, par, work):  # type: ignore[no-untyped-def]
    """Hartley's IMU dynamics (mean, exact for constant inputs over dt) and the
    right-invariant error covariance P ← Φ P Φᵀ + Q dt, Φ = I + A dt + A² dt²/2."""
    N = 15 + 3 * k
    ig, ia = 9 + 3 * k, 12 + 3 * k
    xb = 15 + 3 * k
    R = xs[0:9]
    # --- the state-dependent blocks of Φ − I (columns b_g, b_a) before the mean moves,
    # 3×3 row-major in G: (R, b_g) | (v, b_g) | (v, b_a) | (p, b_g) | (p, b_a) | (d_j, b_g)
    G = work[0]
    gz = -GRAVITY
    tmp = work[2, 0:9]
    t2 = work[2, 9:18]
    dt2 = 0.5 * dt * dt
    skew_mul_left(xs[9], xs[10], xs[11], R, tmp)
    skew_mul_left(0.0, 0.0, gz, R, t2)
    for c in range(9):
        G[c] = -R[c] * dt  # (R, b_g) = −R dt
        G[9 + c] = -tmp[c] * dt - t2[c] * dt2  # (v, b_g) = −[v]× R dt − [g]× R dt²/2
        G[18 + c] = -R[c] * dt  # (v, b_a) = −R dt
        G[36 + c] = -R[c] * dt2  # (p, b_a) = −R dt²/2
    skew_mul_left(xs[12], xs[13], xs[14], R, t2)
    for c in range(9):
        G[27 + c] = -t2[c] * dt - tmp[c] * dt2  # (p, b_g) = −[p]× R dt − [v]× R dt²/2
    for j in range(k):
        o = 15 + 3 * j
        skew_mul_left(xs[o], xs[o + 1], xs[o + 2], R, tmp)
        for c in range(9):
            G[45 + 9 * j + c] = -tmp[c] * dt  # (d_j, b_g) = −[d_j]× R dt

    # P ← Φ P Φᵀ in place, by rows only (contiguous, vectorized): T = Φ P, then
    # Φ P Φᵀ = (Φ Tᵀ)ᵀ = Φ Tᵀ (symmetric), so P ← Tᵀ and Φ applied to the rows again
    _phi_rows(P, N, G, k, ig, ia, -gz * dt, -gz * dt2, dt)
    for i in range(N):
        for j in range(i):
            P[i, j], P[j, i] = P[j, i], P[i, j]
    _phi_rows(P, N, G, k, ig, ia, -gz * dt, -gz * dt2, dt)
    for i in range(N):
        for j in range(i):
            P[j, i] = P[i, j]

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
    exp_so3(w0 * dt, w1 * dt, w2 * dt, E)
    Rn = work[2, 9:18]
    mat_mul(R, E, Rn)
    for c in range(9):
        R[c] = Rn[c]


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def augment(xs, P, k, j, s, par):  # type: ignore[no-untyped-def]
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


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def correct(xs, P, k, m, hidx, hval, z, noise, work):  # type: ignore[no-untyped-def]
    """EKF update with a sparse H (≤ 2 entries per row, z ≈ H ξ + ν) and the right-invariant
    correction X ← exp(−ξ̂^∧) X̂, b ← b̂ − ζ̂ (ξ̂ = P Hᵀ S⁻¹ z).

    All products run along rows of P (symmetric): (P Hᵀ)ᵀ row i = Σ H_ic P[c, :], then with
    S = L Lᵀ: Wᵀ = L⁻¹ (P Hᵀ)ᵀ, ξ̂ = W L⁻¹ z and P ← P − W Wᵀ, eight rows of Wᵀ per pass
    over P (zero rows pad m to a multiple of 8).
    """
    N = 15 + 3 * k
    # work rows: Mᵀ then Wᵀ (m × N, zero-padded to mp rows) | S then L (m × m) | y = L⁻¹ z | ξ̂
    mp = 8 * ((m + 7) // 8)
    mo = 3
    so = mo + mp
    yo = so + m
    do = yo + 1
    for i in range(m):
        i0, i1 = int(hidx[i, 0]), int(hidx[i, 1])
        v0, v1 = hval[i, 0], hval[i, 1]
        if i1 >= 0:
            for c in range(N):
                work[mo + i, c] = v0 * P[i0, c] + v1 * P[i1, c]
        else:
            for c in range(N):
                work[mo + i, c] = v0 * P[i0, c]
    for i in range(m):
        i0, i1 = int(hidx[i, 0]), int(hidx[i, 1])
        v0, v1 = hval[i, 0], hval[i, 1]
        for j in range(i + 1):
            s = v0 * work[mo + j, i0] + (v1 * work[mo + j, i1] if i1 >= 0 else 0.0)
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
    # y = L⁻¹ z and Wᵀ = L⁻¹ Mᵀ (forward substitution on whole rows, in place)
    for i in range(m):
        inv = 1.0 / work[so + i, i]
        s = z[i]
        for c in range(i):
            s -= work[so + i, c] * work[yo, c]
        work[yo, i] = s * inv
        for c in range(i):
            lic = work[so + i, c]
            for r in range(N):
                work[mo + i, r] -= lic * work[mo + c, r]
        for r in range(N):
            work[mo + i, r] *= inv
    # ξ̂ = W y ; P ← P − W Wᵀ
    for r in range(N):
        work[do, r] = 0.0
    for i in range(m):
        yi = work[yo, i]
        for r in range(N):
            work[do, r] += yi * work[mo + i, r]
    for i in range(mo + m, mo + mp):
        for c in range(N):
            work[i, c] = 0.0
    for i0 in range(mo, mo + mp, 8):
        i1, i2, i3, i4, i5, i6, i7 = i0 + 1, i0 + 2, i0 + 3, i0 + 4, i0 + 5, i0 + 6, i0 + 7
        for r in range(N):
            w0, w1, w2, w3 = work[i0, r], work[i1, r], work[i2, r], work[i3, r]
            w4, w5, w6, w7 = work[i4, r], work[i5, r], work[i6, r], work[i7, r]
            for c in range(N):
                P[r, c] -= (
                    w0 * work[i0, c] + w1 * work[i1, c] + w2 * work[i2, c] + w3 * work[i3, c]
                    + w4 * work[i4, c] + w5 * work[i5, c] + w6 * work[i6, c] + w7 * work[i7, c]
                )  # fmt: skip
    # X ← exp(−ξ̂^∧) X̂: R ← Exp(−ξ̂_R) R, x ← Exp(−ξ̂_R) x − J_l(−ξ̂_R) ξ̂_x
    f0, f1, f2 = -work[do, 0], -work[do, 1], -work[do, 2]
    E = work[2, 0:9]
    jb, jc = exp_so3_left_jacobian(f0, f1, f2, E)
    Rn = work[2, 9:18]
    mat_mul(E, xs[0:9], Rn)
    for c in range(9):
        xs[c] = Rn[c]
    for blk in range(2 + k):
        o = 9 + 3 * blk
        x0, x1, x2 = K.rot(E, xs[o], xs[o + 1], xs[o + 2])
        j0, j1, j2 = left_jacobian_mul(
            jb, jc, f0, f1, f2, work[do, 3 + 3 * blk], work[do, 4 + 3 * blk], work[do, 5 + 3 * blk]
        )
        xs[o] = x0 - j0
        xs[o + 1] = x1 - j1
        xs[o + 2] = x2 - j2
    xb = 15 + 3 * k
    for c in range(6):
        xs[xb + c] -= work[do, 9 + 3 * k + c]


@njit(cache=True, fastmath=K.FASTMATH)
def initialize(xs, P, k, kin, gyro, acc, par, work):  # type: ignore[no-untyped-def]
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
        exp_so3(a0 / s * ang, a1 / s * ang, 0.0, R)
    else:
        exp_so3(np.pi if u2 < 0 else 0.0, 0.0, 0.0, R)
    # yaw of world_R_0 = R 0_R_Iᵀ
    Rw0 = work[2, 0:9]
    mat_mul_t(R, RI, Rw0)
    psi = np.arctan2(Rw0[3], Rw0[0])
    target = par[P_YAW] if par[P_HAS_YAW] > 0.5 else 0.0
    Ez = work[2, 9:18]
    exp_so3(0.0, 0.0, target - psi, Ez)
    Rn = work[2, 18:27]
    mat_mul(Ez, R, Rn)
    for c in range(9):
        R[c] = Rn[c]
    mat_mul_t(R, RI, Rw0)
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
            foot_in_imu(kin, j, sv, work[2, 0:3])  # sv = s_j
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
        foot_in_imu(kin, j, sv, work[2, 0:3])
        augment(xs, P, k, j, sv, par)
        xs[st + k + j] = xs[st + j]
