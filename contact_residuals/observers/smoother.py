"""Two-sided (offline) estimates of the Kalman observers' states: a Rauch-Tung-Striebel smoother.

The causal estimate d̂_k|k of :mod:`~contact_residuals.observers.jump_filter` uses the samples
≤ k, as a controller needs. A recorded log is analysed after the fact: the best estimate of
the contact at sample k given the whole log is the fixed-interval smoothed ``d̂_k|N`` of the
same linear-Gaussian model, per channel c of the momentum (n joints, then [moment; force]
in F0), state ``x = [p, d, ḋ]``:

    x_k = A x_k−1 + [dt ū_k, 0, 0] + w_k,   y_k = p_k + v_k,
    A = [[1, dt, dt²/2], [0, 1, dt], [0, 0, 1]],   Cov w_k = Q + V_c e_d e_dᵀ · [k ∈ J],

``Var v = R = σ_p²``, Q = diag((dt σ_u)², q_d, q_s) (the designed filter's noise rows), y_k
the measured momentum and ū_k the input rate that the online filter used at sample k. The
contact onsets and releases that the online GLR declared (onset θ̂, its first effect on
``p_θ̂``, so the jump enters the transition to sample ``θ̂ − 1``: the set J) are jumps of d
with the design's prior variance ``V_c = (F_ref lever_c)²``: across them the smoother does
not average (the d row of the RTS gain vanishes), so a step stays a step. The start is the
online filter's warm start: ``x̂_0 = [y_0, 0, 0]``, covariance the steady a posteriori one
plus R on p and ``start_prior · V_c`` on d.

The pass is the modified Bryson-Frazier form of the RTS smoother (Bierman 1977): forward,
the time-varying Kalman filter (innovation e_k, variance S_k, gain K_k); backward, the adjoint

    λ̂_k = Aᵀ λ_k+1,   x̂_k|N = x̂_k|k + P_k|k λ̂_k,   λ_k = Cᵀ e_k / S_k + (I − K_k C)ᵀ λ̂_k

(Λ likewise for the smoothed covariance ``P_k|N = P_k|k − P_k|k Λ̂_k P_k|k``), which divides
only by the scalar S_k (no 3×3 inverse of a badly scaled covariance). Memory: the forward
pass keeps the filter's state at every ``BLOCK``-th sample only; the backward pass recomputes
one block at a time into a fixed buffer (O(BLOCK m)), so a 10-minute log costs the
(T, m) inputs and outputs and no (T, m, 3, 3) covariances. Kernels are numba, no allocation
inside the loops.

:class:`FixedLagSmoother` runs the same pass over a sliding window for streams (bags read in
chunks): every sample is released once at least ``lag`` samples after it are known, with the
filter state at the window's start carried over, so memory is bounded by lag + one chunk.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from contact_residuals.errors import ContactResidualsError
from contact_residuals.observers.jump_filter import JumpFilterDesign, steady_state

__all__ = [
    "BLOCK",
    "SmootherModel",
    "rts_smooth",
    "jump_index",
    "check_inputs",
    "start_state",
    "smooth_pass",
    "forward_pass",
    "BUF_ROWS",
    "smoothed_noise_std",
    "FixedLagSmoother",
]

Array = NDArray[np.float64]

#: samples per recomputed block of the backward pass
BLOCK = 256
# rows of the block buffer: innovation e, 1/S, gain K (3), a posteriori x (3), P (6)
B_E, B_IS, B_K, B_X, B_P = 0, 1, 2, 5, 8
BUF_ROWS = 14
_UPPER = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


class SmootherModel:
    """The per-channel linear-Gaussian model of a designed jump filter (module doc).

    Attributes:
        dt: sample period, s. Q: process noise (3, m) on [p, d, ḋ]; R: measurement noise
        (m,); V: jump prior variance of d (m,); P0: start covariance (6, m) (upper triangle
        rows P00, P01, P02, P11, P12, P22).
    """

    def __init__(
        self, Q: Array, R: Array, V: Array, P0: Array, dt: float, P_steady: Array | None = None,
        start_prior: float = 0.0,
    ) -> None:  # fmt: skip
        m = R.shape[0]
        if Q.shape != (3, m) or V.shape != (m,) or P0.shape != (6, m) or not dt > 0:
            raise ContactResidualsError("smoother model: Q (3, m), R, V (m,), P0 (6, m), dt > 0")
        self.Q = np.ascontiguousarray(Q, dtype=float)
        self.R = np.ascontiguousarray(R, dtype=float)
        self.V = np.ascontiguousarray(V, dtype=float)
        self.P0 = np.ascontiguousarray(P0, dtype=float)
        self.dt = float(dt)
        self.m = m
        self.start_prior = float(start_prior)
        self._steady = None if P_steady is None else np.ascontiguousarray(P_steady, dtype=float)

    @property
    def P_steady(self) -> Array:
        """The filter's steady a posteriori covariance (6, m)."""
        if self._steady is None:
            self._steady = _steady_post(self)
        return self._steady

    def with_rate(self, q_s: Any) -> SmootherModel:
        """The same model with the ḋ intensities ``q_s`` (m,) (its steady state and start
        covariance recomputed)."""
        return SmootherModel.from_noise(
            np.sqrt(self.R), np.sqrt(self.Q[0]) / self.dt, self.Q[1],
            np.broadcast_to(np.asarray(q_s, dtype=float), (self.m,)).copy(), self.V,
            self.start_prior, self.dt,
        )  # fmt: skip

    @classmethod
    def from_noise(
        cls, sigma_p: Array, sigma_u: Array, q_d: Array, q_s: Array, V: Array,
        start_prior: float, dt: float,
    ) -> SmootherModel:  # fmt: skip
        """The model of per-channel noise levels (as :class:`JumpFilterDesign` takes them),
        with the filter's warm start: the steady a posteriori covariance plus R on p and
        ``start_prior · V`` on d (``jump_filter_warm``)."""
        P, K, S = steady_state(sigma_p, sigma_u, q_d, q_s, dt)
        post = P - S[:, None, None] * K[:, :, None] * K[:, None, :]
        steady = np.stack([post[:, i, j] for i, j in _UPPER])
        P0 = steady.copy()
        if start_prior > 0.0:
            P0[0] += sigma_p**2
            P0[3] += start_prior * V
        Q = np.vstack([(dt * sigma_u) ** 2, q_d, q_s])
        return cls(Q, sigma_p**2, np.asarray(V, dtype=float), P0, dt, steady, start_prior)

    @classmethod
    def from_design(cls, design: JumpFilterDesign, rate_scale: Any = None) -> SmootherModel:
        """The model of :func:`~contact_residuals.observers.jump_filter.design_jump_filter`'s
        filter, optionally with its ḋ intensities q_s scaled per channel
        (:func:`~contact_residuals.observers.smoother_fit.design_rate_scale`)."""
        q_s = design.q_s * (1.0 if rate_scale is None else np.asarray(rate_scale, dtype=float))
        return cls.from_noise(
            design.sigma_p, design.sigma_u, design.q_d, q_s, design.jump_variance,
            design.start_prior, design.dt,
        )  # fmt: skip


