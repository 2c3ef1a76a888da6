"""The smoother's model from the log itself: jumps placed two-sidedly, ḋ intensities fitted.

:mod:`~contact_residuals.observers.smoother` smooths a given model with given jumps. Offline,
both are parameters of the log: :func:`segment` places the contact onsets and releases with
the backward pass's jump statistics (and adds the ones the online GLR missed),
:func:`design_rate_scale` gives the smoother's intensities for the online design's reference
push, :func:`fit_rate` fits them to the log's contacts.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.errors import ContactResidualsError
from contact_residuals.observers.smoother import (
    BLOCK,
    BUF_ROWS,
    SmootherModel,
    check_inputs,
    forward_pass,
    jump_index,
    rts_smooth,
    smooth_pass,
    smoothed_noise_std,
    start_state,
)

__all__ = ["LR_TOLERANCE", "Segmentation", "segment", "design_rate_scale", "fit_rate"]

Array = NDArray[np.float64]

#: log-likelihood tolerance of :func:`fit_rate` (χ²₁ 95 % / 2)
LR_TOLERANCE = 1.92


@dataclass
class Segmentation:
    """Result of :func:`segment`: smoothed d̂ (T, m), the jump onsets θ (nj,) with their
    channels ``masks`` (nj, m), and how many of them the two-sided test added."""

    d: Array
    onsets: NDArray[np.int64]
    masks: Array
    added: int


def _peaks(L: Array, radius: int, threshold: float) -> NDArray[np.int64]:
    """Samples where L > threshold is the maximum within ± radius."""
    from scipy.ndimage import maximum_filter1d

    top = maximum_filter1d(L, size=2 * radius + 1, mode="constant")
    return np.flatnonzero((L > threshold) & (L >= top))


def segment(
    model: SmootherModel,
    y: Array,
    u: Array,
    onsets: Any = (),
    window: int = 40,
    threshold: float = 200.0,
    kappa: float = 9.0,
    iterations: int = 6,
) -> Segmentation:
    """Smoothing with the jumps of d placed two-sidedly (offline segmentation).

    The backward pass gives, at every transition k, the score of a jump of d_c and its
    variance (λ_k,d and Λ_k,dd): ``l_c(k) = λ_k,d² / Λ_k,dd`` is the likelihood ratio of a
    jump at k given the *whole* log (χ²₁ without one; the smoothed-disturbance test of
    structural breaks, de Jong 1989), the two-sided counterpart of the online GLR's
    ``a_c² / b_c``. As online, a contact is a common onset: ``L(k) = Σ_c max(l_c(k) − κ, 0)``.

    1. Without jumps: every online onset θ moves to the maximum of L within ± ``window`` of
       its transition (the online estimate sees W samples after it, this one all), its
       channels are those with ``l_c > κ`` (all when none is); every other maximum of L
       above ``threshold`` (± 5 windows) is a jump the online GLR missed (a small push).
    2. With those jumps, again: new maxima of L above the threshold, away (≥ window) from the
       jumps found, are added; until none (``iterations`` at most).

    The threshold and κ are the online GLR's (``GLR_THRESHOLD``, ``GLR_KAPPA``).
    """
    y, u = check_inputs(model, y, u)
    T, m = y.shape
    x0, P0, _ = start_state(model, y, None)
    found: list[int] = []  # transitions b = θ − 1 of the jumps
    masks: list[Array] = []
    online = sorted({int(t) - 1 for t in np.asarray(onsets, dtype=np.int64).reshape(-1)})
    added = 0

    def run(variance: bool) -> tuple[Array, Array]:
        ons = np.array(found, dtype=np.int64) + 1
        idx, mask = jump_index(T, ons, m, np.array(masks) if masks else None)
        d, _, stat, _ = smooth_pass(model, y, u, idx, mask, x0.copy(), P0.copy(), False, variance,
                             -1, BLOCK)  # fmt: skip
        return d, stat

    for it in range(iterations):
        d, stat = run(True)
        L = np.maximum(stat - kappa, 0.0).sum(axis=1)
        L[:1] = 0.0
        new: list[int] = []
        if it == 0:
            for b in online:
                lo, hi = max(1, b - window), min(T, b + window + 1)
                if lo < hi:
                    k = lo + int(np.argmax(L[lo:hi]))
                    new.append(k if L[k] > 0.0 else b)
        taken = np.array(sorted(found + new), dtype=np.int64)
        n_online = len(new)
        for k in _peaks(L, 5 * window if it == 0 else window, threshold):
            if not (taken.size and np.min(np.abs(taken - k)) < window):
                new.append(int(k))
        added += len(new) - n_online
        new = sorted(set(new) - set(found))
        if not new:
            break
        found += new
        masks += [_mask(stat[k], kappa) for k in new]
    else:
        d, _ = run(False)
    order = np.argsort(found)
    ons = np.array(found, dtype=np.int64)[order] + 1
    mk = np.array(masks)[order] if found else np.zeros((0, m))
    return Segmentation(d, ons, mk, added)


def _mask(stat: Array, kappa: float) -> Array:
    on = stat > kappa
    return (on if on.any() else np.ones_like(on)).astype(float)


def design_rate_scale(
    model: SmootherModel,
    D: Array,
    frequency: float = 1.0,
    hold: float = 1.0,
    grid: Any = None,
) -> Array:
    """Per-channel scale of the ḋ intensity q_s for the *smoother*, by the online design's
    criterion (:func:`~contact_residuals.observers.jump_filter.design_jump_filter`) on the
    smoothed estimate: the squared error of the smoothed reference push
    ``D_c (1 − cos 2π f t) / 2`` held ``hold`` s (noise-free, from 0.5 s before to 0.5 s after
    it: a two-sided estimate errs before the onset too) plus ``hold/dt`` times the smoothed
    noise variance. A smoother averages both sides and has no lag to trade against, so its
    best intensity is lower than the filter's."""
    scales = np.logspace(-3.0, 1.0, 17) if grid is None else np.asarray(grid, dtype=float)
    m, G, dt = model.m, scales.size, model.dt
    R, V = np.tile(model.R, G), np.tile(model.V, G)
    sp, su = np.sqrt(R), np.sqrt(np.tile(model.Q[0], G)) / dt
    q_s = np.outer(scales, model.Q[2]).reshape(-1)
    tiled = SmootherModel.from_noise(sp, su, np.tile(model.Q[1], G), q_s, V, 0.0, dt)
    pre, k_hold = int(round(0.5 / dt)), max(int(round(hold / dt)), 10)
    T = 2 * pre + k_hold
    t = (np.arange(T) - pre) * dt
    shape = np.where((t >= 0) & (t < hold), 0.5 * (1.0 - np.cos(2.0 * np.pi * frequency * t)), 0.0)
    Dg = np.tile(np.asarray(D, dtype=float), G)
    d_true = shape[:, None] * Dg[None, :]
    y = np.zeros((T, m * G))
    y[1:] = dt * np.cumsum(d_true[:-1], axis=0)
    steady = tiled.P_steady
    d, _ = rts_smooth(tiled, y, np.zeros_like(y), start=(np.zeros((3, m * G)), steady))
    err2 = ((d - d_true) ** 2).sum(axis=0)
    var = smoothed_noise_std(tiled) ** 2
    J = (err2 + k_hold * var).reshape(G, m)
    return np.asarray(scales[np.argmin(J, axis=0)], dtype=np.float64)


