"""Detection on a still arm with stiction: a push after a push.

A still joint's friction is not a function of its velocity: static friction takes any value
in [−F_s, F_s] that keeps the joint still. When a hand pushes a still arm held by a
position controller and lets go, stiction may hold the arm at an offset; the controller's
torque then stays away from gravity's and the residual of eq. 7 (r ≈ τ_ext + τ_stiction on a
still arm) keeps a constant value |r_j| ≤ F_s,j with no contact at all. Fixed thresholds would
keep that detection on forever and, the flag never dropping, hide the next push.

The residual is therefore compared with a *stiction baseline* b (n,) (causal, per sample):

* while every joint is still (|q̇_j| < ``still_velocity``) and the residual has stayed
  steady (max − min of its ``smooth_s`` moving average over the last ``hold_s`` seconds
  below ``steady_band``) the baseline takes the residual's mean over that window on each
  joint whose |mean| ≤ F_s,j (a value stiction can hold; beyond it the torque is a contact,
  whatever the motion); during the log's first ``hold_s`` seconds, while the arm is still,
  the smoothed residual itself (the arm as found, the observer still rising from r = 0);
* while the arm moves, b = 0 (kinetic friction is in the model);

and the detector (:class:`~contact_residuals.contacts.detection.ContactDetector`, its
thresholds from the first ``calibration_time`` seconds) runs on r − b. A new push changes r
from the held value: a new detection. A detection ends ``hold_s`` after the residual settles
(the push released), even if stiction holds an offset. The price, stated: a constant force
within the stiction band, on a still arm, held steady for longer than ``hold_s``, is
indistinguishable from stiction and stops being flagged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_residuals.contacts.detection import ContactDetector, DetectorConfig
from contact_residuals.errors import ContactResidualsError

__all__ = ["StictionConfig", "stiction_baseline", "detect_with_stiction"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class StictionConfig:
    """Stiction handling of the detection on a still arm (module docstring).

    Attributes:
        static_friction: F_s per joint (N·m), scalar or (n,): the largest torque stiction
            holds (the calibration's Coulomb level is a lower bound; breakaway is often
            1.2-1.5 times it).
        still_velocity: |q̇| below which a joint is still, rad/s.
        hold_s: how long the residual must stay steady before it is taken as stiction, s.
        steady_band: largest max − min of the smoothed residual over ``hold_s`` counted as
            steady, N·m, scalar or (n,); None: 0.2 F_s + 0.2 N·m (small against what
            stiction can hold; the residual of a still joint carries the model's Coulomb
            term on velocity noise).
        smooth_s: moving-average length of the steadiness test, s.
    """

    static_friction: float | tuple[float, ...]
    still_velocity: float = 0.005
    hold_s: float = 0.5
    steady_band: float | tuple[float, ...] | None = None
    smooth_s: float = 0.1

    def check(self, n: int) -> tuple[Array, Array]:
        fs = np.broadcast_to(np.asarray(self.static_friction, dtype=float), (n,)).copy()
        if self.steady_band is None:
            band = 0.2 * fs + 0.2
        else:
            band = np.broadcast_to(np.asarray(self.steady_band, dtype=float), (n,)).copy()
        if np.any(fs < 0) or np.any(band <= 0):
            raise ContactResidualsError("static_friction must be >= 0 and steady_band > 0")
        if not (self.still_velocity > 0 and self.hold_s > 0):
            raise ContactResidualsError("still_velocity and hold_s must be > 0")
        return fs, band


def stiction_baseline(
    time: ArrayLike, dq: ArrayLike, r: ArrayLike, config: StictionConfig
) -> Array:
    """The causal stiction baseline b (T, n) of a residual r (T, n) (module docstring).

    Args:
        time: (T,) s; dq: (T, n) joint velocities; r: (T, n) the fixed-base residual.
        config: the stiction settings.
    """
    t = np.asarray(time, dtype=float)
    v = np.asarray(dq, dtype=float)
    x = np.asarray(r, dtype=float)
    T, n = x.shape
    if v.shape != (T, n) or t.shape != (T,):
        raise ContactResidualsError(f"dq and r must be (T, n) = {x.shape}, time (T,)")
    fs, band = config.check(n)
    # causal moving average (the steadiness test) and running sums (the window means)
    cum = np.concatenate([np.zeros((1, n)), np.cumsum(x, axis=0)])
    m = max(1, int(round(config.smooth_s / max(float(np.median(np.diff(t))), 1e-9))))
    lo = np.maximum(np.arange(T) - m + 1, 0)
    xs = (cum[np.arange(T) + 1] - cum[lo]) / (np.arange(T) + 1 - lo)[:, None]
    b = np.zeros((T, n))
    cur = np.zeros(n)
    start = 0  # first sample of the current still stretch
    at_start = True  # still since the log began: no contact before the first push is known
    for k in range(T):
        if np.any(np.abs(v[k]) >= config.still_velocity):
            cur[:] = 0.0
            start = k + 1
            at_start = False
            b[k] = cur
            continue
        a = int(np.searchsorted(t, t[k] - config.hold_s, side="left"))
        if at_start and t[k] - t[0] < config.hold_s:
            # the still arm as found: its smoothed residual (not the mean since the log's
            # start, which holds the observer's rise from r = 0)
            mean = xs[k]
            take = np.abs(mean) <= fs
            cur[take] = mean[take]
        elif a >= start and t[k] - t[a] >= config.hold_s - 1e-9:
            # the steady window: the last hold_s seconds, all of them still
            seg = xs[a : k + 1]
            mean = (cum[k + 1] - cum[a]) / (k + 1 - a)
            steady = (seg.max(axis=0) - seg.min(axis=0)) <= band
            take = steady & (np.abs(mean) <= fs)
            cur[take] = mean[take]
        b[k] = cur
    return b


def detect_with_stiction(
    time: ArrayLike,
    dq: ArrayLike,
    r: ArrayLike,
    config: StictionConfig,
    detector: DetectorConfig | None = None,
) -> tuple[NDArray[np.bool_], Array, ContactDetector]:
    """Flags (T,) of a still-arm-aware detection on r − b, the baseline b and the detector
    (its thresholds calibrated on the first seconds of r − b)."""
    b = stiction_baseline(time, dq, r, config)
    d = np.asarray(r, dtype=float) - b
    det = ContactDetector.calibrate(d, time, detector)
    return det.run(d), b, det