@njit(cache=True)
def forward_pass(y, u, jump, mask, Qr, R, V, dt, x, P, k0, k1, buf, b0, ll):  # type: ignore[no-untyped-def]
    """Time-varying Kalman filter over samples k0 ≤ k < k1 from the a posteriori state
    x (3, m), P (6, m) of sample k0 − 1 (updated in place); ``jump[k] = j ≥ 0``: the
    transition to k carries the jumps of row j of ``mask`` (per channel 0/1). With ``buf`` of
    rows, the sample's e, 1/S, K, x, P into ``buf[b0 + k − k0]``; with entries in ``ll``
    (m,), the innovations' Gaussian log-likelihood accumulated per channel."""
    m = y.shape[1]
    h = 0.5 * dt * dt
    store = buf.shape[0] > 0
    lik = ll.shape[0] > 0
    for k in range(k0, k1):
        j = jump[k]
        for c in range(m):
            x0 = x[0, c] + dt * (u[k, c] + x[1, c]) + h * x[2, c]
            x1 = x[1, c] + dt * x[2, c]
            x2 = x[2, c]
            p00, p01, p02 = P[0, c], P[1, c], P[2, c]
            p11, p12, p22 = P[3, c], P[4, c], P[5, c]
            # P⁻ = A P Aᵀ + Q (+ the jump prior on d)
            r00 = p00 + dt * p01 + h * p02
            r01 = p01 + dt * p11 + h * p12
            r02 = p02 + dt * p12 + h * p22
            r11 = p11 + dt * p12
            r12 = p12 + dt * p22
            a00 = r00 + dt * r01 + h * r02 + Qr[0, c]
            a01 = r01 + dt * r02
            a02 = r02
            a11 = r11 + dt * r12 + Qr[1, c]
            if j >= 0:
                a11 += V[c] * mask[j, c]
            a12 = r12
            a22 = p22 + Qr[2, c]
            S = a00 + R[c]
            iS = 1.0 / S
            k0_, k1_, k2_ = a00 * iS, a01 * iS, a02 * iS
            e = y[k, c] - x0
            if lik:
                ll[c] -= 0.5 * (np.log(S) + e * e * iS)
            x[0, c] = x0 + k0_ * e
            x[1, c] = x1 + k1_ * e
            x[2, c] = x2 + k2_ * e
            P[0, c] = a00 - k0_ * a00
            P[1, c] = a01 - k0_ * a01
            P[2, c] = a02 - k0_ * a02
            P[3, c] = a11 - k1_ * a01
            P[4, c] = a12 - k1_ * a02
            P[5, c] = a22 - k2_ * a02
            if store:
                b = buf[b0 + k - k0]
                b[B_E, c] = e
                b[B_IS, c] = iS
                b[B_K, c] = k0_
                b[B_K + 1, c] = k1_
                b[B_K + 2, c] = k2_
                for r in range(3):
                    b[B_X + r, c] = x[r, c]
                for r in range(6):
                    b[B_P + r, c] = P[r, c]


