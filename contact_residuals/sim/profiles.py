"""Force profiles of time: world-frame 3-vectors f(t).

* ``sine``: ``offset + amplitude * sin(2π f (t - start) + phase)`` inside ``[start, stop)``;
* ``poly``: quintic smoothstep rise from 0 at ``t0`` to ``peak`` at ``t1``, back to 0 at
  ``t2`` (the paper's §IV press);
* ``step``: 0 before ``t0``, ``value`` from ``t0`` (until ``stop`` when given);
* ``constant``: ``value`` inside ``[start, stop)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["ForceProfile", "PROFILE_KINDS", "smoothstep5"]

Array = NDArray[np.float64]

PROFILE_KINDS = ("sine", "poly", "step", "constant")


def smoothstep5(s: float) -> float:
    """Quintic smoothstep on [0, 1]: zero velocity and acceleration at both ends."""
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


@dataclass(frozen=True)
class ForceProfile:
    """A world-frame force profile f(t) (N).

    Attributes:
        kind: one of :data:`PROFILE_KINDS`.
        vector: amplitude (sine), peak (poly) or value (step, constant), world frame (3,).
        offset: constant added inside the active window (sine only) (3,).
        frequency: Hz (sine).
        phase: rad (sine).
        t0, t1, t2: poly rise start, peak and end times; ``t0`` is the step time.
        start, stop: active window (s); ``stop = inf`` means until the end.
    """

    kind: str
    vector: Array
    offset: Array
    frequency: float = 0.0
    phase: float = 0.0
    t0: float = 0.0
    t1: float = 0.0
    t2: float = 0.0
    start: float = 0.0
    stop: float = math.inf

    def scale(self, t: float) -> float:
        """Scalar factor multiplying :attr:`vector` at time t (sine: without the offset)."""
        if self.kind == "poly":
            if t <= self.t0 or t >= self.t2:
                return 0.0
            if t <= self.t1:
                return smoothstep5((t - self.t0) / (self.t1 - self.t0))
            return smoothstep5((self.t2 - t) / (self.t2 - self.t1))
        if self.kind == "step":
            return 1.0 if self.t0 <= t < self.stop else 0.0
        if not (self.start <= t < self.stop):
            return 0.0
        if self.kind == "sine":
            return math.sin(2.0 * math.pi * self.frequency * (t - self.start) + self.phase)
        return 1.0  # constant

    def __call__(self, t: float) -> Array:
        """The force at time t (3,), world frame."""
        f = self.scale(t) * self.vector
        if self.kind == "sine" and self.start <= t < self.stop:
            f = f + self.offset
        return f
