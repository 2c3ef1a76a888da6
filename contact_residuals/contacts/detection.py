"""Contact detection from the residuals: calibrated thresholds with hysteresis.

The residuals are first-order filtered estimates of the unknown contact effects (eq. 12, 17),
so when no unknown contact acts they only show noise and model error. A contact is flagged
when any channel leaves its no-contact band:

* per channel c, on a contact-free calibration window (default: the first second),
  ``bias_c = mean``, ``σ_c = std`` and the on-threshold
  ``on_c = max(|bias_c| + n_sigma σ_c, floor_c)``; the off-threshold is ``off_ratio · on_c``;
* optionally the signals are first smoothed by a causal moving average of ``smoothing``
  samples (the external residual of a K = 50 s⁻¹ observer carries several newtons of white
  noise from the base-velocity noise, which a 10-20 ms average removes);
* hysteresis: the flag turns on when a channel exceeds ``on`` for ``min_on`` consecutive
  samples and turns off when every channel stays below ``off`` for ``min_off`` samples;
* optionally (:meth:`ContactDetector.with_transient`) the thresholds are raised at the start
  of a run by a known, decaying error of the inputs (an estimated base state converging);
* optionally (:meth:`ContactDetector.with_jumps`, the Kalman observer's GLR, Willsky & Jones
  1976) a sample also counts as above when the observer's multichannel jump statistic
  passes its threshold (a false-alarm rate from the noise model,
  :func:`~contact_residuals.observers.jump_filter.glr_detection_threshold`) *and* the
  residual with that jump applied leaves the on-band on some channel, for ``min_on``
  samples as the thresholds need (a single outlying innovation — an estimated base state's
  step, a contact event of the simulator's feet — passes the GLR of the latest candidate
  for one sample only): a step is then seen as soon as its innovations are significant,
  before the filtered and averaged residual has risen; the jumped level above the
  off-band keeps a raised flag up.

:class:`ContactDetector` works sample by sample (streaming) and on a (T, channels) batch with
identical results; :func:`detection_delay` measures the delay against a truth onset.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_residuals.errors import ContactResidualsError

__all__ = [
    "DetectorConfig",
    "ContactDetector",
    "calibrate_detector",
    "detect_contacts",
    "detection_delay",
    "contact_intervals",
    "false_detections",
    "starts_in_contact",
    "moving_average",
]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class DetectorConfig:
    """Detector parameters.

    Attributes:
        calibration_time: length of the contact-free window at the start of a log, s.
        n_sigma: on-threshold margin in calibration standard deviations.
        floor: absolute minimum on-threshold, scalar or per channel (units of each channel).
        off_ratio: off-threshold as a fraction of the on-threshold (hysteresis), in (0, 1].
        min_on: consecutive samples above ``on`` needed to raise the flag.
        min_off: consecutive samples below ``off`` needed to drop it.
        smoothing: causal moving-average length applied before thresholding, samples (1: none).
        ignore_first: samples at the start never flagged (observer warm-up).
    """

    calibration_time: float = 1.0
    n_sigma: float = 6.0
    floor: float | tuple[float, ...] = 0.5
    off_ratio: float = 0.6
    min_on: int = 3
    min_off: int = 20
    smoothing: int = 15
    ignore_first: int = 50

    def check(self) -> None:
        if not self.calibration_time > 0:
            raise ContactResidualsError("calibration_time must be > 0")
        if not self.n_sigma >= 0:
            raise ContactResidualsError("n_sigma must be >= 0")
        if not 0 < self.off_ratio <= 1:
            raise ContactResidualsError(f"off_ratio must be in (0, 1], got {self.off_ratio}")
        if self.min_on < 1 or self.min_off < 1 or self.smoothing < 1:
            raise ContactResidualsError("min_on, min_off and smoothing must be >= 1 sample")


def _signals(signals: ArrayLike) -> Array:
    x = np.asarray(signals, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2:
        raise ContactResidualsError(f"signals must be (T, channels), got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ContactResidualsError("signals contain NaN or Inf")
    return x


def moving_average(x: Array, m: int) -> Array:
    """Causal moving average over the last m samples (fewer at the start) of (T, ...) x."""
    if m <= 1:
        return x
    c = np.cumsum(x, axis=0)
    out = c.copy()
    out[m:] = c[m:] - c[:-m]
    counts = np.minimum(np.arange(1, x.shape[0] + 1), m)[:, None]
    return out / counts


class ContactDetector:
    """Threshold detector with hysteresis on residual channels (batch and streaming).

    Build it with :meth:`calibrate` (or :func:`calibrate_detector`) on a contact-free
    window, then call :meth:`update` per sample or :meth:`run` on a batch.

    Attributes:
        bias: per-channel calibration mean (subtracted before thresholding).
        sigma: per-channel calibration standard deviation (of the smoothed signals).
        on, off: per-channel thresholds on ``|x − bias|``.
        config: the parameters.
    """

    def __init__(
        self,
        bias: ArrayLike,
        sigma: ArrayLike,
        on: ArrayLike,
        off: ArrayLike,
        config: DetectorConfig | None = None,
    ) -> None:
        self.config = config or DetectorConfig()
        self.config.check()
        self.bias = np.asarray(bias, dtype=float).reshape(-1)
        self.sigma = np.asarray(sigma, dtype=float).reshape(-1)
        self.on = np.asarray(on, dtype=float).reshape(-1)
        self.off = np.asarray(off, dtype=float).reshape(-1)
        c = self.bias.size
        if not (self.sigma.size == self.on.size == self.off.size == c):
            raise ContactResidualsError("bias, sigma, on and off must have one value per channel")
        if np.any(self.on <= 0) or np.any(self.off > self.on):
            raise ContactResidualsError("thresholds must satisfy 0 < off <= on per channel")
        self.transient = np.zeros((0, c))
        self._on_t = self._off_t = np.zeros((0, c))
        self.jump_threshold = float("inf")
        self.reset()

    def with_jumps(self, threshold: float) -> ContactDetector:
        """This detector (a copy) with the GLR jump evidence of :meth:`run` / :meth:`update`
        counted at ``threshold`` on the jump statistic (module docstring; inf: off)."""
        if not threshold > 0:
            raise ContactResidualsError("jump threshold must be > 0")
        det = self._copy()
        det.jump_threshold = float(threshold)
        return det

    def _copy(self) -> ContactDetector:
        det = ContactDetector(self.bias, self.sigma, self.on, self.off, self.config)
        det.transient, det._on_t, det._off_t = self.transient, self._on_t, self._off_t
        det.jump_threshold = self.jump_threshold
        return det

    def with_transient(
        self, extra_sigma: ArrayLike, off_extra_sigma: ArrayLike | None = None
    ) -> ContactDetector:
        """This detector with thresholds raised while its inputs converge.

        ``extra_sigma`` (T0, channels) is the std of a transient error of the smoothed
        residuals in the first T0 samples of a run (e.g. from a base-state estimator's
        covariance while it converges); there ``on_k = √(on² + (n_sigma · extra_k)²)`` and
        ``off_k = off_ratio · √(on² + (n_sigma · off_extra_k)²)`` (``off_extra_sigma``, same
        shape, ≤ ``extra_sigma``; default: it, i.e. ``off_k = off_ratio · on_k``), after it
        the fixed thresholds. A smaller ``off_extra_sigma`` raises only the flag's rise (an
        error that must not start a detection but need not end one).
        """
        x = self._extra(extra_sigma)
        y = x if off_extra_sigma is None else self._extra(off_extra_sigma)
        if y.shape != x.shape or np.any(y > x):
            raise ContactResidualsError("off_extra_sigma must be shaped as extra_sigma and <= it")
        det = self._copy()
        det.transient = x.copy()
        det._on_t = np.sqrt(self.on**2 + (self.config.n_sigma * x) ** 2)
        det._off_t = (self.off / self.on) * np.sqrt(self.on**2 + (self.config.n_sigma * y) ** 2)
        return det

    def _extra(self, extra_sigma: ArrayLike) -> Array:
        x = np.asarray(extra_sigma, dtype=float)
        if x.ndim != 2 or x.shape[1] != self.channels:
            raise ContactResidualsError(
                f"extra_sigma must be (samples, {self.channels}), got shape {x.shape}"
            )
        if not np.all(np.isfinite(x)) or np.any(x < 0):
            raise ContactResidualsError("extra_sigma must be finite and >= 0")
        return x

    def _thresholds(self, k0: int, k1: int) -> tuple[Array, Array]:
        """(on, off) of samples k0..k1-1 of a run, (k1 − k0, channels)."""
        on = np.broadcast_to(self.on, (k1 - k0, self.channels)).copy()
        off = np.broadcast_to(self.off, (k1 - k0, self.channels)).copy()
        t0 = self._on_t.shape[0]
        if k0 < t0:
            e = min(k1, t0)
            on[: e - k0] = self._on_t[k0:e]
            off[: e - k0] = self._off_t[k0:e]
        return on, off

    @property
    def channels(self) -> int:
        return int(self.bias.size)

    @classmethod
    def calibrate(
        cls,
        signals: ArrayLike,
        time: ArrayLike | None = None,
        config: DetectorConfig | None = None,
        dt: float = 1e-3,
    ) -> ContactDetector:
        """Thresholds from the contact-free start of a (T, channels) batch.

        Args:
            signals: residual channels, e.g. ``np.hstack([r_int, r_ext])``.
            time: timestamps (T,); without them samples are ``dt`` apart.
            config: parameters (window length, n_sigma, floor, hysteresis).
            dt: sample period when ``time`` is None.

        Raises:
            ContactResidualsError: bad shapes or a calibration window of < 10 samples.
        """
        cfg = config or DetectorConfig()
        cfg.check()
        x = _signals(signals)
        T = x.shape[0]
        t = np.arange(T) * dt if time is None else np.asarray(time, dtype=float).reshape(-1)
        if t.shape[0] != T:
            raise ContactResidualsError(f"time has {t.shape[0]} samples, signals have {T}")
        sel = t < t[0] + cfg.calibration_time if T else np.zeros(0, dtype=bool)
        if int(sel.sum()) < 10:
            raise ContactResidualsError(
                f"calibration window of {cfg.calibration_time} s holds {int(sel.sum())} samples;"
                " at least 10 are needed"
            )
        xs = moving_average(x, cfg.smoothing)
        # skip the filter's warm-up (observer start and moving average) at the window start
        idx = np.flatnonzero(sel)
        skip = min(len(idx) // 4, max(cfg.smoothing, 50))
        cal = xs[idx[skip:]]
        bias = cal.mean(axis=0)
        sigma = cal.std(axis=0)
        dev = np.abs(cal - bias).max(axis=0)
        floor = np.broadcast_to(np.asarray(cfg.floor, dtype=float), bias.shape)
        on = np.maximum.reduce([cfg.n_sigma * sigma, 1.2 * dev, floor, np.full_like(bias, 1e-9)])
        return cls(bias, sigma, on, cfg.off_ratio * on, cfg)

    @classmethod
    def from_noise(
        cls,
        sigma: ArrayLike,
        config: DetectorConfig | None = None,
        bias: ArrayLike | None = None,
    ) -> ContactDetector:
        """Thresholds from the propagated noise, no calibration window needed.

        ``on_c = max(n_sigma σ_c, floor_c)``: ``sigma`` is the per-channel noise std of the
        *smoothed* residuals (propagated from the sensor noise through the observer and the
        moving average, e.g. :func:`~contact_residuals.observers.kalman.observer_noise_std`),
        ``floor`` the model-error floor. Nothing is estimated from the signals, so a log that
        starts in contact cannot raise its own thresholds.
        """
        cfg = config or DetectorConfig()
        cfg.check()
        s = np.asarray(sigma, dtype=float).reshape(-1)
        if not np.all(np.isfinite(s)) or np.any(s < 0):
            raise ContactResidualsError("noise sigma must be finite and >= 0 per channel")
        b = np.zeros_like(s) if bias is None else np.asarray(bias, dtype=float).reshape(-1)
        floor = np.broadcast_to(np.asarray(cfg.floor, dtype=float), s.shape)
        on = np.maximum.reduce([cfg.n_sigma * s, floor, np.full_like(s, 1e-9)])
        return cls(b, s, on, cfg.off_ratio * on, cfg)

    def reset(self) -> None:
        """Forget the history (flag off, empty smoothing buffer)."""
        m = self.config.smoothing
        self._buf = np.zeros((m, self.channels))
        self._sum = np.zeros(self.channels)
        self._count = 0
        self._pos = 0
        self._flag = False
        self._above = 0
        self._below = 0
        self._seen = 0

    @property
    def flag(self) -> bool:
        return self._flag

    def _jump_tests(
        self, statistic: Array, level: Array, on: Array, off: Array
    ) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        """(above, held) of the GLR evidence: a significant jump whose level leaves the on-
        (off-) band on some channel; statistic (T,), level (T, channels)."""
        sig = statistic > self.jump_threshold
        d = np.abs(level - self.bias)
        return sig & np.any(d > on, axis=1), sig & np.any(d >= off, axis=1)

    def _evidence(
        self, statistic: ArrayLike | None, level: ArrayLike | None, T: int
    ) -> tuple[Array, Array] | None:
        if statistic is None and level is None:
            return None
        if statistic is None or level is None:
            raise ContactResidualsError("the jump evidence needs both statistic and level")
        st = np.asarray(statistic, dtype=float).reshape(-1)
        lv = np.asarray(level, dtype=float)
        if st.shape != (T,) or lv.shape != (T, self.channels):
            raise ContactResidualsError(
                f"jump evidence must be ({T},) and ({T}, {self.channels}), got "
                f"{st.shape} and {lv.shape}"
            )
        return st, lv

    def update(
        self, x: ArrayLike, jump_statistic: float = 0.0, jump_level: ArrayLike | None = None
    ) -> bool:
        """Process one sample (channels,); returns the contact flag. ``jump_statistic`` and
        ``jump_level`` (channels,): the GLR evidence of this sample (:meth:`with_jumps`)."""
        v = np.asarray(x, dtype=float).reshape(-1)
        if v.size != self.channels:
            raise ContactResidualsError(f"sample has {v.size} channels, expected {self.channels}")
        m = self.config.smoothing
        if m > 1:
            self._sum += v - self._buf[self._pos]
            self._buf[self._pos] = v
            self._pos = (self._pos + 1) % m
            self._count = min(self._count + 1, m)
            v = self._sum / self._count
        d = np.abs(v - self.bias)
        on, off = (self.on, self.off)
        if self._seen < self._on_t.shape[0]:
            on, off = self._on_t[self._seen], self._off_t[self._seen]
        self._seen += 1
        above = bool(np.any(d > on))
        below = bool(np.all(d < off))
        if jump_level is not None and jump_statistic > self.jump_threshold:
            up, held = self._jump_tests(
                np.array([jump_statistic]),
                np.asarray(jump_level, dtype=float).reshape(1, -1), on, off,
            )  # fmt: skip
            above, below = above or bool(up[0]), below and not bool(held[0])
        self._step(self._seen > self.config.ignore_first and above, below)
        return self._flag

    def _step(self, above: bool, below: bool) -> None:
        cfg = self.config
        if self._flag:
            self._below = self._below + 1 if below else 0
            if self._below >= cfg.min_off:
                self._flag, self._below, self._above = False, 0, 0
        else:
            self._above = self._above + 1 if above else 0
            if self._above >= cfg.min_on:
                self._flag, self._above, self._below = True, 0, 0

    def run(
        self,
        signals: ArrayLike,
        jump_statistic: ArrayLike | None = None,
        jump_level: ArrayLike | None = None,
    ) -> NDArray[np.bool_]:
        """Flags (T,) of a batch, from a reset detector (same result as :meth:`update`);
        ``jump_statistic`` (T,) and ``jump_level`` (T, channels): the GLR evidence
        (:meth:`with_jumps`; e.g. ``run_kalman_observer(..., evidence=ev)``'s ``glr`` and
        ``glr_level``)."""
        x = _signals(signals)
        if x.shape[1] != self.channels:
            raise ContactResidualsError(
                f"signals have {x.shape[1]} channels, expected {self.channels}"
            )
        ev = self._evidence(jump_statistic, jump_level, x.shape[0])
        self.reset()
        d = np.abs(moving_average(x, self.config.smoothing) - self.bias)
        on, off = self._thresholds(0, x.shape[0])
        above = np.any(d > on, axis=1)
        below = np.all(d < off, axis=1)
        if ev is not None and np.isfinite(self.jump_threshold):
            up, held = self._jump_tests(ev[0], ev[1], on, off)
            above |= up
            below &= ~held
        out = np.zeros(x.shape[0], dtype=bool)
        above[: self.config.ignore_first] = False
        for k in range(x.shape[0]):
            self._step(bool(above[k]), bool(below[k]))
            out[k] = self._flag
        # leave the streaming state consistent with the batch end
        m = self.config.smoothing
        tail = x[-m:] if m > 1 else x[-1:]
        self._buf[: tail.shape[0]] = tail
        self._sum = tail.sum(axis=0)
        self._count = tail.shape[0]
        self._pos = tail.shape[0] % m if m > 1 else 0
        self._seen = x.shape[0]
        return out

    def normalized(self, signals: ArrayLike) -> Array:
        """``|smoothed x − bias| / on`` per channel (> 1: above the on-threshold)."""
        x = _signals(signals)
        on, _ = self._thresholds(0, x.shape[0])
        return np.abs(moving_average(x, self.config.smoothing) - self.bias) / on


def calibrate_detector(
    signals: ArrayLike,
    time: ArrayLike | None = None,
    config: DetectorConfig | None = None,
    **overrides: float,
) -> ContactDetector:
    """:meth:`ContactDetector.calibrate` with config fields given as keywords."""
    cfg = config or DetectorConfig()
    if overrides:
        cfg = DetectorConfig(**{**cfg.__dict__, **overrides})
    return ContactDetector.calibrate(signals, time, cfg)


def detect_contacts(
    signals: ArrayLike,
    time: ArrayLike | None = None,
    config: DetectorConfig | None = None,
) -> tuple[NDArray[np.bool_], ContactDetector]:
    """Calibrate on the start of the batch and flag every sample: ``(flags (T,), detector)``."""
    det = ContactDetector.calibrate(signals, time, config)
    return det.run(signals), det


def contact_intervals(flags: ArrayLike, time: ArrayLike) -> list[tuple[float, float]]:
    """``[(t_on, t_off), ...]`` of the flagged runs (t_off: first unflagged sample or end)."""
    f = np.asarray(flags, dtype=bool).reshape(-1)
    t = np.asarray(time, dtype=float).reshape(-1)
    if f.shape != t.shape:
        raise ContactResidualsError("flags and time must have the same length")
    d = np.diff(np.concatenate([[0], f.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    return [
        (float(t[a]), float(t[b]) if b < t.size else float(t[-1]))
        for a, b in zip(starts, stops, strict=True)
    ]


def detection_delay(
    flags: ArrayLike, time: ArrayLike, onset: float, max_delay: float = 0.5
) -> float:
    """Delay from a truth onset to the first flagged sample at or after it, s.

    Returns NaN when nothing is flagged within ``max_delay``.
    """
    f = np.asarray(flags, dtype=bool).reshape(-1)
    t = np.asarray(time, dtype=float).reshape(-1)
    sel = np.flatnonzero(f & (t >= onset - 1e-12) & (t <= onset + max_delay))
    return float(t[sel[0]] - onset) if sel.size else float("nan")


def false_detections(flags: ArrayLike, time: ArrayLike, quiet: list[tuple[float, float]]) -> int:
    """Number of flag rising edges inside contact-free intervals ``[(t0, t1), ...]``."""
    f = np.asarray(flags, dtype=bool).reshape(-1)
    t = np.asarray(time, dtype=float).reshape(-1)
    rise = np.flatnonzero(np.diff(np.concatenate([[False], f]).astype(np.int8)) == 1)
    count = 0
    for t0, t1 in quiet:
        count += int(np.sum((t[rise] >= t0) & (t[rise] < t1)))
        # a flag already on when the quiet interval starts counts too
        k = np.searchsorted(t, t0)
        if k < t.size and f[k] and t[k] < t1 and not np.any((t[rise] >= t0) & (t[rise] < t1)):
            count += 1
    return count


def starts_in_contact(flags: ArrayLike, config: DetectorConfig | None = None) -> bool:
    """True when the contact flag is up as early as the detector allows (the first sample
    after the warm-up ``ignore_first`` + ``min_on`` + ``smoothing``): the log starts in contact."""
    cfg = config or DetectorConfig()
    f = np.asarray(flags, dtype=bool).reshape(-1)
    k = cfg.ignore_first + cfg.min_on + cfg.smoothing
    return bool(f.size > k and f[k])
