"""Momentum Kalman filter with a ramp-tracking disturbance model and GLR jump estimation.

Per channel c of the measured momentum (as :mod:`~contact_residuals.observers.kalman`) the
state is ``x = [p, d, ḋ]`` (momentum, generalized force, its rate), an integrated random
walk (type-2 tracking: no lag on a ramp of d):

    p_k = p_k−1 + dt (ū_k + d_k−1) + dt²/2 ḋ_k−1,   d_k = d_k−1 + dt ḋ_k−1 + w_d,
    ḋ_k = ḋ_k−1 + w_s,   y_k = p_k + v_k,

``Var v = σ_p²``, ``Var w = diag((dt σ_u)², q_d, q_s)`` on ``[p, d, ḋ]``. A time-varying
Kalman filter (covariance P per channel) runs from the steady state of its Riccati equation.

Contact onsets and releases are jumps of d that a narrow-band filter would follow with a
lag. They are estimated by the generalized likelihood ratio of Willsky & Jones (1976, IEEE
TAC 21(1)): a jump ν_c of d_c at sample θ adds ``g_c(k − θ) ν_c`` to the innovations of the
steady-state filter (its signature, computed at design time), so over the ``W`` latest
candidate onsets

    a_c(θ) = Σ_{j=θ..k} g_c(j − θ) e_c,j / S_c,   b_c(θ) = Σ_{j=0..k−θ} g_c(j)² / S_c,

``ν̂_c = a_c / b_c`` is the ML estimate of the jump and ``l_c = a_c² / b_c`` its log-likelihood
ratio (χ²₁ under no jump; S_c: steady innovation variance). A contact hits many channels at
once: the onset is common, ``θ̂ = argmax_θ Σ_c max(l_c(θ) − κ, 0)``, and a jump is declared
when that sum exceeds ``h``. Then every channel with ``l_c(θ̂) > κ`` is corrected, state
``x̂_c += ε_c(k − θ̂) ν̂_c`` and covariance ``P_c += ε_c ε_cᵀ / b_c`` (ε: the steady filter's
error response to a unit jump; 1/b: the variance of ν̂), and the candidates restart.

The state array ``jst`` (rows ``J_*``) and the GLR arrays are packed; the update allocates
nothing.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from contact_residuals.errors import ContactResidualsError
from contact_residuals.observers.noise import MomentumNoise

__all__ = [
    "J_X",
    "J_P",
    "J_Q",
    "J_R",
    "JUMP_ROWS",
    "G_MISC",
    "dare_filter",
    "steady_state",
    "jump_signatures",
    "glr_statistics",
    "residual_responses",
    "glr_decide",
    "jump_filter_warm",
    "jump_filter_step",
    "reset_covariance",
    "J_PS",
    "J_N",
    "glr_detection_threshold",
    "GLR_FALSE_ALARM",
    "JumpFilterDesign",
    "design_jump_filter",
    "GLR_WINDOW",
    "GLR_THRESHOLD",
    "GLR_KAPPA",
    "GLR_TRANSIENT",
]

Array = NDArray[np.float64]

# rows of jst (m columns): state [p, d, ḋ], covariance (P00, P01, P02, P11, P12, P22),
# process noise (Q00, Q11, Q22), measurement noise R, steady a posteriori covariance (6 rows),
# steady gains (3 rows), flag: 1 while the covariance is at its steady state (the update then
# skips the Riccati step), jump prior variance V, the jumped level of d̂ (this sample's best
# candidate onset applied, declared or not: the detection's evidence, see glr_decide)
J_X, J_P, J_Q, J_R, J_PS, J_L, J_F, J_V, J_N = 0, 3, 9, 12, 13, 19, 22, 23, 24
JUMP_ROWS = 25
#: relative distance of P to its steady state below which the steady gains are used
STEADY_TOL = 1e-6
# glr misc vector: [number of active candidates, ring head, h, κ, jumps declared, last θ̂ age,
# transient ratio γ (no candidates while some P_dd > γ × its steady value; 0: off),
# κ_c (channels corrected at a declared jump: l_c > κ_c), start prior scale on V (0: none),
# this sample's detection statistic max_c max_θ l_c(θ) (0 when no l_c passes κ: exact
# above κ), its candidate's age (−1: none), the design's sample period (0: unknown)]
G_MISC = 12
#: a step longer than this multiple of the design's period is a gap (see jump_filter_step)
GAP_RATIO = 1.5

#: GLR defaults: candidate onsets (samples), threshold on Σ_c max(l_c − κ, 0), κ
GLR_WINDOW = 40
GLR_THRESHOLD = 200.0
GLR_KAPPA = 9.0
#: per-sample false-alarm probability of the GLR contact detection under the noise model
#: (:func:`glr_detection_threshold`, an upper bound; at 1 kHz, one per 2.8 hours)
GLR_FALSE_ALARM = 1e-7
#: no new candidates while a channel's d variance exceeds this multiple of its steady value
GLR_TRANSIENT = 5.0
#: reference sine push of the design: frequency (Hz) and hold (s)
REFERENCE_FREQUENCY = 1.0
REFERENCE_HOLD = 1.0
SIGMA_P_FLOOR = 1e-6
SIGMA_U_FLOOR = 1e-4


def _transition(dt: float) -> Array:
    return np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])


def dare_filter(A: Array, Q: Array, R: Array, iterations: int = 80) -> Array:
    """A priori steady-state covariances (m, s, s) of ``x' = A x + w`` (Cov w = Q[c]),
    ``y = x_0 + v`` (Var v = R[c]) per channel: the filter DARE
    ``P = A P Aᵀ − A P Cᵀ (C P Cᵀ + R)⁻¹ C P Aᵀ + Q`` by structure-preserving doubling."""
    m, s = Q.shape[0], A.shape[0]
    Ak = np.broadcast_to(A.T, (m, s, s)).copy()
    G = np.zeros((m, s, s))
    G[:, 0, 0] = 1.0 / R
    H = Q.copy()
    eye = np.eye(s)
    for _ in range(iterations):
        Winv = np.linalg.inv(eye + G @ H)
        AW = Ak @ Winv
        G_new = G + AW @ G @ Ak.transpose(0, 2, 1)
        H_new = H + Ak.transpose(0, 2, 1) @ H @ Winv @ Ak
        Ak = AW @ Ak
        done = np.allclose(H_new, H, rtol=1e-13, atol=0.0)
        G, H = G_new, H_new
        if done:
            break
    return H


def steady_state(
    sigma_p: Array, sigma_u: Array, q_d: Array, q_s: Array, dt: float
) -> tuple[Array, Array, Array]:
    """Steady state of the filter per channel (m,): a priori covariance (m, 3, 3), gains
    L (m, 3) and innovation variance S (m,), all in physical units."""
    m = sigma_p.shape[0]
    Q = np.zeros((m, 3, 3))
    Q[:, 0, 0] = (dt * sigma_u) ** 2
    Q[:, 1, 1] = q_d
    Q[:, 2, 2] = q_s
    R = sigma_p**2
    P = dare_filter(_transition(dt), Q, R)
    S = P[:, 0, 0] + R
    return P, P[:, :, 0] / S[:, None], S


def jump_signatures(L: Array, dt: float, window: int) -> tuple[Array, Array]:
    """Innovation signature g (m, W) and state-error response ε (m, 3, W) of the steady
    filter (gains L (m, 3)) to a unit jump of d whose first effect is on sample 0."""
    m = L.shape[0]
    A = _transition(dt)
    g = np.zeros((m, window))
    eps = np.zeros((m, 3, window))
    x_true = np.zeros((m, 3))
    x_hat = np.zeros((m, 3))
    x_true[:, 1] = 1.0
    for j in range(window):
        x_true = x_true @ A.T if j > 0 else np.column_stack([np.full(m, dt), x_true[:, 1:]])
        pred = x_hat @ A.T
        e = x_true[:, 0] - pred[:, 0]
        x_hat = pred + L * e[:, None]
        g[:, j] = e
        eps[:, :, j] = x_true - x_hat
    return g, eps


def glr_statistics(e: Array, g: Array, S: float) -> tuple[Array, Array]:
    """Reference GLR of one channel over a window of innovations e (W,): per candidate age j
    (onset at sample W − 1 − j), the jump estimate ν̂ and the statistic l = a² / b."""
    W = e.shape[0]
    nu, lr = np.zeros(W), np.zeros(W)
    for j in range(W):
        seg = e[W - 1 - j :]
        gj = g[: j + 1]
        a = float(gj @ seg) / S
        b = float(gj @ gj) / S
        nu[j], lr[j] = a / b, a * a / b
    return nu, lr


def glr_detection_threshold(
    channels: int, window: int = GLR_WINDOW, false_alarm: float = GLR_FALSE_ALARM
) -> float:
    """Threshold h on the detection statistic ``max_c max_θ l_c(θ)`` (the largest
    single-channel GLR over the candidate onsets) for a per-sample false-alarm probability
    ``false_alarm`` under the noise model: each l_c(θ) is χ²₁ with no jump, and the union
    bound over the ``channels × window`` tests, ``h = Q_χ²₁(1 − false_alarm / (channels ·
    window))``, holds whatever their correlation (the channels' innovations are correlated:
    the base velocity's and the F/T sensors' noise enter several; a sum over channels
    assuming independence raised 64 against its 1e-9 threshold of 44 on 60 s of a standing
    Talos)."""
    if channels < 1 or window < 1 or not (0.0 < false_alarm < 1.0):
        raise ContactResidualsError("GLR threshold: channels, window >= 1, 0 < false_alarm < 1")
    # (the filter reports the statistic only where some l_c passes κ, 0 elsewhere: a
    # threshold below κ = 9 acts as κ; it would be a rate near channels · window · 0.27 %
    # per sample, of no use for detection)
    p = false_alarm / (channels * window)
    # χ²₁ survival: P(l > x) = erfc(√(x/2)), decreasing in x: bisection
    lo, hi = 0.0, 2000.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if math.erfc(math.sqrt(0.5 * mid)) > p:
            lo = mid
        else:
            hi = mid
    return hi


def residual_responses(
    L: Array, dt: float, samples: int, smoothing: int = 1
) -> tuple[Array, Array]:
    """Impulse responses of d̂ of the steady filter (gains L (m, 3)) to a unit measurement
    and a unit input at sample 0, (samples, m) each, optionally after a causal moving average
    of ``smoothing`` samples."""
    m = L.shape[0]
    A = _transition(dt)
    out = []
    for kind in range(2):
        x = np.zeros((m, 3))
        h = np.zeros((samples, m))
        for k in range(samples):
            pred = x @ A.T
            if kind == 1 and k == 0:
                pred[:, 0] += dt
            y = 1.0 if (kind == 0 and k == 0) else 0.0
            x = pred + L * (y - pred[:, 0])[:, None]
            h[k] = x[:, 1]
        if smoothing > 1:
            c = np.cumsum(h, axis=0)
            c[smoothing:] = c[smoothing:] - c[:-smoothing]
            h = c / smoothing
        out.append(h)
    return out[0], out[1]


class JumpFilterDesign:
    """Designed filter: steady state, GLR signatures and packed kernel arrays for m channels.

    Attributes:
        L: steady-state gains (m, 3) on [p, d, ḋ]; P: a priori covariance (m, 3, 3);
        S: innovation variance (m,); g, eps: jump signatures (m, W), (m, 3, W).
    """

    def __init__(
        self,
        sigma_p: Array,
        sigma_u: Array,
        q_d: Array,
        q_s: Array,
        dt: float,
        window: int,
        threshold: float,
        kappa: float,
        transient: float = 0.0,
        kappa_correct: float = 0.0,
        jump_std: Array | None = None,
        start_prior: float = 0.0,
    ) -> None:
        if window < 1 or not (threshold > 0 and kappa >= 0):
            raise ContactResidualsError("GLR window must be >= 1, threshold > 0, kappa >= 0")
        self.dt, self.window = float(dt), int(window)
        self.threshold, self.kappa = float(threshold), float(kappa)
        self.transient = float(transient)
        self.kappa_correct = float(kappa_correct)
        self.start_prior = float(start_prior)
        m = sigma_p.shape[0]
        std = np.full(m, 1e12) if jump_std is None else np.broadcast_to(jump_std, (m,))
        self.jump_variance = np.asarray(std, dtype=float) ** 2
        self.sigma_p, self.sigma_u = sigma_p, sigma_u
        self.q_d, self.q_s = q_d, q_s
        self.P, self.L, self.S = steady_state(sigma_p, sigma_u, q_d, q_s, dt)
        self.g, self.eps = jump_signatures(self.L, dt, self.window)

    def kernel_arrays(self) -> tuple[Array, Array, Array, Array, Array]:
        """Fresh (jst, sig, ring, tot, misc): the filter state at its steady state, the
        signatures [g/S, b, ε_p, ε_d, ε_ḋ, V, 1/b] (7, m, 2W) (rows 1-5 by age in the first
        W columns, rows 0 and 6 by ring slot, see :func:`jump_filter_step`), the GLR ring
        (m, W), a scratch (W,: per slot Σ_c max(l_c − κ, 0)) and the GLR scalars
        (G_MISC,)."""
        m, W = self.L.shape[0], self.window
        jst = np.zeros((JUMP_ROWS, m))
        reset_covariance(jst, self.P, self.sigma_u, self.q_d, self.q_s, self.sigma_p, self.dt)
        sig = np.zeros((7, m, 2 * W))
        sig[5] = self.jump_variance[:, None]
        b = np.cumsum(self.g**2, axis=1) / self.S[:, None]
        # by slot: index t ↔ age (W − 1 − t) mod W
        rev = (W - 1 - np.arange(2 * W)) % W
        sig[0] = (self.g / self.S[:, None])[:, rev]
        sig[6] = (1.0 / b)[:, rev]
        sig[1, :, :W] = b
        sig[2:5, :, :W] = self.eps.transpose(1, 0, 2)
        misc = np.zeros(G_MISC)
        misc[2], misc[3], misc[6] = self.threshold, self.kappa, self.transient
        misc[7] = self.kappa_correct
        misc[8] = self.start_prior
        misc[11] = self.dt
        jst[J_V] = self.jump_variance
        return jst, sig, np.zeros((m, W)), np.zeros(W), misc


def reset_covariance(
    jst: Array, P: Array, sigma_u: Array, q_d: Array, q_s: Array, sigma_p: Array, dt: float
) -> None:
    """Set the covariance rows of jst to the a posteriori steady state of P (m, 3, 3) and the
    noise rows to the model."""
    S = P[:, 0, 0] + sigma_p**2
    K = P[:, :, 0] / S[:, None]
    Pp = P - K[:, :, None] * P[:, None, 0, :]
    for r, (i, j) in enumerate(((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))):
        jst[J_P + r] = Pp[:, i, j]
        jst[J_PS + r] = Pp[:, i, j]
    jst[J_Q] = (dt * sigma_u) ** 2
    jst[J_Q + 1] = q_d
    jst[J_Q + 2] = q_s
    jst[J_R] = sigma_p**2
    jst[J_L : J_L + 3] = K.T
    jst[J_F] = 1.0


@njit(cache=True)
def jump_filter_warm(jst, misc, c, y):  # type: ignore[no-untyped-def]
    """Warm start of channel c: p̂ = y, d̂ = ḋ̂ = 0, no candidates, covariance the steady one
    plus the prior of the start: R on p̂ (one measurement) and the jump prior V on d̂ (a log
    may start in contact) when ``misc[8]`` is set; then the time-varying filter converges."""
    jst[J_X, c] = y
    jst[J_X + 1, c] = 0.0
    jst[J_X + 2, c] = 0.0
    for r in range(6):
        jst[J_P + r, c] = jst[J_PS + r, c]
    jst[J_F, c] = 1.0
    if misc[8] > 0.0:
        jst[J_P, c] += jst[J_R, c]
        jst[J_P + 3, c] += misc[8] * jst[J_V, c]
        jst[J_F, c] = 0.0
    misc[0] = -1.0


@njit(cache=True, error_model="numpy")
def jump_filter_step(jst, sig, ring, tot, misc, y, u, dt, warm):  # type: ignore[no-untyped-def]
    """One sample of every channel c (measured momenta y, input rates u (m,)): the Kalman
    step (steady gains while P is at its steady state, else the time-varying update) and the
    GLR accumulation of every candidate onset, then :func:`glr_decide` (module doc). One
    function for all channels: a call per channel would cost reference counting."""
    m = y.shape[0]
    if warm:
        for c in range(m):
            jump_filter_warm(jst, misc, c, y[c])
        glr_decide(jst, sig, ring, tot, misc, m)
        return
    h = 0.5 * dt * dt
    # a gap (lost samples, a stalled logger): the steady gains and the GLR signatures are the
    # design period's. The step's process noise grows with its length (the walks' by r, the
    # input's by r²), the covariance update is time-varying, and the candidate onsets restart
    # (their innovations no longer follow the signatures); the GLR transient mode then holds
    # new candidates until the covariance is back near its steady state.
    r = dt / misc[11] if misc[11] > 0.0 else 1.0
    gap = r > GAP_RATIO
    if gap:
        misc[0] = -1.0
        for c in range(m):
            jst[J_F, c] = 0.0
    W = ring.shape[1]
    head = int(misc[1])
    kappa = misc[3]
    off = W - 1 - head
    for c in range(m):
        u_c = u[c]
        y_c = y[c]
        x0, x1, x2 = jst[J_X, c], jst[J_X + 1, c], jst[J_X + 2, c]
        # predict: x' = A x + [dt u, 0, 0]
        x0 = x0 + dt * (u_c + x1) + h * x2
        x1 = x1 + dt * x2
        e = y_c - x0
        if jst[J_F, c] == 1.0:  # steady covariance: the steady gains
            jst[J_X, c] = x0 + jst[J_L, c] * e
            jst[J_X + 1, c] = x1 + jst[J_L + 1, c] * e
            jst[J_X + 2, c] = x2 + jst[J_L + 2, c] * e
        else:  # time-varying Kalman update: P' = A P Aᵀ + Q, gain, a posteriori P
            p00, p01, p02 = jst[J_P, c], jst[J_P + 1, c], jst[J_P + 2, c]
            p11, p12, p22 = jst[J_P + 3, c], jst[J_P + 4, c], jst[J_P + 5, c]
            r0 = (p00 + dt * p01 + h * p02, p01 + dt * p11 + h * p12, p02 + dt * p12 + h * p22)
            r1 = (p01 + dt * p02, p11 + dt * p12, p12 + dt * p22)
            rq = r if gap else 1.0
            a00 = r0[0] + dt * r0[1] + h * r0[2] + jst[J_Q, c] * rq * rq
            a01 = r0[1] + dt * r0[2]
            a02 = r0[2]
            a11 = r1[1] + dt * r1[2] + jst[J_Q + 1, c] * rq
            a12 = r1[2]
            a22 = p22 + jst[J_Q + 2, c] * rq
            S = a00 + jst[J_R, c]
            k0, k1, k2 = a00 / S, a01 / S, a02 / S
            jst[J_X, c] = x0 + k0 * e
            jst[J_X + 1, c] = x1 + k1 * e
            jst[J_X + 2, c] = x2 + k2 * e
            jst[J_P, c] = a00 - k0 * a00
            jst[J_P + 1, c] = a01 - k0 * a01
            jst[J_P + 2, c] = a02 - k0 * a02
            jst[J_P + 3, c] = a11 - k1 * a01
            jst[J_P + 4, c] = a12 - k1 * a02
            jst[J_P + 5, c] = a22 - k2 * a02
            tol = STEADY_TOL
            if (
                abs(jst[J_P, c] - jst[J_PS, c]) <= tol * jst[J_PS, c]
                and abs(jst[J_P + 3, c] - jst[J_PS + 3, c]) <= tol * jst[J_PS + 3, c]
                and abs(jst[J_P + 5, c] - jst[J_PS + 5, c]) <= tol * jst[J_PS + 5, c]
            ):  # back at the steady state: use the steady gains
                for r in range(6):
                    jst[J_P + r, c] = jst[J_PS + r, c]
                jst[J_F, c] = 1.0
        # GLR: the candidate of onset θ lives at ring slot θ mod W (this sample's at ``head``);
        # rows 0 and 6 of sig hold g/S and 1/b by slot (reversed, doubled), so the loop over the
        # slots is contiguous (vectorized); glr_decide masks the slots older than the restart
        ring[c, head] = 0.0
        for s in range(W):  # (indexing, not views: a view costs reference counting)
            a = ring[c, s] + sig[0, c, off + s] * e
            ring[c, s] = a
            tot[s] += max(a * a * sig[6, c, off + s] - kappa, 0.0)
    glr_decide(jst, sig, ring, tot, misc, m)


@njit(cache=True)
def glr_decide(jst, sig, ring, tot, misc, m):  # type: ignore[no-untyped-def]
    """After every channel's :func:`jump_filter_update` of a sample: declare and correct a
    jump when the GLR passes its threshold, and advance the candidate window."""
    W = ring.shape[1]
    nact = int(misc[0])
    head = int(misc[1])
    if misc[6] > 0.0:
        for c in range(m):
            if jst[J_P + 3, c] > misc[6] * jst[J_PS + 3, c]:
                nact = -1  # transient after a correction: the steady signatures do not apply
                break
    best, sb = 0.0, -1
    lmax, sl = 0.0, -1
    off = W - 1 - head
    for s in range(W):
        if (head - s) % W <= nact:
            if tot[s] > best:
                best, sb = tot[s], s
            if tot[s] > 0.0:
                # some channel's l_c passes κ here: the largest (the slots with none are
                # below κ, under any detection threshold; rare without a contact, so the
                # hot loop above carries no max)
                for c in range(m):
                    lc = ring[c, s] * ring[c, s] * sig[6, c, off + s]
                    if lc > lmax:
                        lmax, sl = lc, s
        tot[s] = 0.0
    # the detection's evidence: the largest single-channel statistic max_c,θ l_c(θ) and the
    # level d̂ would take with the jump of its candidate applied (every channel with l_c >= κ,
    # the jump's posterior as below)
    misc[9] = lmax
    misc[10] = (head - sl) % W if sl >= 0 else -1.0
    for c in range(m):
        jst[J_N, c] = jst[J_X + 1, c]
    declare = sb >= 0 and best > misc[2]
    if sl >= 0 and not declare:
        jb = (head - sl) % W
        for c in range(m):
            a = ring[c, sl]
            b = sig[1, c, jb]
            if a * a / b >= misc[3]:
                jst[J_N, c] += sig[3, c, jb] * a / (b + 1.0 / sig[5, c, 0])
    if declare:
        s = sb
        jb = (head - sb) % W
        kappa = misc[7]
        for c in range(m):
            a = ring[c, s]
            b = sig[1, c, jb]
            if a * a / b >= kappa:
                # posterior of the jump under its prior N(0, V_c): shrinks a short window's
                # noisy ML estimate a / b, leaves the rest to the filter (inflated P)
                b = b + 1.0 / sig[5, c, 0]
                nu = a / b
                e0, e1, e2 = sig[2, c, jb], sig[3, c, jb], sig[4, c, jb]
                jst[J_X, c] += e0 * nu
                jst[J_X + 1, c] += e1 * nu
                jst[J_X + 2, c] += e2 * nu
                vb = 1.0 / b
                jst[J_P, c] += e0 * e0 * vb
                jst[J_P + 1, c] += e0 * e1 * vb
                jst[J_P + 2, c] += e0 * e2 * vb
                jst[J_P + 3, c] += e1 * e1 * vb
                jst[J_P + 4, c] += e1 * e2 * vb
                jst[J_P + 5, c] += e2 * e2 * vb
                jst[J_F, c] = 0.0
        misc[0] = -1.0  # restart: the next sample's candidate is the only one
        misc[4] += 1.0
        misc[5] = jb
        for c in range(m):
            jst[J_N, c] = jst[J_X + 1, c]
    if nact < 0:
        misc[0] = -1.0
    misc[0] = min(misc[0] + 1.0, W - 1.0)
    misc[1] = (head + 1) % W


def design_jump_filter(
    noise: MomentumNoise,
    dt: float,
    contact_force: float = 30.0,
    frequency: float = REFERENCE_FREQUENCY,
    hold: float = REFERENCE_HOLD,
    window: int = GLR_WINDOW,
    threshold: float = GLR_THRESHOLD,
    kappa: float = GLR_KAPPA,
    grid: int = 25,
    q_d_ratio: float = 0.0,
    transient: float = GLR_TRANSIENT,
    kappa_correct: float = 0.0,
    jump_scale: float = 1.0,
    start_prior: float = 1.0,
) -> JumpFilterDesign:
    """Gains from the noise model: per channel, the integrated-random-walk intensity q_s
    minimizing the expected squared error over a reference smooth push
    ``D_c (1 − cos 2π f t) / 2`` held ``hold`` s (``D_c = contact_force · lever_c``): its
    tracking error (noise-free response) plus ``hold/dt`` times the residual's noise variance
    (σ_p and σ_u propagated). Steps are left to the GLR (module doc); ``q_d = q_d_ratio · q_s
    · dt⁻²`` adds a random walk of d."""
    if not (dt > 0 and contact_force > 0 and frequency > 0 and hold > 0):
        raise ContactResidualsError("dt, contact_force, frequency and hold must be positive")
    sp = np.maximum(noise.sigma_p, SIGMA_P_FLOOR)
    su = np.maximum(noise.sigma_u, SIGMA_U_FLOOR)
    m = sp.shape[0]
    D = contact_force * noise.lever
    w = 2.0 * np.pi * frequency
    scale = np.logspace(-4.0, 4.0, grid)
    q_s = np.outer(scale, (0.5 * D * w * w) ** 2 * dt).reshape(-1)
    sp_g, su_g, D_g = np.tile(sp, grid), np.tile(su, grid), np.tile(D, grid)
    _, L, _ = steady_state(sp_g, su_g, q_d_ratio * q_s / dt**2, q_s, dt)
    samples = max(int(round(hold / dt)), 10)
    A = _transition(dt)
    x = np.zeros((m * grid, 3))
    p_true, err2 = np.zeros(m * grid), np.zeros(m * grid)
    for k in range(samples):
        d_prev = 0.5 * D_g * (1.0 - np.cos(w * (k - 1) * dt)) if k > 0 else 0.0 * D_g
        p_true = p_true + dt * d_prev
        pred = x @ A.T
        x = pred + L * (p_true - pred[:, 0])[:, None]
        err2 += (0.5 * D_g * (1.0 - np.cos(w * k * dt)) - x[:, 1]) ** 2
    hy, hu = residual_responses(L, dt, 4 * samples)
    var = (hy**2).sum(axis=0) * sp_g**2 + (hu**2).sum(axis=0) * su_g**2
    J = (err2 + samples * var).reshape(grid, m)
    best = np.argmin(J, axis=0) * m + np.arange(m)
    qs = q_s[best]
    return JumpFilterDesign(
        sp, su, q_d_ratio * qs / dt**2, qs, dt, window, threshold, kappa, transient,
        kappa_correct, jump_scale * D, start_prior,
    )  # fmt: skip