@njit(cache=True)
def _backstep(b, lam, Lam, dt, d_out, var_out, stat_out, k, with_var):  # type: ignore[no-untyped-def]
    """One backward MBF step at sample k (module doc): λ holds λ_k+1 on entry, λ_k on exit
    (Λ likewise when ``with_var``); writes the smoothed d, its variance and the two-sided
    jump statistic ``λ_k,d² / Λ_k,dd`` (``smoother_fit.segment``)."""
    m = lam.shape[1]
    h = 0.5 * dt * dt
    for c in range(m):
        # λ̂ = Aᵀ λ_k+1
        l0 = lam[0, c]
        l1 = dt * lam[0, c] + lam[1, c]
        l2 = h * lam[0, c] + dt * lam[1, c] + lam[2, c]
        # the d row of P_k|k (P01, P11, P12): all the d estimate and its variance need
        p01, p11, p12 = b[B_P + 1, c], b[B_P + 3, c], b[B_P + 4, c]
        # x̂_k|N = x̂_k|k + P λ̂ (the d row)
        d_out[k, c] = b[B_X + 1, c] + p01 * l0 + p11 * l1 + p12 * l2
        e, iS = b[B_E, c], b[B_IS, c]
        g0, g1, g2 = b[B_K, c], b[B_K + 1, c], b[B_K + 2, c]
        # λ_k = Cᵀ e / S + (I − K C)ᵀ λ̂: only the p entry changes
        lam[0, c] = e * iS + l0 - (g0 * l0 + g1 * l1 + g2 * l2)
        lam[1, c] = l1
        lam[2, c] = l2
        if with_var:
            # Λ̂ = Aᵀ Λ A (symmetric, rows 00 01 02 11 12 22)
            q00, q01, q02 = Lam[0, c], Lam[1, c], Lam[2, c]
            q11, q12, q22 = Lam[3, c], Lam[4, c], Lam[5, c]
            # M = Aᵀ Λ: row i of Aᵀ = column i of A
            m00, m01, m02 = q00, q01, q02
            m10, m11, m12 = dt * q00 + q01, dt * q01 + q11, dt * q02 + q12
            m20 = h * q00 + dt * q01 + q02
            m21 = h * q01 + dt * q11 + q12
            m22 = h * q02 + dt * q12 + q22
            # Λ̂ = M A
            s00 = m00
            s01 = dt * m00 + m01
            s02 = h * m00 + dt * m01 + m02
            s11 = dt * m10 + m11
            s12 = h * m10 + dt * m11 + m12
            s22 = h * m20 + dt * m21 + m22
            # var d_k|N = P11 − (P Λ̂ P)_11
            v0 = p01 * s00 + p11 * s01 + p12 * s02
            v1 = p01 * s01 + p11 * s11 + p12 * s12
            v2 = p01 * s02 + p11 * s12 + p12 * s22
            var_out[k, c] = p11 - (v0 * p01 + v1 * p11 + v2 * p12)
            # λ_k,d = l1 and Λ_k,dd = s11 (the update changes only the p entries): the score
            # of a jump of d in the transition to k and its variance
            stat_out[k, c] = l1 * l1 / s11 if s11 > 0.0 else 0.0
            # Λ_k = Cᵀ C / S + (I − K C)ᵀ Λ̂ (I − K C); (I − K C) = I − K e_0ᵀ
            # w = Λ̂ K, z = Kᵀ Λ̂ K
            w0 = s00 * g0 + s01 * g1 + s02 * g2
            w1 = s01 * g0 + s11 * g1 + s12 * g2
            w2 = s02 * g0 + s12 * g1 + s22 * g2
            z = g0 * w0 + g1 * w1 + g2 * w2
            Lam[0, c] = iS + s00 - 2.0 * w0 + z
            Lam[1, c] = s01 - w1
            Lam[2, c] = s02 - w2
            Lam[3, c] = s11
            Lam[4, c] = s12
            Lam[5, c] = s22