def fit_rate(
    model: SmootherModel,
    y: Array,
    u: Array,
    onsets: Any,
    active: NDArray[np.bool_],
    grid: Any = None,
    margin: int = 200,
    tolerance: float = LR_TOLERANCE,
) -> Array:
    """Per-channel ḋ intensity q_s (m,) from the likelihood of the log's contacts.

    The designed intensity is for a reference push (:func:`design_rate_scale`); a log's own
    contacts vary more slowly or faster, and in many channels (the legs of a pushed torso)
    they barely show. Offline, the intensity is a parameter of the log: per channel the
    member of ``grid × q_s`` maximizing the innovations' likelihood of the filter (with the
    jumps of ``onsets``) over the ``active`` samples (the contacts, where the intensity is
    observable; elsewhere d ≈ 0 drives q_s to 0). Each active run, widened by ``margin``
    samples, starts from the steady state of its grid member (d unknown: + V) at the run's
    measured momentum (the margin is its burn-in: not counted). Cost: the active samples
    × the grid size, vectorized over channels.

    Of the intensities inside the likelihood-ratio interval of the maximum (log-likelihood
    within ``tolerance``: 1.92 = χ²₁(95 %) / 2) the largest is kept: a contact's variations
    that the noise hides from the likelihood (a G1's base moment following its sway after
    an onset) still cost the rigid model's error (G1 6-8 N shoulder sine, r_ext moment:
    9.5 % at the maximum, 6.5 % so).
    """
    scales = np.logspace(-5.0, 1.0, 13) if grid is None else np.asarray(grid, dtype=float)
    y, u = check_inputs(model, y, u)
    T, m = y.shape
    G = scales.size
    act = np.asarray(active, dtype=bool).reshape(-1)
    if act.shape != (T,):
        raise ContactResidualsError(f"smoother: active must be ({T},)")
    if not act[1:].any():
        return model.Q[2].copy()
    tiled = SmootherModel.from_noise(
        np.tile(np.sqrt(model.R), G), np.tile(np.sqrt(model.Q[0]) / model.dt, G),
        np.tile(model.Q[1], G), np.outer(scales, model.Q[2]).reshape(-1),
        np.tile(model.V, G), 0.0, model.dt,
    )  # fmt: skip
    idx, mask = jump_index(T, onsets, m * G)
    f = np.concatenate([[False], act, [False]]).astype(np.int8)
    starts, ends = np.flatnonzero(np.diff(f) == 1), np.flatnonzero(np.diff(f) == -1)
    ll = np.zeros(m * G)
    empty = np.zeros((0, BUF_ROWS, m * G))
    for a, b in zip(starts, ends, strict=True):
        a0 = max(1, a - margin)
        if b - a < 2:
            continue
        yw = np.ascontiguousarray(np.tile(y[a0:b], (1, G)))
        uw = np.ascontiguousarray(np.tile(u[a0:b], (1, G)))
        x = np.zeros((3, m * G))
        x[0] = yw[0]
        P = tiled.P_steady.copy()
        P[3] += tiled.V  # d unknown at the run's start
        jw = np.ascontiguousarray(idx[a0:b])
        k1 = max(1, a - a0)  # burn-in up to the run's start, then the likelihood
        forward_pass(yw, uw, jw, mask, tiled.Q, tiled.R, tiled.V, tiled.dt, x, P, 1, k1, empty, 0,
                 np.zeros(0))  # fmt: skip
        forward_pass(yw, uw, jw, mask, tiled.Q, tiled.R, tiled.V, tiled.dt, x, P, k1, b - a0,
                 empty, 0, ll)  # fmt: skip
    L = ll.reshape(G, m)
    # the most flexible member inside the likelihood-ratio interval of the maximum
    ok = L >= L.max(axis=0) - tolerance
    best = G - 1 - np.argmax(ok[::-1], axis=0)
    return np.asarray(scales[best] * model.Q[2], dtype=np.float64)
