"""The reference first-order filter ṙ = K (x − r): ground truth as the residuals should see it.

The residuals of the paper (eq. 11, 16, 7) are first-order low-pass filters of the quantity
they estimate, so a fair comparison passes the ground truth through the same filter. This module
does that *without* the observers (it only knows the filter's transfer function), which is what
makes it a reference. The discrete filter is exact for the stated input between samples:

* ``hold="linear"``: x is linear between samples. With ``a = exp(−K dt)`` and
  ``b = (1 − a) / (K dt)``: ``r_k = a r_{k−1} + (1 − b) x_k + (b − a) x_{k−1}``.
* ``hold="previous"``: x is held at ``x_{k−1}`` over ``[t_{k−1}, t_k)`` (a zero-order hold, the
  simulator's convention for the external forces): ``r_k = a r_{k−1} + (1 − a) x_{k−1}``.

Both start from ``r_0 = 0`` (the observers start at rest with a zero residual).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["HOLDS", "first_order_filter", "reference_hold_of"]

Array = NDArray[np.float64]

#: Accepted input models between samples.
HOLDS = ("linear", "previous")


def _coefficients(gain: float, dt: float, hold: str) -> tuple[list[float], list[float]]:
    """(numerator, denominator) of the discrete filter for one channel."""
    a = float(np.exp(-gain * dt))
    if hold == "previous":
        return [0.0, 1.0 - a], [1.0, -a]
    b = (1.0 - a) / (gain * dt)
    return [1.0 - b, b - a], [1.0, -a]


def first_order_filter(
    x: ArrayLike,
    gain: float | ArrayLike,
    time: ArrayLike | None = None,
    *,
    dt: float | None = None,
    hold: str = "linear",
) -> Array:
    """Filter samples through ṙ = K (x − r), exactly for the given inter-sample model.

    Args:
        x: (T, ...) samples; the filter runs along axis 0, independently per channel.
        gain: K (1/s) > 0, a scalar or one value per channel of the last axis.
        time: (T,) sample times (s); non-uniform times are handled sample by sample.
        dt: the sampling period when ``time`` is not given.
        hold: ``"linear"`` or ``"previous"`` (see the module docstring).

    Returns:
        r (same shape as x, float), with ``r[0] = 0``.

    Raises:
        ValueError: bad hold, non-positive gain or period, or neither ``time`` nor ``dt``.
    """
    if hold not in HOLDS:
        raise ValueError(f"hold must be one of {HOLDS}, got {hold!r}")
    xa = np.asarray(x, dtype=float)
    if xa.ndim == 0:
        raise ValueError("x must have a time axis")
    T = xa.shape[0]
    shape = xa.shape
    flat = xa.reshape(T, -1)
    C = flat.shape[1]
    g = np.asarray(gain, dtype=float)
    if g.ndim == 0:
        gains = np.full(C, float(g))
    else:
        last = shape[-1] if xa.ndim > 1 else 1
        if g.shape != (last,):
            raise ValueError(f"gain must be a scalar or have {last} values, got {g.shape}")
        gains = np.broadcast_to(g, shape[1:] if xa.ndim > 1 else (1,)).reshape(C)
    if np.any(~np.isfinite(gains)) or np.any(gains <= 0):
        raise ValueError("gains must be positive and finite")
    out = np.zeros_like(flat)
    if T < 2 or C == 0:
        return out.reshape(shape)

    if time is not None:
        t = np.asarray(time, dtype=float)
        if t.shape != (T,):
            raise ValueError(f"time must have shape ({T},), got {t.shape}")
        steps = np.diff(t)
    else:
        if dt is None:
            raise ValueError("give the sample times or the period dt")
        steps = np.full(T - 1, float(dt))
    if np.any(~np.isfinite(steps)) or np.any(steps <= 0):
        raise ValueError("sample times must be strictly increasing")

    h = float(np.median(steps))
    if np.allclose(steps, h, rtol=1e-9, atol=0.0):
        # Uniform sampling: an IIR filter per distinct gain (vectorized over channels).
        from scipy.signal import lfilter  # lazily: scipy.signal takes ~1 s to import

        for K in np.unique(gains):
            cols = np.flatnonzero(gains == K)
            num, den = _coefficients(float(K), h, hold)
            # Transposed direct form state after r_0 = 0: num[1] x_0 − den[1] r_0 = num[1] x_0.
            zi = num[1] * flat[0, cols]
            out[1:, cols], _ = lfilter(num, den, flat[1:, cols], axis=0, zi=zi[None, :])
        return out.reshape(shape)

    # Non-uniform sampling: the same recursion with per-step coefficients.
    for k in range(1, T):
        a = np.exp(-gains * steps[k - 1])
        if hold == "previous":
            out[k] = a * out[k - 1] + (1.0 - a) * flat[k - 1]
        else:
            b = (1.0 - a) / (gains * steps[k - 1])
            out[k] = a * out[k - 1] + (1.0 - b) * flat[k] + (b - a) * flat[k - 1]
    return out.reshape(shape)


def reference_hold_of(metadata: dict[str, Any]) -> str:
    """The inter-sample model of a log's ground truth, from its metadata.

    The simulator holds each external force at ``f(t_k)`` over ``[t_k, t_k + dt)`` and says so
    in ``metadata["conventions"]["external_forces"]``; for that the exact reference is
    ``"previous"``. Without such a statement the truth is assumed linear between samples.

    Args:
        metadata: the log's metadata dictionary (``RobotLog.metadata``).

    Returns:
        ``"previous"`` or ``"linear"``.
    """
    conv = metadata.get("conventions", {}) if isinstance(metadata, dict) else {}
    text = str(conv.get("external_forces", "")) if isinstance(conv, dict) else ""
    return "previous" if "held over" in text else "linear"
