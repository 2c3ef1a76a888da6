"""Alignment of a topic onto the joint-state clock: linear interpolation, slerp for
quaternions, a hold of at most one period where a message is missing.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    pass

Array = NDArray[np.float64]


# ---------------------------------------------------------------------------- resampling
def _slerp(q0: Array, q1: Array, w: Array) -> Array:
    """Row-wise slerp between unit quaternions (x, y, z, w), shortest arc; (N, 4)."""
    dot = np.einsum("ij,ij->i", q0, q1)
    q1 = np.where(dot[:, None] < 0.0, -q1, q1)
    dot = np.abs(dot).clip(-1.0, 1.0)
    theta = np.arccos(dot)
    small = theta < 1e-6
    s = np.sin(theta)
    s_safe = np.where(small, 1.0, s)
    a = np.where(small, 1.0 - w, np.sin((1.0 - w) * theta) / s_safe)
    b = np.where(small, w, np.sin(w * theta) / s_safe)
    out = a[:, None] * q0 + b[:, None] * q1
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    return out


def resample_topic(
    t: NDArray[np.int64],
    s: NDArray[np.int64],
    v: Array,
    max_gap_ns: int,
    hold_ns: int,
    quat: slice | None = None,
) -> tuple[Array, NDArray[np.bool_]]:
    """Values of a topic (stamps ``s``, rows ``v``) at times ``t``, and which are covered.

    Linear interpolation (slerp on the ``quat`` columns) between bracketing messages at most
    ``max_gap_ns`` apart; otherwise the nearest message held for at most ``hold_ns``.
    """
    N = t.shape[0]
    out = np.zeros((N, v.shape[1]))
    ok = np.zeros(N, dtype=bool)
    if s.shape[0] == 0 or N == 0:
        return out, ok
    i = np.searchsorted(s, t, side="right") - 1
    inner = (i >= 0) & (i < s.shape[0] - 1)
    ii = np.where(inner, i, 0)
    span = s[np.minimum(ii + 1, s.shape[0] - 1)] - s[ii]
    interp = inner & (span <= max_gap_ns) & (span > 0)
    if interp.any():
        a, b = ii[interp], ii[interp] + 1
        w = (t[interp] - s[a]).astype(np.float64) / (s[b] - s[a]).astype(np.float64)
        out[interp] = v[a] + w[:, None] * (v[b] - v[a])
        if quat is not None:
            out[np.flatnonzero(interp)[:, None], np.arange(v.shape[1])[quat]] = _slerp(
                v[a][:, quat], v[b][:, quat], w
            )
        ok[interp] = True
    rest = ~interp
    if rest.any():
        tr = t[rest]
        ir = i[rest]
        before = np.clip(ir, 0, s.shape[0] - 1)
        after = np.clip(ir + 1, 0, s.shape[0] - 1)
        d_before = np.where(ir >= 0, tr - s[before], np.iinfo(np.int64).max)
        d_after = np.where(ir + 1 < s.shape[0], s[after] - tr, np.iinfo(np.int64).max)
        use_after = d_after < d_before
        near = np.where(use_after, after, before)
        dist = np.minimum(d_before, d_after)
        held = dist <= hold_ns
        idx = np.flatnonzero(rest)
        out[idx[held]] = v[near[held]]
        ok[idx[held]] = True
    return out, ok
