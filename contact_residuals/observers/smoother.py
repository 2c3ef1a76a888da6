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
from contact_residuals.observers.jump_filter import (
    G_MISC,
    J_PS,
    J_Q,
    J_R,
    J_V,
    JumpFilterDesign,
)

__all__ = [
    "BLOCK",
    "SmootherModel",
    "rts_smooth",
    "jump_flags",
    "smoothed_noise_std",
    "FixedLagSmoother",
]

Array = NDArray[np.float64]

#: samples per recomputed block of the backward pass
BLOCK = 256
# rows of the block buffer: innovation e, 1/S, gain K (3), a posteriori x (3), P (6)
B_E, B_IS, B_K, B_X, B_P = 0, 1, 2, 5, 8
BUF_ROWS = 14


class SmootherModel:
    """The per-channel linear-Gaussian model of a designed jump filter (module doc).

    Attributes:
        dt: sample period, s. Q: process noise (3, m) on [p, d, ḋ]; R: measurement noise
        (m,); V: jump prior variance of d (m,); P0: start covariance (6, m) (upper triangle
        rows P00, P01, P02, P11, P12, P22).
    """

    def __init__(self, Q: Array, R: Array, V: Array, P0: Array, dt: float) -> None:
        m = R.shape[0]
        if Q.shape != (3, m) or V.shape != (m,) or P0.shape != (6, m) or not dt > 0:
            raise ContactResidualsError("smoother model: Q (3, m), R, V (m,), P0 (6, m), dt > 0")
        self.Q = np.ascontiguousarray(Q, dtype=float)
        self.R = np.ascontiguousarray(R, dtype=float)
        self.V = np.ascontiguousarray(V, dtype=float)
        self.P0 = np.ascontiguousarray(P0, dtype=float)
        self.dt = float(dt)
        self.m = m

    @classmethod
    def from_design(cls, design: JumpFilterDesign) -> SmootherModel:
        """The model of :func:`~contact_residuals.observers.jump_filter.design_jump_filter`'s
        filter, with its warm start (``jump_filter_warm``)."""
        jst, _, _, _, misc = design.kernel_arrays()
        return cls.from_kernel_arrays(jst, misc, design.dt)

    @classmethod
    def from_kernel_arrays(cls, jst: Array, misc: Array, dt: float) -> SmootherModel:
        """From the packed filter state ``jst`` (rows ``J_*``) and GLR scalars ``misc``."""
        if misc.shape != (G_MISC,):
            raise ContactResidualsError("smoother: not a jump filter's kernel arrays")
        P0 = jst[J_PS : J_PS + 6].copy()
        if misc[8] > 0.0:  # the warm start's prior: one measurement on p, the jump prior on d
            P0[0] += jst[J_R]
            P0[3] += misc[8] * jst[J_V]
        return cls(jst[J_Q : J_Q + 3].copy(), jst[J_R].copy(), jst[J_V].copy(), P0, dt)


@njit(cache=True)
def _forward(y, u, jump, Qr, R, V, dt, x, P, k0, k1, buf, b0):  # type: ignore[no-untyped-def]
    """Time-varying Kalman filter over samples k0 ≤ k < k1 from the a posteriori state
    x (3, m), P (6, m) of sample k0 − 1 (updated in place); with ``buf`` of rows, the sample's
    e, 1/S, K, x, P into ``buf[b0 + k − k0]``."""
    m = y.shape[1]
    h = 0.5 * dt * dt
    store = buf.shape[0] > 0
    for k in range(k0, k1):
        jv = jump[k] != 0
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
            if jv:
                a11 += V[c]
            a12 = r12
            a22 = p22 + Qr[2, c]
            S = a00 + R[c]
            iS = 1.0 / S
            k0_, k1_, k2_ = a00 * iS, a01 * iS, a02 * iS
            e = y[k, c] - x0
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
def _backstep(b, lam, Lam, dt, d_out, var_out, k, with_var):  # type: ignore[no-untyped-def]
    """One backward MBF step at sample k (module doc): λ holds λ_k+1 on entry, λ_k on exit
    (Λ likewise when ``with_var``); writes the smoothed d (and its variance)."""
    m = lam.shape[1]
    h = 0.5 * dt * dt
    for c in range(m):
        # λ̂ = Aᵀ λ_k+1
        l0 = lam[0, c]
        l1 = dt * lam[0, c] + lam[1, c]
        l2 = h * lam[0, c] + dt * lam[1, c] + lam[2, c]
        p00, p01, p02 = b[B_P, c], b[B_P + 1, c], b[B_P + 2, c]
        p11, p12, p22 = b[B_P + 3, c], b[B_P + 4, c], b[B_P + 5, c]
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
    y, u, jump, Qr, R, V, dt, x, P, regular0, d_out, var_out, ck_x, ck_P, buf, lam, Lam,
    keep, x_keep, P_keep,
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
    for j in range(nb):
        ck_x[j] = x
        ck_P[j] = P
        a = k_lo + j * B
        b = min(a + B, T)
        _forward(y, u, jump, Qr, R, V, dt, x, P, a, b, empty, 0)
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
        _forward(y, u, jump, Qr, R, V, dt, x, P, a, b, buf, 0)
        if a <= keep < b:
            for r in range(3):
                x_keep[r] = buf[keep - a, B_X + r]
            for r in range(6):
                P_keep[r] = buf[keep - a, B_P + r]
        for k in range(b - 1, a - 1, -1):
            _backstep(buf[k - a], lam, Lam, dt, d_out, var_out, k, with_var)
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
        _backstep(b0, lam, Lam, dt, d_out, var_out, 0, with_var)
        if keep == 0:
            x_keep[:, :] = x
            P_keep[:, :] = P