@njit(cache=True)
def _smooth(  # type: ignore[no-untyped-def]
    y, u, jump, mask, Qr, R, V, dt, x, P, regular0, d_out, var_out, stat_out, ck_x, ck_P, buf,
    lam, Lam, keep, x_keep, P_keep,
):  # fmt: skip
    """Fixed-interval smoothing of samples 0 ≤ k < T (module doc). ``x``, ``P``: the a
    posteriori state of sample −1 when ``regular0`` (sample 0 is then a measurement update),
    else of sample 0 itself (the warm start). The filtered state of sample ``keep`` (≥ 0)
    is copied to x_keep, P_keep (the fixed-lag window's carry-over)."""
    T, m = y.shape
    B = buf.shape[0]
    k_lo = 0 if regular0 else 1
    with_var = var_out.shape[0] > 0
    # forward: checkpoint j holds the a posteriori state of sample k_lo − 1 + j B
    nb = (T - k_lo + B - 1) // B
    empty = buf[:0]
    no_ll = lam[0, :0]
    for j in range(nb):
        ck_x[j] = x
        ck_P[j] = P
        a = k_lo + j * B
        b = min(a + B, T)
        forward_pass(y, u, jump, mask, Qr, R, V, dt, x, P, a, b, empty, 0, no_ll)
    for r in range(3):
        for c in range(m):
            lam[r, c] = 0.0
    for r in range(6):
        for c in range(m):
            Lam[r, c] = 0.0
    for j in range(nb - 1, -1, -1):
        a = k_lo + j * B
        b = min(a + B, T)
        x[:, :] = ck_x[j]
        P[:, :] = ck_P[j]
        forward_pass(y, u, jump, mask, Qr, R, V, dt, x, P, a, b, buf, 0, no_ll)
        if a <= keep < b:
            for r in range(3):
                x_keep[r] = buf[keep - a, B_X + r]
            for r in range(6):
                P_keep[r] = buf[keep - a, B_P + r]
        for k in range(b - 1, a - 1, -1):
            _backstep(buf[k - a], lam, Lam, dt, d_out, var_out, stat_out, k, with_var)
    if not regular0:  # the warm-start sample: x̂_0|N = x̂_0 + P_0 Aᵀ λ_1
        b0 = buf[0]
        x[:, :] = ck_x[0]
        P[:, :] = ck_P[0]
        for c in range(m):
            b0[B_E, c] = 0.0
            b0[B_IS, c] = 0.0
            for r in range(3):
                b0[B_K + r, c] = 0.0
                b0[B_X + r, c] = x[r, c]
            for r in range(6):
                b0[B_P + r, c] = P[r, c]
        _backstep(b0, lam, Lam, dt, d_out, var_out, stat_out, 0, with_var)
        if keep == 0:
            x_keep[:, :] = x
            P_keep[:, :] = P


