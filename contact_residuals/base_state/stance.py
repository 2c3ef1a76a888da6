"""Stance detection from the foot F/T sensors: normal force with hysteresis.

A foot is in stance while the F/T normal force (the sensor's z axis, the sole normal
pointing into the foot) stays above ``off`` after having exceeded ``on`` (hysteresis, so
that a foot carrying a force near one threshold does not chatter), and the tangential force
stays inside the friction cone ``|f_t| ≤ μ f_n`` (a foot pushed sideways beyond it is about
to slip). The compiled estimator calls :func:`stance_step`; :func:`detect_stance` runs the
same rule over a log for tests and plots.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from contact_residuals.errors import ContactResidualsError

__all__ = ["StanceThresholds", "stance_step", "detect_stance"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class StanceThresholds:
    """Hysteresis thresholds of the stance detector.

    Attributes:
        on: normal force (N) above which a foot enters stance.
        off: normal force (N) below which a foot in stance leaves it (``off < on``).
        friction: μ of the friction-cone test ``|f_t| ≤ μ f_n``.
    """

    on: float
    off: float
    friction: float = 0.6

    def __post_init__(self) -> None:
        if not (0.0 <= self.off < self.on) or not np.isfinite(self.on):
            raise ContactResidualsError(
                f"stance thresholds need 0 <= off < on, got on={self.on}, off={self.off}"
            )
        if not self.friction > 0.0:
            raise ContactResidualsError(f"stance friction must be > 0, got {self.friction}")

    @classmethod
    def for_weight(cls, weight: float) -> StanceThresholds:
        """Default thresholds for a robot of the given weight (N): on 10 %, off 4 %."""
        return cls(on=0.10 * weight, off=0.04 * weight)


@njit(inline="always", cache=True)
def stance_step(in_stance, fx, fy, fz, on, off, mu):  # type: ignore[no-untyped-def]
    """Next stance flag (bool) of one foot from its F/T force (sensor frame, N)."""
    ft = np.sqrt(fx * fx + fy * fy)
    if in_stance:
        return fz >= off and ft <= mu * fz
    return fz > on and ft <= mu * fz


@njit(cache=True)
def _detect(ftf, on, off, mu, out):  # type: ignore[no-untyped-def]
    T, k = ftf.shape[0], ftf.shape[1]
    for f in range(k):
        s = False
        for t in range(T):
            s = stance_step(s, ftf[t, f, 0], ftf[t, f, 1], ftf[t, f, 2], on, off, mu)
            out[t, f] = s


def detect_stance(ft_force: Array, thresholds: StanceThresholds) -> NDArray[np.bool_]:
    """Stance flags (T, k) of a log's F/T forces (T, k, 3), sensor frames.

    Raises:
        ContactResidualsError: wrong shape.
    """
    f = np.ascontiguousarray(ft_force, dtype=float)
    if f.ndim != 3 or f.shape[2] != 3:
        raise ContactResidualsError(f"ft_force must have shape (T, k, 3), got {f.shape}")
    out = np.zeros(f.shape[:2], dtype=np.bool_)
    _detect(f, thresholds.on, thresholds.off, thresholds.friction, out)
    return out