def jump_flags(T: int, onsets: Any, first: int = 1) -> NDArray[np.int8]:
    """Per-sample flags (T,) of the transitions that carry a jump of d: sample ``θ − 1`` for
    every GLR onset θ (its first effect on p_θ; module doc); transitions before ``first``
    (1: the warm-start sample has none) mark nothing."""
    flags = np.zeros(T, dtype=np.int8)
    on = np.asarray(onsets, dtype=np.int64).reshape(-1) - 1
    on = on[(on >= first) & (on < T)]
    flags[on] = 1
    return flags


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
) -> tuple[Array, Array | None]:
    """Fixed-interval smoothed d̂_k|N (T, m) of every channel (module doc).

    Args:
        model: the per-channel model (:meth:`SmootherModel.from_design`).
        y: measured momenta (T, m); u: input rates (T, m) (row 0 unused at a warm start).
        onsets: GLR onset samples θ (jumps of d enter the transition to θ − 1).
        variance: also return the smoothed variance of d (T, m).
        start: a posteriori (x (3, m), P (6, m)) of the sample before row 0 (then row 0 is a
            measurement update); default the warm start ``x̂_0 = [y_0, 0, 0]``, P0.
        block: samples per recomputed block.

    Returns:
        (d̂ (T, m), its variance (T, m) or None).
    """
    y, u = _c(y), _c(u)
    T, m = y.shape
    if u.shape != (T, m) or m != model.m or T < 1:
        raise ContactResidualsError(f"smoother: y and u must be (T, {model.m}) with T >= 1")
    d = np.zeros((T, m))
    var = np.zeros((T, m)) if variance else np.zeros((0, m))
    x, P, regular0 = _start(model, y, start)
    flags = jump_flags(T, onsets, 0 if regular0 else 1)
    _run(model, y, u, flags, x, P, regular0, d, var, -1, block)
    return d, (var if variance else None)


def _start(model: SmootherModel, y: Array, start: tuple[Array, Array] | None) -> tuple[Any, ...]:
    if start is None:
        x = np.zeros((3, model.m))
        x[0] = y[0]
        return x, model.P0.copy(), False
    return _c(start[0]).copy(), _c(start[1]).copy(), True


def _run(
    model: SmootherModel, y: Array, u: Array, flags: Any, x: Array, P: Array, regular0: bool,
    d: Array, var: Array, keep: int, block: int,
) -> tuple[Array, Array]:  # fmt: skip
    T, m = y.shape
    B = max(1, min(int(block), T))
    nb = (T + B - 1) // B + 1
    ck_x, ck_P = np.zeros((nb, 3, m)), np.zeros((nb, 6, m))
    buf = np.zeros((B, BUF_ROWS, m))
    x_keep, P_keep = np.zeros((3, m)), np.zeros((6, m))
    _smooth(
        y, u, flags, model.Q, model.R, model.V, model.dt, x, P, regular0, d, var, ck_x, ck_P,
        buf, np.zeros((3, m)), np.zeros((6, m)), keep, x_keep, P_keep,
    )  # fmt: skip
    return x_keep, P_keep