def jump_index(
    T: int, onsets: Any, m: int, masks: Any = None, first: int = 1
) -> tuple[NDArray[np.int32], Array]:
    """Per-sample row (T,) into the jump mask table (nj, m) (−1: no jump) of the transitions
    that carry a jump of d: sample ``θ − 1`` for every onset θ (its first effect on p_θ;
    module doc), on the channels of its mask row (default all); transitions before ``first``
    (1: the warm-start sample has none) carry nothing."""
    on = np.asarray(onsets, dtype=np.int64).reshape(-1)
    mask = np.ones((on.size, m)) if masks is None else np.asarray(masks, dtype=float)
    if mask.shape != (on.size, m):
        raise ContactResidualsError(f"smoother: jump masks must be ({on.size}, {m})")
    idx = np.full(T, -1, dtype=np.int32)
    b = on - 1
    ok = np.flatnonzero((b >= first) & (b < T))
    idx[b[ok]] = ok.astype(np.int32)
    return idx, np.ascontiguousarray(mask if on.size else np.zeros((1, m)))


def _c(a: Any) -> Array:
    return np.ascontiguousarray(a, dtype=np.float64)


def rts_smooth(
    model: SmootherModel,
    y: Array,
    u: Array,
    onsets: Any = (),
    variance: bool = False,
    start: tuple[Array, Array] | None = None,
    block: int = BLOCK,
    masks: Any = None,
) -> tuple[Array, Array | None]:
    """Fixed-interval smoothed d̂_k|N (T, m) of every channel (module doc).

    Args:
        model: the per-channel model (:meth:`SmootherModel.from_design`).
        y: measured momenta (T, m); u: input rates (T, m) (row 0 unused at a warm start).
        onsets: onset samples θ of jumps of d (they enter the transition to θ − 1).
        variance: also return the smoothed variance of d (T, m).
        start: a posteriori (x (3, m), P (6, m)) of the sample before row 0 (then row 0 is a
            measurement update); default the warm start ``x̂_0 = [y_0, 0, 0]``, P0.
        block: samples per recomputed block.
        masks: (n_onsets, m) channels of each jump (default all).

    Returns:
        (d̂ (T, m), its variance (T, m) or None).
    """
    y, u = check_inputs(model, y, u)
    T, m = y.shape
    x, P, regular0 = start_state(model, y, start)
    idx, mask = jump_index(T, onsets, m, masks, 0 if regular0 else 1)
    d, var, _, _ = smooth_pass(model, y, u, idx, mask, x, P, regular0, variance, -1, block)
    return d, (var if variance else None)


def check_inputs(model: SmootherModel, y: Any, u: Any) -> tuple[Array, Array]:
    """y and u as contiguous float (T, m) arrays of the model's channels, or an error."""
    y, u = _c(y), _c(u)
    if y.ndim != 2 or u.shape != y.shape or y.shape[1] != model.m or y.shape[0] < 1:
        raise ContactResidualsError(f"smoother: y and u must be (T, {model.m}) with T >= 1")
    return y, u


