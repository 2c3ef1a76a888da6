"""O(n) products for the momentum-based residuals (eq. 11, eq. 16).

The residuals need products, not matrices (DESIGN.md, "Performance notes"). With the
generalized momentum ``p = M ν = [h0; p_j]``, ``h0 = I0c v0 + F q̇`` (total spatial momentum in
F0) and ``p_j = Fᵀ v0 + H q̇``, the momentum of each subtree obeys Newton-Euler, which gives
(with ``h_i`` the momentum of the subtree rooted at body i, in frame i)

    ṗ_i = τ_i + S_iᵀ f_i^c − S_iᵀ (v_i ×* h_i) − (Fᵀ a0_vp)_i        (joints)
    ḣ0  = f_0^c − v0 ×* h0 − I0c a0_vp                               (base)

where ``f^c`` are the external wrenches accumulated up the tree. No acceleration is needed.
The internal momentum of eq. 11 is ``H_fb q̇ = p_j − Fᵀ y`` with ``y = I0c⁻¹ h0``, and its
rate is ``ṗ_j − Ḟᵀ y − Fᵀ I0c⁻¹ (ḣ0 − İ0c y)``; gravity cancels in it. Three passes over
the tree compute everything:

* pass A: velocities v_i, subtree momenta h_i, known external wrenches, the composite
  inertia I0c (from mass, first moment and rotational inertia, 3×3 algebra);
* pass C: the motion of base velocity y with locked joints, and its rate along q̇, which give
  ``Fᵀ y``, ``Ḟᵀ y = [Ṁ [y; 0]]_j`` and ``İ0c y``;
* pass D: ``Fᵀ z`` for ``z = I0c⁻¹ (ḣ0_known − İ0c y)``.

Outputs (``out``, length 3n + 18):
``[H_fb q̇ (n) | Ḣ_fb q̇ − C_fb (n) | h0 (6) | İ0c v0 + Ḟ q̇ − p̂0c (6) | τ̄_c (n) | f̄_sum (6)]``,
the momenta and the integrands of eq. 11 and eq. 16 split into the state-dependent part and
the known contact part: τ̄_c = Σ J_fbᵀ f_F/T (eq. 10) and f̄_sum = Σ 0X*_ref f_F/T (eq. 16),
so that the observer can treat the measured contact wrenches like the motor torques (both
enter τ_m of eq. 7 and 11).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

from contact_residuals.dynamics import kernels as K
from contact_residuals.dynamics.floating_base import GRAVITY

__all__ = ["momentum_terms_kernel", "fixed_base_momentum_kernel", "WORK_COLUMNS"]

Array = NDArray[np.float64]

# work columns (per body row)
C_E = 0  # iE_λ (9)
C_R = 9  # r (3)
C_V = 12  # v_i (6)
C_H = 18  # subtree momentum h_i (6)
C_FK = 24  # subtree known external wrench (6)
C_M = 30  # subtree mass (1)
C_HC = 31  # subtree first moment m c (3)
C_IB = 34  # subtree rotational inertia about the body origin (9)
C_U = 43  # pass C/D motion u_i (6)
C_UD = 49  # its rate (6)
C_K = 55  # pass C/D momentum k_i (6)
C_KD = 61  # its rate (6)
C_VJ = 67  # vJ = S q̇ (6)
WORK_COLUMNS = 73


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def _solve_inertia(m, hx, hy, hz, Ib, a, out):  # type: ignore[no-untyped-def]
    """Solve I0c y = a with I0c = [[Ī, h×], [−h×, m 1]] (Ī about the origin, h = m c)."""
    # A = Ī + h× h× / m is the rotational inertia about the centre of mass (SPD)
    hh = hx * hx + hy * hy + hz * hz
    A00 = Ib[0] + (hx * hx - hh) / m
    A01 = Ib[1] + hx * hy / m
    A02 = Ib[2] + hx * hz / m
    A11 = Ib[4] + (hy * hy - hh) / m
    A12 = Ib[5] + hy * hz / m
    A22 = Ib[8] + (hz * hz - hh) / m
    c0, c1, c2 = K.cross(hx, hy, hz, a[3], a[4], a[5])
    b0 = a[0] - c0 / m
    b1 = a[1] - c1 / m
    b2 = a[2] - c2 / m
    # symmetric 3×3 inverse by cofactors
    k00 = A11 * A22 - A12 * A12
    k01 = A02 * A12 - A01 * A22
    k02 = A01 * A12 - A02 * A11
    k11 = A00 * A22 - A02 * A02
    k12 = A01 * A02 - A00 * A12
    k22 = A00 * A11 - A01 * A01
    det = A00 * k00 + A01 * k01 + A02 * k02
    w0 = (k00 * b0 + k01 * b1 + k02 * b2) / det
    w1 = (k01 * b0 + k11 * b1 + k12 * b2) / det
    w2 = (k02 * b0 + k12 * b1 + k22 * b2) / det
    d0, d1, d2 = K.cross(hx, hy, hz, w0, w1, w2)
    out[0] = w0
    out[1] = w1
    out[2] = w2
    out[3] = (a[3] + d0) / m
    out[4] = (a[4] + d1) / m
    out[5] = (a[5] + d2) / m


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def _bodies_forward(ti, tf, q, dq, v0, ftb, ftX, ftf, ftm, work):  # type: ignore[no-untyped-def]
    """Pass A, forward: joint transforms, velocities v_i (base velocity v0), body momenta
    I_i v_i, the body parameters of the composite inertia and the known wrenches on each body
    (shared by the floating and the fixed-base kernels)."""
    nb = ti.shape[0]
    # ---- pass A, forward: transforms and velocities
    K.store6(work, 0, C_V, v0)
    for i in range(1, nb):
        K.jcalc(ti, tf, i, q[i - 1], work[i, C_E : C_E + 9], work[i, C_R : C_R + 3])
        lam = ti[i, 0]
        E = work[i, C_E : C_E + 9]
        r = work[i, C_R : C_R + 3]
        qd = dq[i - 1]
        vJ = K.joint_motion(tf, i, qd)
        K.store6(work, i, C_VJ, vJ)
        vi = K.add6(K.xmotion(E, r, K.load6(work, lam, C_V)), vJ)
        K.store6(work, i, C_V, vi)
    # ---- pass A, initialise body quantities
    for i in range(nb):
        I = tf[i, K.OFF_I : K.OFF_I + 36]
        K.store6(work, i, C_H, K.inertia_mul(I, K.load6(work, i, C_V)))
        for c in range(6):
            work[i, C_FK + c] = 0.0
        work[i, C_M] = I[21]
        # I[:3, 3:] = (m c)×  →  m c = (I[2,4]... ) read from the skew block
        work[i, C_HC] = I[16]  # (m c)x = I[2, 4]
        work[i, C_HC + 1] = I[5]  # (m c)y = I[0, 5]
        work[i, C_HC + 2] = I[9]  # (m c)z = I[1, 3]
        for a in range(3):
            for b in range(3):
                work[i, C_IB + 3 * a + b] = I[6 * a + b]
    for s in range(ftb.shape[0]):
        b = ftb[s]
        X = ftX[s]
        wr = (ftm[s, 0], ftm[s, 1], ftm[s, 2], ftf[s, 0], ftf[s, 1], ftf[s, 2])
        for a in range(6):
            acc = 0.0
            for c in range(6):
                acc += X[6 * a + c] * wr[c]
            work[b, C_FK + a] += acc


@njit(inline="always", cache=True, fastmath=K.FASTMATH)
def _body_backward(ti, tf, i, n, work, out):  # type: ignore[no-untyped-def]
    """Pass A, backward, body i (children done): p_i = S_iᵀ h_i, the velocity part of ṗ_i
    (−S_iᵀ (v_i ×* h_i)), S_iᵀ of the known wrenches; h_i and the wrenches moved to λ(i)."""
    lam = ti[i, 0]
    E = work[i, C_E : C_E + 9]
    r = work[i, C_R : C_R + 3]
    S = tf[i, 0:6]
    h = K.load6(work, i, C_H)
    fk = K.load6(work, i, C_FK)
    vi = K.load6(work, i, C_V)
    out[i - 1] = K.dot6(S, h)  # p_j
    out[n + i - 1] = -K.dot6(S, K.crf(vi, h))  # ṗ_j without τ, contacts, gravity
    out[2 * n + 12 + i - 1] = K.dot6(S, fk)  # J_0ᵀ f of the known wrenches
    K.store6(work, lam, C_H, K.add6(K.load6(work, lam, C_H), K.xforce_t(E, r, h)))
    K.store6(work, lam, C_FK, K.add6(K.load6(work, lam, C_FK), K.xforce_t(E, r, fk)))


@njit(cache=True, fastmath=K.FASTMATH)
def momentum_terms_kernel(ti, tf, q, dq, w0, vl0, quat, ftb, ftX, ftf, ftm, work, out):  # type: ignore[no-untyped-def]
    """Momenta and residual integrands of eq. 11 and eq. 16 in O(n) (see module docstring).

    Args:
        ti, tf: packed tree (``RobotModel.tree_int``/``tree_float``).
        q, dq: joint positions and velocities (n,).
        w0, vl0: base angular and linear velocity in F0 (3,) each.
        quat: world_R_base quaternion (x, y, z, w).
        ftb: body of each known wrench (k,) int.
        ftX: body_X*_sensor force transform of each known wrench, row-major (k, 36).
        ftf, ftm: known forces and moments (about the sensor origin) in their sensor frames
            (k, 3) each.
        work: scratch (n+1, WORK_COLUMNS).
        out: (3n + 18,) result, see module docstring.
    """
    nb = ti.shape[0]
    n = nb - 1
    if out.shape[0] < 3 * n + 18 or work.shape[0] < nb or work.shape[1] < WORK_COLUMNS:
        raise ValueError("momentum_terms_kernel: out or work too small")
    if q.shape[0] != n or dq.shape[0] != n or ftX.shape[0] != ftb.shape[0]:
        raise ValueError("momentum_terms_kernel: q, dq or F/T arrays do not match the tree")
    g = GRAVITY
    # gravity in F0: a0_vp = −⁰a_g = [0; g world_R_baseᵀ e_z] (Alg. 1, line 1)
    x, y, z, w = quat[0], quat[1], quat[2], quat[3]
    az0 = g * 2 * (x * z - y * w)
    az1 = g * 2 * (y * z + x * w)
    az2 = g * (1 - 2 * (x * x + y * y))

    v0 = (w0[0], w0[1], w0[2], vl0[0], vl0[1], vl0[2])
    _bodies_forward(ti, tf, q, dq, v0, ftb, ftX, ftf, ftm, work)
    # ---- pass A, backward: subtree momenta, known wrenches, composite inertia parameters
    for i in range(nb - 1, 0, -1):
        _body_backward(ti, tf, i, n, work, out)
        lam = ti[i, 0]
        E = work[i, C_E : C_E + 9]
        r = work[i, C_R : C_R + 3]
        # inertia parameters of the subtree, moved to λ: R = Eᵀ, p = r
        m = work[i, C_M]
        Rh0, Rh1, Rh2 = K.rot_t(E, work[i, C_HC], work[i, C_HC + 1], work[i, C_HC + 2])
        work[lam, C_M] += m
        work[lam, C_HC] += Rh0 + m * r[0]
        work[lam, C_HC + 1] += Rh1 + m * r[1]
        work[lam, C_HC + 2] += Rh2 + m * r[2]
        Ib = work[i, C_IB : C_IB + 9]
        # Ī_λ += R Ī Rᵀ − m p×p× − p×(Rh)× − (Rh)×p×  with R = Eᵀ, p = r (parallel axes)
        # first M = Ī E (row-major), then Eᵀ M
        M0 = Ib[0] * E[0] + Ib[1] * E[3] + Ib[2] * E[6]
        M1 = Ib[0] * E[1] + Ib[1] * E[4] + Ib[2] * E[7]
        M2 = Ib[0] * E[2] + Ib[1] * E[5] + Ib[2] * E[8]
        M3 = Ib[3] * E[0] + Ib[4] * E[3] + Ib[5] * E[6]
        M4 = Ib[3] * E[1] + Ib[4] * E[4] + Ib[5] * E[7]
        M5 = Ib[3] * E[2] + Ib[4] * E[5] + Ib[5] * E[8]
        M6 = Ib[6] * E[0] + Ib[7] * E[3] + Ib[8] * E[6]
        M7 = Ib[6] * E[1] + Ib[7] * E[4] + Ib[8] * E[7]
        M8 = Ib[6] * E[2] + Ib[7] * E[5] + Ib[8] * E[8]
        A00 = E[0] * M0 + E[3] * M3 + E[6] * M6
        A01 = E[0] * M1 + E[3] * M4 + E[6] * M7
        A02 = E[0] * M2 + E[3] * M5 + E[6] * M8
        A11 = E[1] * M1 + E[4] * M4 + E[7] * M7
        A12 = E[1] * M2 + E[4] * M5 + E[7] * M8
        A22 = E[2] * M2 + E[5] * M5 + E[8] * M8
        p0, p1, p2 = r[0], r[1], r[2]
        diag = m * (p0 * p0 + p1 * p1 + p2 * p2) + 2.0 * (p0 * Rh0 + p1 * Rh1 + p2 * Rh2)
        B00 = A00 + diag - m * p0 * p0 - 2.0 * p0 * Rh0
        B11 = A11 + diag - m * p1 * p1 - 2.0 * p1 * Rh1
        B22 = A22 + diag - m * p2 * p2 - 2.0 * p2 * Rh2
        B01 = A01 - m * p0 * p1 - p0 * Rh1 - Rh0 * p1
        B02 = A02 - m * p0 * p2 - p0 * Rh2 - Rh0 * p2
        B12 = A12 - m * p1 * p2 - p1 * Rh2 - Rh1 * p2
        Il = work[lam, C_IB : C_IB + 9]
        Il[0] += B00
        Il[1] += B01
        Il[2] += B02
        Il[3] += B01
        Il[4] += B11
        Il[5] += B12
        Il[6] += B02
        Il[7] += B12
        Il[8] += B22
    # ---- base
    h0 = K.load6(work, 0, C_H)
    fk0 = K.load6(work, 0, C_FK)
    b0 = K.scale6(K.crf(v0, h0), -1.0)  # ḣ0 without contacts and gravity
    m0 = work[0, C_M]
    hx, hy, hz = work[0, C_HC], work[0, C_HC + 1], work[0, C_HC + 2]
    Ib0 = work[0, C_IB : C_IB + 9]
    gx, gy, gz = K.cross(hx, hy, hz, az0, az1, az2)
    # β_ext = ḣ0 known = b0 − I0c a0_vp,  I0c [0; a] = [h × a; m a]
    out[2 * n + 6] = b0[0] - gx
    out[2 * n + 7] = b0[1] - gy
    out[2 * n + 8] = b0[2] - gz
    out[2 * n + 9] = b0[3] - m0 * az0
    out[2 * n + 10] = b0[4] - m0 * az1
    out[2 * n + 11] = b0[5] - m0 * az2
    for c in range(6):
        out[2 * n + c] = h0[c]
        out[3 * n + 12 + c] = fk0[c]  # f̄_sum
    # y = I0c⁻¹ h0 (stored in work[0, C_U])
    _solve_inertia(m0, hx, hy, hz, Ib0, h0, work[0, C_U : C_U + 6])
    # ---- pass C: motion with base velocity y and locked joints, and its rate
    for c in range(6):
        work[0, C_UD + c] = 0.0
    for i in range(1, nb):
        lam = ti[i, 0]
        E = work[i, C_E : C_E + 9]
        r = work[i, C_R : C_R + 3]
        u = K.xmotion(E, r, K.load6(work, lam, C_U))
        vJ = K.load6(work, i, C_VJ)
        ud = K.add6(K.xmotion(E, r, K.load6(work, lam, C_UD)), K.scale6(K.crm(vJ, u), -1.0))
        K.store6(work, i, C_U, u)
        K.store6(work, i, C_UD, ud)
        I = tf[i, K.OFF_I : K.OFF_I + 36]
        K.store6(work, i, C_K, K.inertia_mul(I, u))
        K.store6(work, i, C_KD, K.inertia_mul(I, ud))
    I0 = tf[0, K.OFF_I : K.OFF_I + 36]
    K.store6(work, 0, C_K, K.inertia_mul(I0, K.load6(work, 0, C_U)))
    K.store6(work, 0, C_KD, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    for i in range(nb - 1, 0, -1):
        lam = ti[i, 0]
        E = work[i, C_E : C_E + 9]
        r = work[i, C_R : C_R + 3]
        S = tf[i, 0:6]
        k = K.load6(work, i, C_K)
        kd = K.load6(work, i, C_KD)
        out[i - 1] -= K.dot6(S, k)  # − Fᵀ y
        out[n + i - 1] -= K.dot6(S, kd)  # − Ḟᵀ y
        vJ = K.load6(work, i, C_VJ)
        K.store6(work, lam, C_K, K.add6(K.load6(work, lam, C_K), K.xforce_t(E, r, k)))
        kd_up = K.xforce_t(E, r, K.add6(kd, K.crf(vJ, k)))  # Xᵀ k̇ + Ẋᵀ k, Ẋᵀ = Xᵀ (vJ ×*)
        K.store6(work, lam, C_KD, K.add6(K.load6(work, lam, C_KD), kd_up))
    # z = I0c⁻¹ (b0 − İ0c y) (İ0c y = k̇_0) and z_c = I0c⁻¹ f̄_sum
    kd0 = K.load6(work, 0, C_KD)
    K.store6(work, 0, C_KD, K.add6(b0, K.scale6(kd0, -1.0)))  # scratch
    _solve_inertia(m0, hx, hy, hz, Ib0, work[0, C_KD : C_KD + 6], work[0, C_U : C_U + 6])
    _solve_inertia(m0, hx, hy, hz, Ib0, work[0, C_FK : C_FK + 6], work[0, C_UD : C_UD + 6])
    # ---- pass D: Fᵀ z and Fᵀ z_c (two locked-joint motions at once)
    for i in range(1, nb):
        lam = ti[i, 0]
        E = work[i, C_E : C_E + 9]
        r = work[i, C_R : C_R + 3]
        u = K.xmotion(E, r, K.load6(work, lam, C_U))
        uc = K.xmotion(E, r, K.load6(work, lam, C_UD))
        K.store6(work, i, C_U, u)
        K.store6(work, i, C_UD, uc)
        I = tf[i, K.OFF_I : K.OFF_I + 36]
        K.store6(work, i, C_K, K.inertia_mul(I, u))
        K.store6(work, i, C_KD, K.inertia_mul(I, uc))
    K.store6(work, 0, C_K, K.inertia_mul(I0, K.load6(work, 0, C_U)))
    K.store6(work, 0, C_KD, K.inertia_mul(I0, K.load6(work, 0, C_UD)))
    for i in range(nb - 1, 0, -1):
        lam = ti[i, 0]
        E = work[i, C_E : C_E + 9]
        r = work[i, C_R : C_R + 3]
        S = tf[i, 0:6]
        k = K.load6(work, i, C_K)
        kc = K.load6(work, i, C_KD)
        out[n + i - 1] -= K.dot6(S, k)
        out[2 * n + 12 + i - 1] -= K.dot6(S, kc)  # τ̄_c = J_0ᵀ f − Fᵀ I0c⁻¹ f̄_sum (eq. 10)
        K.store6(work, lam, C_K, K.add6(K.load6(work, lam, C_K), K.xforce_t(E, r, k)))
        K.store6(work, lam, C_KD, K.add6(K.load6(work, lam, C_KD), K.xforce_t(E, r, kc)))


@njit(cache=True, fastmath=K.FASTMATH)
def fixed_base_momentum_kernel(ti, tf, q, dq, w0, vl0, quat, ftb, ftX, ftf, ftm, work, out):  # type: ignore[no-untyped-def]
    """Momentum and integrand of the classical residual (eq. 7) on a fixed base, in O(n).

    The base (body 0, frame F0) is held still by its mount, so v0 = 0 and the joint rows of
    the floating recursion are the fixed-base ones: ``p = M q̇ = [S_iᵀ h_i]`` (h_i the subtree
    momentum) and ``β = Cᵀ q̇ − g = [−S_iᵀ (v_i ×* h_i) − S_iᵀ I_i^c a_g,i]`` (De Luca's
    observer, ``ṗ = τ + Cᵀ q̇ − g + τ_ext`` as ``Ṁ = C + Cᵀ``), computed by the same pass A as
    :func:`momentum_terms_kernel` plus one locked-joint pass that carries the gravity
    acceleration ``a0_vp = [0; g world_R_baseᵀ e_z]`` out along the tree (``k_i = I_i u_i``
    summed back, so ``S_iᵀ I_i^c u_i`` without forming I^c). No matrix, no acceleration.

    Args:
        ti, tf, q, dq, ftb, ftX, ftf, ftm, work: as :func:`momentum_terms_kernel`.
        w0, vl0: ignored (the base does not move); kept so both kernels share a signature.
        quat: world_R_base of the mount, (x, y, z, w) (identity: F0 = world).
        out: (3n + 18,) in the layout of :func:`momentum_terms_kernel`:
            ``[M q̇ (n) | Cᵀ q̇ − g (n) | 0 (6) | 0 (6) | τ̄_c = Σ Jᵀ f_known (n) | 0 (6)]``;
            the base channels are zero (the mount absorbs every wrench on the base).
    """
    nb = ti.shape[0]
    n = nb - 1
    if out.shape[0] < 3 * n + 18 or work.shape[0] < nb or work.shape[1] < WORK_COLUMNS:
        raise ValueError("fixed_base_momentum_kernel: out or work too small")
    if q.shape[0] != n or dq.shape[0] != n or ftX.shape[0] != ftb.shape[0]:
        raise ValueError("fixed_base_momentum_kernel: q, dq or F/T arrays do not match the tree")
    g = GRAVITY
    x, y, z, w = quat[0], quat[1], quat[2], quat[3]
    zero = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    _bodies_forward(ti, tf, q, dq, zero, ftb, ftX, ftf, ftm, work)
    for i in range(nb - 1, 0, -1):
        _body_backward(ti, tf, i, n, work, out)
    for c in range(6):
        out[2 * n + c] = 0.0
        out[2 * n + 6 + c] = 0.0
        out[3 * n + 12 + c] = 0.0
    # gravity: u_i = iX_λ u_λ from u_0 = a0_vp, k_i = I_i u_i summed over the subtree
    u0 = (
        0.0,
        0.0,
        0.0,
        g * 2 * (x * z - y * w),
        g * 2 * (y * z + x * w),
        g * (1 - 2 * (x * x + y * y)),
    )
    K.store6(work, 0, C_U, u0)
    for i in range(1, nb):
        lam = ti[i, 0]
        E = work[i, C_E : C_E + 9]
        r = work[i, C_R : C_R + 3]
        u = K.xmotion(E, r, K.load6(work, lam, C_U))
        K.store6(work, i, C_U, u)
        K.store6(work, i, C_K, K.inertia_mul(tf[i, K.OFF_I : K.OFF_I + 36], u))
    for i in range(nb - 1, 0, -1):
        lam = ti[i, 0]
        E = work[i, C_E : C_E + 9]
        r = work[i, C_R : C_R + 3]
        k = K.load6(work, i, C_K)
        out[n + i - 1] -= K.dot6(tf[i, 0:6], k)  # − g_i
        if lam > 0:
            K.store6(work, lam, C_K, K.add6(K.load6(work, lam, C_K), K.xforce_t(E, r, k)))