def smoothed_noise_std(
    model: SmootherModel, sigma_u: Array, smoothing: int = 1, samples: int = 4001
) -> Array:
    """Per-channel std (m,) of the smoothed d̂'s noise in steady state: its two-sided impulse
    responses to a unit measurement and a unit input rate at the centre of a contact-free
    window (no jumps), optionally after a causal moving average of ``smoothing`` samples (as
    the detector applies), weighted by R = σ_p² and σ_u² (the counterpart of
    :func:`~contact_residuals.observers.kalman.residual_noise_std`)."""
    m, mid = model.m, samples // 2
    out = np.zeros(m)
    for kind, scale2 in ((0, model.R), (1, np.asarray(sigma_u, dtype=float) ** 2)):
        y, u = np.zeros((samples, m)), np.zeros((samples, m))
        if kind == 0:
            y[mid] = 1.0
        else:  # a unit input rate at mid: p follows by dt from mid on
            u[mid] = 1.0
        # a long window from the steady state: start at the filter's steady covariance
        d, _ = rts_smooth(model, y, u, start=(np.zeros((3, m)), _steady_post(model)))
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
    _forward(z, z, np.zeros(T, np.int8), model.Q, model.R, model.V, model.dt, x, P, 0, T,
             np.zeros((0, BUF_ROWS, m)), 0)  # fmt: skip
    return P


class FixedLagSmoother:
    """Fixed-lag smoothing of a stream (module doc): :meth:`push` chunks of (y, u, onsets),
    receive the smoothed d̂ of every sample with at least ``lag`` samples after it; :meth:`flush`
    at the end of a segment releases the rest (fixed-interval on the tail).

    The GLR declares a jump up to its window W after the onset, so ``lag`` must be ≥ W: an
    onset then always falls in the unreleased window, whose forward pass is redone with it.
    Memory: the window of lag + one chunk samples.
    """

    def __init__(self, model: SmootherModel, lag: int, min_lag: int = 1) -> None:
        if lag < min_lag:
            raise ContactResidualsError(
                f"smoothing lag must be at least {min_lag} samples (the GLR window), got {lag}"
            )
        self.model, self.lag = model, int(lag)
        self._y = np.zeros((0, model.m))
        self._u = np.zeros((0, model.m))
        self._flags = np.zeros(0, np.int8)
        self._start: tuple[Array, Array] | None = None
        self._base = 0  # absolute index of the window's first sample

    def reset(self) -> None:
        """A new segment: the next sample is a warm start."""
        self.__init__(self.model, self.lag)  # type: ignore[misc]

    def push(self, y: Array, u: Array, onsets: Any = ()) -> Array:
        """Append a chunk (y, u (C, m); onsets: absolute sample indices θ of the GLR jumps
        declared in it) and return the smoothed d̂ (R, m) of the next R released samples."""
        y, u = _c(y), _c(u)
        if y.ndim != 2 or y.shape[1] != self.model.m or u.shape != y.shape:
            raise ContactResidualsError(f"smoother: chunks must be (C, {self.model.m})")
        self._y = np.concatenate([self._y, y])
        self._u = np.concatenate([self._u, u])
        self._flags = np.concatenate([self._flags, np.zeros(y.shape[0], np.int8)])
        for theta in np.asarray(onsets, dtype=np.int64).reshape(-1):
            i = int(theta) - 1 - self._base
            if i < 0:
                raise ContactResidualsError("smoother: a jump onset before the unreleased window")
            if i < self._flags.shape[0] and (i > 0 or self._start is not None):
                self._flags[i] = 1
        release = self._y.shape[0] - self.lag
        if release <= 0:
            return np.zeros((0, self.model.m))
        return self._smooth(release)

    def flush(self) -> Array:
        """Release every remaining sample (end of the segment or stream)."""
        if self._y.shape[0] == 0:
            return np.zeros((0, self.model.m))
        out = self._smooth(self._y.shape[0])
        self.reset()
        return out

    def _smooth(self, release: int) -> Array:
        T = self._y.shape[0]
        d = np.zeros((T, self.model.m))
        x, P, regular0 = _start(self.model, self._y, self._start)
        x_keep, P_keep = _run(
            self.model, self._y, self._u, self._flags, x, P, regular0, d,
            np.zeros((0, self.model.m)), release - 1, BLOCK,
        )  # fmt: skip
        self._start = (x_keep, P_keep)
        self._y = self._y[release:].copy()
        self._u = self._u[release:].copy()
        self._flags = self._flags[release:].copy()
        self._base += release
        return d[:release]