def start_state(
    model: SmootherModel, y: Array, start: tuple[Array, Array] | None
) -> tuple[Any, ...]:
    """(x, P, regular0) of a pass: the given state of the sample before row 0 (row 0 then a
    measurement update), or the warm start at row 0."""
    if start is None:
        x = np.zeros((3, model.m))
        x[0] = y[0]
        return x, model.P0.copy(), False
    return _c(start[0]).copy(), _c(start[1]).copy(), True


def smooth_pass(
    model: SmootherModel, y: Array, u: Array, idx: Any, mask: Array, x: Array, P: Array,
    regular0: bool, variance: bool, keep: int, block: int,
) -> tuple[Array, Array, Array, tuple[Array, Array]]:  # fmt: skip
    """One smoothing pass: d̂, its variance and the jump statistic ((0, m) unless
    ``variance``), and the filtered state of sample ``keep``."""
    T, m = y.shape
    B = max(1, min(int(block), T))
    nb = (T + B - 1) // B + 1
    ck_x, ck_P = np.zeros((nb, 3, m)), np.zeros((nb, 6, m))
    buf = np.zeros((B, BUF_ROWS, m))
    x_keep, P_keep = np.zeros((3, m)), np.zeros((6, m))
    d = np.zeros((T, m))
    rows = T if variance else 0
    var, stat = np.zeros((rows, m)), np.zeros((rows, m))
    _smooth(
        y, u, idx, mask, model.Q, model.R, model.V, model.dt, x, P, regular0, d, var, stat,
        ck_x, ck_P, buf, np.zeros((3, m)), np.zeros((6, m)), keep, x_keep, P_keep,
    )  # fmt: skip
    return d, var, stat, (x_keep, P_keep)


def smoothed_noise_std(model: SmootherModel, smoothing: int = 1, samples: int = 4001) -> Array:
    """Per-channel std (m,) of the smoothed d̂'s noise in steady state: its two-sided impulse
    responses to a unit measurement and a unit input rate at the centre of a contact-free
    window (no jumps), optionally after a causal moving average of ``smoothing`` samples (as
    the detector applies), weighted by the model's R = σ_p² and σ_u² = Q_pp / dt² (the
    counterpart of :func:`~contact_residuals.observers.kalman.residual_noise_std`)."""
    m, mid = model.m, samples // 2
    out = np.zeros(m)
    steady = model.P_steady
    for kind, scale2 in ((0, model.R), (1, model.Q[0] / model.dt**2)):
        y, u = np.zeros((samples, m)), np.zeros((samples, m))
        if kind == 0:
            y[mid] = 1.0
        else:  # a unit input rate at mid: p follows by dt from mid on
            u[mid] = 1.0
        # a long window from the steady state: start at the filter's steady covariance
        d, _ = rts_smooth(model, y, u, start=(np.zeros((3, m)), steady))
        if smoothing > 1:
            c = np.cumsum(d, axis=0)
            c[smoothing:] = c[smoothing:] - c[:-smoothing]
            d = c / smoothing
        out += (d**2).sum(axis=0) * scale2
    return np.asarray(np.sqrt(out), dtype=np.float64)


def _steady_post(model: SmootherModel) -> Array:
    """A posteriori steady covariance (6, m) by running the Riccati recursion of the filter
    (a contact-free stretch of 2 s from the start covariance)."""
    m = model.m
    T = int(round(2.0 / model.dt))
    x, P = np.zeros((3, m)), model.P0.copy()
    z = np.zeros((T, m))
    forward_pass(z, z, np.full(T, -1, np.int32), np.zeros((1, m)), model.Q, model.R, model.V,
             model.dt, x, P, 0, T, np.zeros((0, BUF_ROWS, m)), 0, np.zeros(0))  # fmt: skip
    return P


