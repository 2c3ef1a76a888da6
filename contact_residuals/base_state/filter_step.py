"""Compiled right-invariant EKF step of :class:`BaseStateEstimator` (private).

Group state X ∈ SE_{2+K}(3) of the IMU frame I (Hartley et al., IJRR 2020):
world_R_I (R), velocity v and position p of I's origin, and the K foot (F/T frame) origins
d_k, all in the world frame, plus the gyro and accelerometer biases b_g, b_a. Error
ξ = [ξ_R, ξ_v, ξ_p, ξ_d1..ξ_dK] of the right-invariant η = X̂ X⁻¹ ≈ I + ξ^∧ and
ζ = b̂ − b, N = 15 + 3K in all.

Layouts (offsets in the Python wrapper; ci and cf head the packed memory, :func:`pack_memory`):
  ci: [nb, K, nchain, ti (2 nb), chain, frame bodies (1 + K)]
  cf: [tf (54 nb), frame R (9 (1+K)), frame p (3 (1+K)), parameters (NPAR)]
  xs: [R (9) | v | p | d (3K) | b_g | b_a | t_prev | initialized | a_prev (3) |
       stance (K) | anchored (K) | used (K) | smoothed ω0, v0 (6) | their rates (6) |
       low-passed foot innovations (3K) | slip hold counters (K) |
       rolling state (ROLL_STATE K, :mod:`.contact_point`)]
  cf's tail after the parameters: ROLL_PARAMETERS (:mod:`.contact_point`)
"""

from __future__ import annotations

import numpy as np
from numba import njit, types
from numba.core import cgutils
from numba.core.imputils import impl_ret_borrowed
from numba.extending import intrinsic
from numba.np.arrayobj import make_array, populate_array
from numpy.typing import NDArray

from contact_residuals.base_state.contact_point import (
    R_WN_ROLL,
    R_WN_V,
    ROLL_PARAMETERS,
    ROLL_STATE,
    contact_points,
    countdown,
    follow_contact_points,
    rolling_update,
)
from contact_residuals.base_state.inekf import (
    BAD_SIZE,
    BAD_TIME,
    BAD_VALUE,
    NPAR,
    OK,
    OUT_SIZE,
    P_DT,
    P_FOOT_RATE,
    P_GATE,
    P_GATE_TILT,
    P_GYRO,
    P_KIN,
    P_LEVEL,
    P_MU,
    P_OFF,
    P_ON,
    P_SLIP,
    P_SLIP_HOLD,
    P_SLIP_TAU,
    P_TILT,
    P_WN,
    augment,
    correct,
    error_size,
    foot_in_imu,
    initialize,
    propagate,
    state_size,
    work_shape,
)
from contact_residuals.base_state.kinematics import frame_kinematics
from contact_residuals.base_state.so3 import mahalanobis3, mat_mul_t, rotation_to_quaternion
from contact_residuals.base_state.stance import stance_step
from contact_residuals.dynamics import kernels as K

__all__ = [
    "memory_size",
    "pack_memory",
    "constants_size",
    "estimator_step",
    "run_batch",
    "matrix_view",
    "track_output",
]


@intrinsic
def matrix_view(typingctx, a, rows, cols):  # type: ignore[no-untyped-def]
    """``a[: rows * cols].reshape((rows, cols))`` without numba's run-time reshape call
    (≈ 25 ns each, eight per step), for compiled code only.

    Args:
        a: (≥ rows × cols,) C-contiguous 1-D array; the caller guarantees its length (not
            checked: the packed layouts fix the sizes).
        rows, cols: integers.

    Returns:
        (rows, cols) C-contiguous view of a (shares its memory).
    """
    if not (
        isinstance(a, types.Array)
        and a.ndim == 1
        and a.layout == "C"
        and isinstance(rows, types.Integer)
        and isinstance(cols, types.Integer)
    ):
        return None
    sig = types.Array(a.dtype, 2, "C")(a, rows, cols)

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        src = make_array(sig.args[0])(context, builder, args[0])
        dst = make_array(sig.return_type)(context, builder)
        r = context.cast(builder, args[1], sig.args[1], types.intp)
        c = context.cast(builder, args[2], sig.args[2], types.intp)
        itemsize = src.itemsize
        populate_array(
            dst,
            data=src.data,
            shape=cgutils.pack_array(builder, [r, c]),
            strides=cgutils.pack_array(builder, [builder.mul(c, itemsize), itemsize]),
            itemsize=itemsize,
            meminfo=src.meminfo,
            parent=src.parent,
        )
        return impl_ret_borrowed(context, builder, sig.return_type, dst._getvalue())

    return sig, codegen