class FixedLagSmoother:
    """Fixed-lag smoothing of a stream (module doc): :meth:`push` chunks of (y, u, onsets),
    receive the smoothed d̂ of the samples with at least ``lag`` samples after them, released
    in blocks of ``lag``, each smoothed on the data up to ``lag`` after its end (a sample
    sees lag to 2 lag samples of the future, whatever the chunks: the output depends on the
    data only); :meth:`flush` at the end of a segment releases the rest (fixed-interval on
    the tail).

    The GLR declares a jump up to its window W after the onset, so ``lag`` must be ≥ W: an
    onset then always falls in the unreleased window, whose forward pass is redone with it.
    The jumps are the online onsets on every channel (no two-sided segmentation: a window
    is too short a look-ahead for it). Memory: the window of lag + one chunk samples.
    """

    def __init__(self, model: SmootherModel, lag: int, min_lag: int = 1) -> None:
        if lag < min_lag:
            raise ContactResidualsError(
                f"smoothing lag must be at least {min_lag} samples (the GLR window), got {lag}"
            )
        self.model, self.lag, self.min_lag = model, int(lag), int(min_lag)
        self._y = np.zeros((0, model.m))
        self._u = np.zeros((0, model.m))
        self._jumps: list[tuple[int, int]] = []  # (onset θ, declaring sample), absolute
        self._mask = np.ones((1, model.m))
        self._start: tuple[Array, Array] | None = None
        self._base = 0  # absolute index of the window's first sample

    def reset(self) -> None:
        """A new segment: the next sample is a warm start."""
        self.__init__(self.model, self.lag, self.min_lag)  # type: ignore[misc]

    def push(self, y: Array, u: Array, onsets: Any = (), declared: Any = None) -> Array:
        """Append a chunk (y, u (C, m); ``onsets``: absolute sample indices θ of GLR jumps,
        ``declared``: the absolute samples that declared them, default the chunk's last) and
        return the smoothed d̂ (R, m) of the next R released samples."""
        y, u = _c(y), _c(u)
        if y.ndim != 2 or y.shape[1] != self.model.m or u.shape != y.shape:
            raise ContactResidualsError(f"smoother: chunks must be (C, {self.model.m})")
        end = self._base + self._y.shape[0] + y.shape[0]
        on = np.asarray(onsets, dtype=np.int64).reshape(-1)
        dec = np.full(on.size, end - 1) if declared is None else np.asarray(declared).reshape(-1)
        if np.any(on - 1 < self._base):
            raise ContactResidualsError("smoother: a jump onset before the unreleased window")
        self._jumps += [(int(t), int(k)) for t, k in zip(on, dec, strict=True)]
        self._y = np.concatenate([self._y, y])
        self._u = np.concatenate([self._u, u])
        # released in blocks of ``lag`` samples, each smoothed on the data up to ``lag``
        # after its end (with the jumps declared by then): the output depends on the data
        # only, not on the stream's chunks
        out = []
        while self._y.shape[0] >= 2 * self.lag:
            out.append(self._smooth(self.lag, 2 * self.lag))
        return np.concatenate(out) if out else np.zeros((0, self.model.m))

    def flush(self) -> Array:
        """Release every remaining sample (end of the segment or stream)."""
        if self._y.shape[0] == 0:
            return np.zeros((0, self.model.m))
        out = self._smooth(self._y.shape[0], self._y.shape[0])
        self.reset()
        return out

    def _smooth(self, release: int, horizon: int) -> Array:
        """Smooth the window's first ``horizon`` samples, release the first ``release``."""
        x, P, regular0 = start_state(self.model, self._y, self._start)
        idx = np.full(horizon, -1, np.int32)
        for theta, k in self._jumps:
            i = theta - 1 - self._base
            if k < self._base + horizon and 0 <= i < horizon and (i > 0 or regular0):
                idx[i] = 0
        d, _, _, keep = smooth_pass(
            self.model, self._y[:horizon], self._u[:horizon], idx, self._mask, x, P, regular0,
            False, release - 1, BLOCK,
        )  # fmt: skip
        self._start = keep
        self._y = self._y[release:].copy()
        self._u = self._u[release:].copy()
        self._base += release
        self._jumps = [(t, k) for t, k in self._jumps if t - 1 >= self._base]
        return d[:release]