# parameter indices (tail of cf)


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def _outputs(xs, kin, gyro, k, scratch, out):  # type: ignore[no-untyped-def]
    """Base state from the IMU-frame state and the kinematics (DESIGN.md conventions)."""
    xb = 15 + 3 * k
    R = xs[0:9]
    RI = kin[0, 0:9]
    Rw0 = scratch
    mat_mul_t(R, RI, Rw0)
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


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def _step(ci, cf, q, dq, gyro, acc, ftf, ftm, t, xs, P, work, out):  # type: ignore[no-untyped-def]
    """One sample of the contact-aided right-invariant EKF.

    Args:
        ci, cf: packed constants; q, dq: (n,); gyro, acc: (3,) IMU frame; ftf, ftm: (K, 3)
            F/T forces and moments in the sensor frames; t: timestamp (NaN: nominal dt).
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
    if ftf.shape[0] != k or ftf.shape[1] != 3 or ftm.shape[0] != k or ftm.shape[1] != 3:
        return BAD_SIZE
    for j in range(n):
        if not (np.isfinite(q[j]) and np.isfinite(dq[j])):
            return BAD_VALUE
    for c in range(3):
        if not (np.isfinite(gyro[c]) and np.isfinite(acc[c])):
            return BAD_VALUE
        for j in range(k):
            if not (np.isfinite(ftf[j, c]) and np.isfinite(ftm[j, c])):
                return BAD_VALUE
    o = 3
    ti = matrix_view(ci[o : o + 2 * nb], nb, 2)
    o += 2 * nb
    chain = ci[o : o + nch]
    o += nch
    fbody = ci[o : o + 1 + k]
    tf = matrix_view(cf[: 54 * nb], nb, 54)
    o = 54 * nb
    fR = matrix_view(cf[o : o + 9 * (1 + k)], 1 + k, 9)
    o += 9 * (1 + k)
    fp = matrix_view(cf[o : o + 3 * (1 + k)], 1 + k, 3)
    o += 3 * (1 + k)
    par = cf[o : o + NPAR]
    rp = cf[o + NPAR : o + NPAR + ROLL_PARAMETERS]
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
    ro = 38 + 10 * k  # rolling state after the filter's (layout above)
    rs = xs[ro : ro + ROLL_STATE * k]
    contact_points(kin, ftf, ftm, k, rp, rs)  # foot rows: F/T origin -> contact point
    # stance (hysteresis on the F/T normal force, friction cone)
    for j in range(k):
        was = xs[st + j] > 0.5
        now = stance_step(was, ftf[j, 0], ftf[j, 1], ftf[j, 2], par[P_ON], par[P_OFF], par[P_MU])
        xs[st + j] = 1.0 if now else 0.0
        if not now:
            xs[st + k + j] = 0.0  # anchor lost
            xs[st + 6 * k + 12 + j] = 0.0  # a lift-off ends a slip's hold: the next
            # touch-down is a new contact (a hold left running would skip its first 0.1 s)
        xs[st + 2 * k + j] = 0.0
    follow_contact_points(xs, kin, k, st + k, rs)
    rolling_update(xs, kin, gyro, k, dt, rp, rs, st)
    if xs[xb + 7] < 0.5:
        initialize(xs, P, k, kin, gyro, acc, par, work)
        xs[xb + 7] = 1.0
    else:
        propagate(xs, P, k, gyro, dt, par, work)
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
        nlevel = 0  # flat (not rolling) fused feet
        # pass 1: innovation, χ² value and low-passed innovation of each anchored stance foot
        zk = work[1, 0 : 3 * k]  # innovations (3 per foot)
        m2k = work[1, 3 * k : 4 * k]  # their χ² values (-1: not a candidate this sample)
        trk = work[1, 4 * k : 5 * k]  # the traces of their covariances
        al = 1.0 - np.exp(-dt / par[P_SLIP_TAU])  # exact first-order low-pass for any dt
        ref = -1  # the most loaded candidate: the reference of the relative slip tests
        ncand = 0
        for j in range(k):
            m2k[j] = -1.0
            if xs[st + j] < 0.5:
                continue
            foot_in_imu(kin, j, s, sd)
            zf = xs[st + 3 * k + 12 + 3 * j : st + 3 * k + 15 + 3 * j]
            hold = st + 6 * k + 12 + j
            if xs[hold] > 0.0:  # slipped recently: not used, re-anchored once at rest
                xs[hold] = countdown(xs[hold], dt)
                continue
            if xs[st + k + j] < 0.5:
                augment(xs, P, k, j, s, par)
                xs[st + k + j] = 1.0
                zf[0], zf[1], zf[2] = 0.0, 0.0, 0.0
                continue
            e = 9 + 3 * j
            o = 15 + 3 * j
            r0, r1, r2 = K.rot(R, s[0], s[1], s[2])
            z0 = r0 + xs[12] - xs[o]
            z1 = r1 + xs[13] - xs[o + 1]
            z2 = r2 + xs[14] - xs[o + 2]
            zk[3 * j], zk[3 * j + 1], zk[3 * j + 2] = z0, z1, z2
            C = work[2, 24:33]
            for a in range(3):
                for b in range(3):
                    C[3 * a + b] = (
                        P[6 + a, 6 + b] - P[6 + a, e + b] - P[e + a, 6 + b] + P[e + a, e + b]
                    )
                C[4 * a] += sk
            m2k[j] = mahalanobis3(C, z0, z1, z2)
            trk[j] = C[0] + C[4] + C[8]
            zf[0] += al * (z0 - zf[0])
            zf[1] += al * (z1 - zf[1])
            zf[2] += al * (z2 - zf[2])
            ncand += 1
            if ref < 0 or ftf[j, 2] > ftf[ref, 2]:
                ref = j
        # pass 2: slip tests, then the rows of the feet that pass. The innovation holds the
        # base's own prediction error (common to every stance foot: a gap in the IMU samples
        # with the accelerometer held, a bias) besides a foot's motion. Two loaded feet do
        # not slip the same way unless the robot slides, so with two or more candidates a
        # foot is tested against the most loaded one (the base's error cancels; the least
        # likely to slip is the reference, which is kept): χ² of z_j − z_ref with the
        # covariance of d_j − d_ref and 2 σ_kin², drift of their low-passed difference. A
        # foot alone is tested on its own innovation.
        for j in range(k):
            if m2k[j] < 0.0:
                continue
            zf = xs[st + 3 * k + 12 + 3 * j : st + 3 * k + 15 + 3 * j]
            hold = st + 6 * k + 12 + j
            e = 9 + 3 * j
            z0, z1, z2 = zk[3 * j], zk[3 * j + 1], zk[3 * j + 2]
            if ncand >= 2 and j != ref:
                er = 9 + 3 * ref
                C = work[2, 24:33]
                for a in range(3):
                    for b in range(3):
                        C[3 * a + b] = (
                            P[e + a, e + b] - P[e + a, er + b] - P[er + a, e + b]
                            + P[er + a, er + b]
                        )  # fmt: skip
                    C[4 * a] += 2.0 * sk
                zr = xs[st + 3 * k + 12 + 3 * ref : st + 3 * k + 15 + 3 * ref]
                m2 = mahalanobis3(C, z0 - zk[3 * ref], z1 - zk[3 * ref + 1], z2 - zk[3 * ref + 2])
                f0, f1, f2 = zf[0] - zr[0], zf[1] - zr[1], zf[2] - zr[2]
                tr_kin = 6.0 * sk
                tr = C[0] + C[4] + C[8] - tr_kin
            elif ncand >= 2:
                m2, f0, f1, f2, tr, tr_kin = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0  # the reference
            else:
                m2, f0, f1, f2 = m2k[j], zf[0], zf[1], zf[2]
                tr_kin = 3.0 * sk
                tr = trk[j] - tr_kin
            # the drift limit: the slip threshold, or what the innovation's own covariance
            # leaves in its low-pass, the same χ² level as the gate: the state's part (a
            # slowly varying error, passed whole) and the encoders' (white: × α / (2 − α)).
            # At 1 kHz the threshold governs; at 100 Hz the base's prediction error between
            # samples alone moves a lone stance foot's innovation by more than 1.5 mm.
            var = max(tr, 0.0) + tr_kin * al / (2.0 - al)
            lim2 = max(par[P_SLIP] * par[P_SLIP], par[P_GATE] / 3.0 * var)
            drift2 = f0 * f0 + f1 * f1 + f2 * f2
            if m2 > par[P_GATE] or drift2 > lim2:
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
            if rs[ROLL_STATE * j + 8] > 0.0:  # rolling: its sole is not level
                continue
            nlevel += 1
            c0, c1, c2 = K.rot_t(kin[0, 0:9], kin[1 + j, 2], kin[1 + j, 5], kin[1 + j, 8])
            u0 += c0
            u1 += c1
            u2 += c2
        if nlevel > 0 and par[P_LEVEL] > 0.5:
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
                nlevel = 0
        if nlevel > 0 and par[P_LEVEL] > 0.5:
            # R ū − e_z ≈ ξ_R × e_z = (ξ_R,y, −ξ_R,x, 0)
            hidx_f[2 * m], hidx_f[2 * m + 1], hval[2 * m], hval[2 * m + 1] = 1, -1, 1.0, 0.0
            z[m], noise[m] = n0, st2
            m += 1
            hidx_f[2 * m], hidx_f[2 * m + 1], hval[2 * m], hval[2 * m + 1] = 0, -1, -1.0, 0.0
            z[m], noise[m] = n1, st2
            m += 1
        if m > 0:
            hidx = matrix_view(hidx_f, m, 2)
            correct(xs, P, k, m, hidx, matrix_view(hval, m, 2), z, noise, work)
    for c in range(3):
        xs[xb + 8 + c] = acc[c]
    first = xs[xb + 7] < 1.5
    xs[xb + 6] = t
    xs[xb + 7] = 2.0
    _outputs(xs, kin, gyro, k, work[2, 0:9], out)
    if par[P_LEVEL] > 0.5:
        _fuse_foot_rates(xs, kin, k, st, par, rs, out)
    wn, wn_v = par[P_WN], rp[R_WN_V]
    for j in range(
        k
    ):  # a rocking robot's base (a foot rolling or off) moves fast: quicker trackers
        if xs[st + j] < 0.5 or rs[ROLL_STATE * j + 8] > 0.0:
            wn *= rp[R_WN_ROLL]
            wn_v *= rp[R_WN_ROLL]
            break
    track_output(xs[st + 3 * k : st + 3 * k + 12], out, dt, wn, wn_v, first)
    return OK


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def _fuse_foot_rates(xs, kin, k, st, par, rs, out):  # type: ignore[no-untyped-def]
    """ω0 = −(angular velocity of a flat stance foot relative to F0), from the encoders,
    fused with the gyro's ω0 by inverse variances: σ_foot² = 2 σ_dq² per axis plus the
    square of the foot's own low-passed world tilt rate (:mod:`.contact_point`; a foot turning
    in a compliant floor is not still: in MuJoCo, the feet of a pushed Talos turn at 4-15
    mrad/s while its base does at 15-35, ≤ 1 mrad/s standing); a foot whose rate disagrees by
    more than 3σ or that rolls is left out."""
    vg = par[P_GYRO] * par[P_GYRO]
    vk0 = par[P_FOOT_RATE] * par[P_FOOT_RATE]
    s0, s1, s2 = out[4], out[5], out[6]
    wsum = 1.0
    for j in range(k):
        o = ROLL_STATE * j
        if xs[st + 2 * k + j] < 0.5 or rs[o + 8] > 0.0:
            continue
        vk = vk0 + rs[o + 6] * rs[o + 6] + rs[o + 7] * rs[o + 7]
        lim = 9.0 * (vg + vk)
        r = vg / vk  # weight of this foot relative to the gyro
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
def track_output(sm, out, dt, wn, wn_v, first):  # type: ignore[no-untyped-def]
    """Critically damped α-β tracker (constant-rate model) on ω0 (out[4:7], natural
    frequency ``wn``) and v0 (out[7:10], ``wn_v``; ≤ 0: channel not smoothed): the gyro's
    white noise is not passed on to the momenta the residuals differentiate.

    x̂ = x + r dt, e = u − x̂, x ← x̂ + α e, r ← r + β e / dt, with the gains that put both
    poles of the step exactly at e^{−ω_n dt} (the critically damped continuous tracker's
    s = −ω_n, sampled): α = 1 − e^{−2 ω_n dt}, β = (1 − e^{−ω_n dt})², in (0, 1) at any
    dt, so stable and the same filter at any rate and across gaps. The first-order gains
    α = 2 ω_n dt, β = ω_n² dt² it replaces diverge once 2 ω_n dt > 2 (the 8 Hz tracker at
    100 Hz with the rolling factor, or after a 27 ms gap), and at 1 kHz ran faster than
    ω_n (poles at 0.82 and 1.29 ω_n for ω_n dt = 0.05, 0.72 and 1.66 ω_n for 0.15).
    """
    for c in range(6):
        w = wn if c < 3 else wn_v
        if w <= 0.0:
            continue
        if first:
            sm[c] = out[4 + c]
            sm[6 + c] = 0.0
        else:
            ex = np.exp(-w * dt)
            pred = sm[c] + sm[6 + c] * dt
            e = out[4 + c] - pred
            sm[c] = pred + (1.0 - ex * ex) * e
            sm[6 + c] += (1.0 - ex) * (1.0 - ex) / dt * e
        out[4 + c] = sm[c]


def memory_size(nb: int, k: int, nconst: int = 0) -> int:
    """Length of the packed memory: constants (``nconst`` floats) | state | covariance |
    work | output."""
    r, c = work_shape(nb, k)
    return nconst + state_size(k) + error_size(k) ** 2 + r * c + OUT_SIZE


def pack_memory(ci: NDArray[np.int64], cf: NDArray[np.float64]) -> NDArray[np.float64]:
    """The packed memory of one estimator: ci (int64 bit patterns) | cf | zeroed state,
    covariance, work and output (layout of :func:`memory_size`): the step's only
    constant-and-state argument (each array argument of a compiled call costs ≈ 0.07 µs)."""
    nb, k = int(ci[0]), int(ci[1])
    if ci.shape[0] != _ci_size(nb, k, int(ci[2])) or cf.shape[0] != _cf_size(nb, k):
        raise ValueError("ci, cf do not match the packed layouts")
    nc = ci.shape[0] + cf.shape[0]
    mem = np.zeros(memory_size(nb, k, nc))
    mem[: ci.shape[0]].view(np.int64)[:] = ci
    mem[ci.shape[0] : nc] = cf
    return mem


def constants_size(mem: NDArray[np.float64]) -> int:
    """Floats taken by ci and cf at the head of a :func:`pack_memory` array."""
    hdr = mem[0:3].view(np.int64)
    nb, k, nch = int(hdr[0]), int(hdr[1]), int(hdr[2])
    return _ci_size(nb, k, nch) + _cf_size(nb, k)


@njit(inline="always", cache=True)
def _ci_size(nb, k, nch):  # type: ignore[no-untyped-def]
    return 3 + 2 * nb + nch + 1 + k


@njit(inline="always", cache=True)
def _cf_size(nb, k):  # type: ignore[no-untyped-def]
    return 54 * nb + 12 * (1 + k) + NPAR + ROLL_PARAMETERS


@njit(inline="always", cache=True)
def _views(mem):  # type: ignore[no-untyped-def]
    """ci, cf, xs, P, work, out inside the packed memory (layout of :func:`pack_memory`)."""
    hdr = mem[0:3].view(np.int64)
    nb, k = hdr[0], hdr[1]
    nci = _ci_size(nb, k, hdr[2])
    o = nci + _cf_size(nb, k)
    ci = mem[0:nci].view(np.int64)
    cf = mem[nci:o]
    N = 15 + 3 * k
    ns = 26 + 6 * k + 12 + 4 * k + ROLL_STATE * k
    rows = max(nb, 3 + 2 * N + 3 * k + 11) + 1 + k
    cols = max(max(33, N + 3 * k + 2), max(9 * (8 + k), 2 * (3 * k + 2)))
    xs = mem[o : o + ns]
    o += ns
    P = matrix_view(mem[o : o + N * N], N, N)
    o += N * N
    work = matrix_view(mem[o : o + rows * cols], rows, cols)
    o += rows * cols
    return ci, cf, xs, P, work, mem[o : o + OUT_SIZE]


# The kernels of a step are inlined into these two entry points (a compiled call increfs and
# decrefs every array argument); inlined code takes its caller's flags, hence FASTMATH here.
@njit(cache=True, fastmath=K.FASTMATH)
def estimator_step(q, dq, gyro, acc, ftf, ftm, t, mem):  # type: ignore[no-untyped-def]
    """One sample (see :func:`_step`) on the packed memory ``mem`` (:func:`pack_memory`)."""
    ci, cf, xs, P, work, out = _views(mem)
    return _step(ci, cf, q, dq, gyro, acc, ftf, ftm, t, xs, P, work, out)


@njit(cache=True, fastmath=K.FASTMATH)
def run_batch(time, q, dq, gyro, acc, ftf, ftm, mem, out, stance, k0, k1):  # type: ignore[no-untyped-def]
    """Samples k0..k1−1; returns −1 or 4 × (first bad sample) + status."""
    ci, cf, xs, P, work, _ = _views(mem)
    k = ci[1]
    st = 15 + 3 * k + 11
    for i in range(k0, k1):
        status = _step(
            ci, cf, q[i], dq[i], gyro[i], acc[i], ftf[i], ftm[i], time[i], xs, P, work, out[i]
        )
        if status != OK:
            return 4 * i + status
        for j in range(k):
            stance[i, j] = xs[st + 2 * k + j] > 0.5
    return -1
