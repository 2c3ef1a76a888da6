"""The sampling clock of a stream whose stamps scatter around a fixed rate.

A robot's real-time loop samples its joints at a fixed rate, but the stamps a bag carries are
often taken off that loop (a ROS publisher thread, a driver's receive time): they scatter by
a fraction of a period around the true instants. Used as the sampling instants, 0.2 ms of
scatter on a 1 kHz stream makes every dt 20 % wrong, and the momentum observers divide
momentum changes by dt (eq. 11, 16). A stream that truly samples unevenly must keep its
stamps. The two are told apart by the intervals' lag-1 autocorrelation:

* stamps s_k = t_k + e_k with a white scatter e_k around a regular clock t_k: consecutive
  intervals share one e_k with opposite signs, so their autocorrelation is −½;
* instants that wander (each period drawn anew): the intervals are independent, ≈ 0.

The model (``clock = "auto"`` decides on the first :data:`FIT_SAMPLES` samples; ``"regular"``
and ``"stamps"`` force it): on a regular clock each sample gets an integer index n_k (a message
lost in between leaves a hole in the indices: a sequence gap stays a gap, its dt is two
periods), the phase ψ_k = s_k − s_0 − P n_k is averaged over ±:data:`PHASE_WINDOW` samples
(a centred, symmetric window: a slow drift of the loop's rate against the stamping clock is
kept, the scatter is averaged out), and the sample time is s_0 + P n_k + ψ̄_k.

Indices: the phase φ_k = s_k − s_0 − P k (k the message count) steps by +P at each lost
message; its running median over ±:data:`MEDIAN_WINDOW` samples keeps the steps and removes
the scatter; the steps are counted against a slowly tracked level (so that the drift is not
mistaken for a loss).

Late deliveries: a logger that stalls and then delivers the samples it buffered in a burst
(intervals of a fraction of a period after one of several) stamps them on arrival, always
late: s_k = t_k + λ_k with λ_k ≥ 0, one-sided. Neither scatter test applies (the intervals
of a stall and its burst are not anticorrelated at lag 1), and a mean or median of the
phase would follow the stalls. A stream with bursts (≥ :data:`BURST_FRACTION` of its
intervals under P / 4, which a loop at rate 1 / P cannot produce on time) is regular with
late deliveries when the phase's lower envelope stays within :data:`ENVELOPE_RANGE` periods
(late deliveries catch up; a stream that truly samples unevenly wanders): the envelope is the
clock, its :data:`LATE_QUANTILE` th percentile (a low quantile, not the minimum, which
would jump with the jitter of one sample) over the same windows in place of the median and
the mean. (The iCub recordings of issue
28: 10 ms samples, stalls of 60-170 ms each followed by a burst 0.3 ms apart.)

:class:`StreamClock` does it in a stream, with a bounded look-ahead and memory, and gives the
same times however the stream is cut into chunks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from contact_residuals.errors import ContactResidualsError

Int = NDArray[np.int64]

__all__ = ["CLOCK_MODES", "ClockReport", "StreamClock", "log_times", "model_times"]

CLOCK_MODES = ("auto", "regular", "stamps")

#: samples the ``auto`` decision and the period are fitted on (1 s at 1 kHz)
FIT_SAMPLES = 1000
#: half-width of the running median that finds lost messages in the phase
MEDIAN_WINDOW = 10
#: half-width of the phase average (the scatter left is ≈ its RMS / √(2·50 + 1))
PHASE_WINDOW = 50
#: ``auto``: a lag-1 interval autocorrelation below this is scatter around a regular clock
AUTOCORR_REGULAR = -0.25
#: ``auto``: intervals whose spread is below this fraction of the period need nothing
NEGLIGIBLE_SPREAD = 1e-3
#: ``auto``: a stream with at least this fraction of its intervals under P / 4 has bursts of
#: late deliveries
BURST_FRACTION = 0.01
#: late deliveries: the percentile of the phase taken as the clock (its lower envelope)
LATE_QUANTILE = 10.0
#: ``auto``, late deliveries: the envelope's range over the fitted samples, in periods, within
#: which the loop is regular (the iCub logger's: 0.33)
ENVELOPE_RANGE = 1.0
#: level tracking gain of the loss counter per sample (it follows a drift of the phase of up
#: to ≈ γ P / 4 per sample, far beyond any clock's; its own noise is ≈ √(γ/2) of the median's)
LEVEL_GAIN = 0.05


@dataclass(frozen=True)
class ClockReport:
    """What the clock model found and did (the estimate's ``metadata`` ``clock``).

    Attributes:
        topic: the stream.
        mode: ``"regular"`` (sample times from the model) or ``"stamps"`` (kept).
        reason: why (``"auto"``: the test's outcome; or ``"forced"``).
        rate_hz: the fitted rate (1 / period).
        jitter_rms_s: RMS of the stamps about the model (the fitted samples).
        interval_autocorrelation: lag-1 autocorrelation of the fitted intervals.
        gaps: messages missing from the fitted samples (holes kept as holes).
        samples_fitted: samples the decision was made on.
    """

    topic: str
    mode: str
    reason: str
    rate_hz: float
    jitter_rms_s: float
    interval_autocorrelation: float
    gaps: int
    samples_fitted: int

    def as_dict(self) -> dict[str, object]:
        return {
            "topic": self.topic,
            "mode": self.mode,
            "reason": self.reason,
            "rate_hz": self.rate_hz,
            "jitter_rms_s": self.jitter_rms_s,
            "interval_autocorrelation": self.interval_autocorrelation,
            "gaps": self.gaps,
            "samples_fitted": self.samples_fitted,
        }


def _running_median(
    x: NDArray[np.float64],
    base: int,
    lo: int,
    hi: int,
    total: int | None,
    percentile: float = 50.0,
) -> NDArray[np.float64]:
    """Median (or ``percentile``) of x over the 2W + 1 samples centred on each absolute index
    k in [lo, hi), the window slid inwards at the stream's start and, once it has ended
    (``total``), at its end (a short stream: all of it). ``x`` starts at absolute index
    ``base``."""
    W = MEDIAN_WINDOW
    ks = np.arange(lo, hi)
    first = np.maximum(ks - W, 0)
    if total is not None:
        if total < 2 * W + 1:  # nothing was consumed: base is 0
            return np.full(hi - lo, float(np.percentile(x, percentile)))
        first = np.minimum(first, total - (2 * W + 1))
    win = np.lib.stride_tricks.sliding_window_view(x, 2 * W + 1)
    return np.asarray(np.percentile(win[first - base], percentile, axis=1), dtype=np.float64)


class StreamClock:
    """The clock model of one stream, fed its stamps in order (see the module docstring).

    ``times(stamps, final)`` takes the stream's not yet consumed stamps (int64 ns, the oldest
    first) and returns the model times of as many of them as are determined; ``consume(N)``
    says that the first N were used. The times depend only on the stamps, not on how they are
    cut into calls.
    """

    def __init__(self, topic: str, mode: str = "auto") -> None:
        if mode not in CLOCK_MODES:
            raise ContactResidualsError(f"time.clock must be one of {', '.join(CLOCK_MODES)}")
        self.topic = topic
        self.request = mode
        self.report: ClockReport | None = None
        self.raw = np.empty(0, dtype=np.int64)  # stamps from absolute index raw_base on
        self.raw_base = 0
        self.k0 = 0  # absolute index of the first unconsumed stamp
        self.s0 = 0
        self.P = 0.0
        self.level = 0.0
        self.losses = 0
        self.last_step = -1  # absolute index of the last lost message's successor
        self.psi = np.empty(0)  # phases from absolute index psi_base on
        self.psi_base = 0
        self.n = np.empty(0, dtype=np.int64)  # indices n_k from psi_base on
        self.late = False  # late deliveries: the phase's lower envelope is the clock

    # ------------------------------------------------------------------ streaming
    def times(self, stamps: Int, final: bool) -> Int:
        """Model times (int64 ns) of the leading stamps of ``stamps`` that are determined."""
        stamps = np.asarray(stamps, dtype=np.int64)
        seen = self.raw_base + self.raw.shape[0] - self.k0  # of ``stamps``, already held
        if stamps.shape[0] > seen:
            self.raw = np.concatenate([self.raw, stamps[seen:]])
        total = self.raw_base + self.raw.shape[0]
        if self.report is None:
            if total < FIT_SAMPLES and not final:
                return stamps[:0]
            self._decide()
        assert self.report is not None
        if self.report.mode == "stamps":
            return stamps
        ready = self._advance(final)  # absolute index: times known below it
        return self._model(self.k0, min(ready, self.k0 + stamps.shape[0]), final)

    def consume(self, count: int) -> None:
        """The first ``count`` unconsumed stamps were used: forget what is no longer needed."""
        self.k0 += int(count)
        keep_raw = self.k0 - 2 * (MEDIAN_WINDOW + PHASE_WINDOW) - 2
        if keep_raw > self.raw_base and self.report is not None:
            cut = min(keep_raw - self.raw_base, self.raw.shape[0])
            self.raw, self.raw_base = self.raw[cut:], self.raw_base + cut
        keep_psi = self.k0 - PHASE_WINDOW - 1
        if keep_psi > self.psi_base:
            cut = min(keep_psi - self.psi_base, self.psi.shape[0])
            self.psi, self.n, self.psi_base = self.psi[cut:], self.n[cut:], self.psi_base + cut

    # ------------------------------------------------------------------ the model
    def _decide(self) -> None:
        """Period, lag-1 autocorrelation and spread of the phase increments on the first
        :data:`FIT_SAMPLES` samples (indexed on the regular hypothesis, so that a lost
        message is not an outlier), and the mode."""
        s = self.raw[:FIT_SAMPLES]
        self.s0 = int(s[0])
        d = np.diff(s).astype(np.float64)
        if d.shape[0] < 3:
            self.report = ClockReport(
                self.topic, "stamps", "too few samples", 0.0, 0.0, 0.0, 0, len(s)
            )
            return
        # the period: the median interval, without the intervals of bursts (late deliveries
        # 0.3 ms apart can be half of them), then refined on the indices
        P = float(np.median(d))
        bursts = float(np.mean(d < 0.25 * P))
        if bursts > 0.0:
            P = float(np.median(d[d >= 0.25 * P]))
            bursts = float(np.mean(d < 0.25 * P))
        self.late = self.request != "stamps" and bursts >= BURST_FRACTION
        for _ in range(3 if self.late else 2):  # refined on the indices (s on n, l. squares)
            nn = self._indices_of(s, P)
            use = np.ones(nn.shape[0], dtype=bool)
            if self.late:  # on the samples on time: at most P / 4 above the lower envelope
                ph = (s - s[0]).astype(np.float64) - P * nn
                env = _running_median(ph, 0, 0, ph.shape[0], ph.shape[0], LATE_QUANTILE)
                use = ph - env <= 0.25 * P
            A = np.vstack([np.ones(int(use.sum())), nn[use].astype(np.float64)]).T
            y = (s[use] - s[0]).astype(np.float64)
            P = float(np.linalg.lstsq(A, y, rcond=None)[0][1])
        nn = self._indices_of(s, P)
        psi = (s - s[0]).astype(np.float64) - P * nn
        if self.late and self.request == "auto":
            # late deliveries catch up: the on-time samples' envelope stays within a period
            # of its start over the fit. A stream that samples unevenly (its own bursts of
            # short intervals, a phase that wanders as a random walk) does not: stamps.
            env = _running_median(psi, 0, 0, psi.shape[0], psi.shape[0], LATE_QUANTILE)
            if float(env.max() - env.min()) > ENVELOPE_RANGE * P:
                self.late = False
                nn = self._indices_of(s, P)
                psi = (s - s[0]).astype(np.float64) - P * nn
        dpsi = np.diff(psi)
        a0 = dpsi - dpsi.mean()
        rho = float(np.sum(a0[1:] * a0[:-1]) / np.sum(a0 * a0)) if np.sum(a0 * a0) > 0 else 0.0
        spread = float(np.std(dpsi))
        self.P = P
        if self.request == "stamps":
            mode, reason = "stamps", "forced"
        elif self.request == "regular":
            mode, reason = "regular", "forced"
        elif spread <= NEGLIGIBLE_SPREAD * P:
            mode, reason = "stamps", "stamps regular already"
        elif rho < AUTOCORR_REGULAR:
            mode, reason = "regular", "stamps scatter around a fixed rate"
        elif self.late:
            mode, reason = "regular", "late deliveries: bursts after stalls"
        else:
            mode, reason = "stamps", "the stream samples unevenly"
        jitter = 0.0
        if mode == "regular":
            dev = (s - model_times(s, P, self.late)).astype(np.float64)
            jitter = float(np.sqrt(np.mean(dev**2)))
        self.report = ClockReport(
            self.topic,
            mode,
            reason,
            1e9 / P if P > 0 else 0.0,
            jitter * 1e-9,
            rho,
            int(nn[-1] - (len(s) - 1)),
            len(s),
        )

    def _indices_of(self, s: Int, P: float) -> Int:
        c = StreamClock("", "regular")
        c.raw, c.s0, c.P, c.report = np.asarray(s, np.int64), int(s[0]), P, None
        c.late = self.late
        c._advance(True)
        return c.n

    def _advance(self, final: bool) -> int:
        """Run the loss counter as far as the look-ahead allows; return the absolute index
        below which the model times are determined."""
        total = self.raw_base + self.raw.shape[0]
        end_idx = total if final else total - MEDIAN_WINDOW  # indices the counter may reach
        start = self.psi_base + self.psi.shape[0]
        if end_idx > start:
            ks = np.arange(start, end_idx)
            phi = (
                self.raw.astype(np.float64)
                - self.s0
                - self.P * np.arange(self.raw_base, total, dtype=np.float64)
            )
            med = _running_median(
                phi, self.raw_base, start, end_idx, total if final else None,
                LATE_QUANTILE if self.late else 50.0,
            )  # fmt: skip
            P, level, losses, gain = self.P, self.level, self.losses, LEVEL_GAIN
            if start == 0:
                level = float(med[0])
            pb, rb = self.psi_base, self.raw_base
            n_all = np.concatenate([self.n, np.zeros(ks.shape[0], dtype=np.int64)])
            for j in range(ks.shape[0]):
                a = int(ks[j])
                m = round((float(med[j]) - level) / P)
                if m > losses:  # a message lost (never fewer: stamps only go forwards)
                    # the median steps up to MEDIAN_WINDOW samples late or early: the step
                    # is placed where the raw phases change level (least squares split)
                    step = (m - losses) * P
                    lo = max(a - MEDIAN_WINDOW, self.last_step + 1, 0)
                    x = phi[lo - rb : a - rb] - P * losses - level
                    cost = np.cumsum((step - 2.0 * x)[::-1])[::-1]  # suffix sums, q = lo … a−1
                    q = lo + int(np.argmin(cost)) if x.size and cost.min() < 0.0 else a
                    n_all[q - pb : a - pb] += m - losses
                    losses = m
                    self.last_step = q
                level += gain * (float(med[j]) - P * losses - level)
                n_all[a - pb] = a + losses
            self.level, self.losses = level, losses
            self.n = n_all
            self.psi = (self.raw[pb - rb : end_idx - rb] - self.s0).astype(np.float64) - P * (
                n_all.astype(np.float64)
            )
        psi_end = self.psi_base + self.psi.shape[0]
        if final:
            return psi_end
        # a window slid inwards at the start reaches 2W: wait for it
        return psi_end - PHASE_WINDOW if psi_end >= 2 * PHASE_WINDOW + 1 else 0

    def _model(self, lo: int, hi: int, final: bool) -> Int:
        """Model times of absolute indices [lo, hi): s_0 + P n_k + ψ̄_k."""
        if hi <= lo:
            return np.empty(0, dtype=np.int64)
        total = self.psi_base + self.psi.shape[0] if final else None
        psi_bar = _phase_mean(self.psi, self.psi_base, lo, hi, total, self.late)
        n = self.n[lo - self.psi_base : hi - self.psi_base].astype(np.float64)
        return np.round(self.s0 + self.P * n + psi_bar).astype(np.int64)


def _phase_mean(
    psi: NDArray[np.float64], base: int, lo: int, hi: int, total: int | None, late: bool = False
) -> NDArray[np.float64]:
    """Mean of ψ (``late``: its :data:`LATE_QUANTILE` th percentile, the lower envelope) over
    the 2W + 1 samples centred on each absolute index a in [lo, hi), the window slid inwards
    (not shrunk) at the stream's start and, once it has ended (``total``), at its end, so
    that the first and last samples are averaged as well as the others (a short stream: all
    of it). ``psi`` starts at absolute index ``base``. Each window is summed on its own: the
    result does not depend on the buffer it was taken from (chunk-independent to the last
    bit)."""
    W = PHASE_WINDOW
    a = np.arange(lo, hi)
    first = np.maximum(a - W, 0)
    if total is not None:
        if total < 2 * W + 1:  # nothing was consumed: base is 0
            return np.full(hi - lo, np.percentile(psi, LATE_QUANTILE) if late else psi.mean())
        first = np.minimum(first, total - (2 * W + 1))
    win = np.lib.stride_tricks.sliding_window_view(psi, 2 * W + 1)[first - base]
    return np.percentile(win, LATE_QUANTILE, axis=1) if late else win.mean(axis=1)


def model_times(stamps: Int, period_ns: float | None = None, late: bool = False) -> Int:
    """The regular-clock times of a whole stream of stamps (int64 ns) in one call (the period:
    fitted when None; ``late``: deliveries late, the phase's lower envelope). Equals
    :class:`StreamClock` in ``"regular"`` mode."""
    s = np.asarray(stamps, dtype=np.int64)
    c = StreamClock("", "regular")
    c.late = late
    if period_ns is not None:
        c.raw, c.s0, c.P = s, int(s[0]), float(period_ns)
        c.report = ClockReport("", "regular", "forced", 1e9 / c.P, 0.0, 0.0, 0, 0)
        c._advance(True)
        return c._model(0, s.shape[0], True)
    return c.times(s, True)


def log_times(
    time: NDArray[np.float64], mode: str = "auto", name: str = "log"
) -> tuple[NDArray[np.float64], ClockReport]:
    """The sample times of a log's rows (s) under the clock model (``mode`` as
    :class:`StreamClock`'s): the rows of an npz or CSV log share their stamps, so the model
    times every signal of a row.

    Returns:
        The times (s, the first stamp kept as the origin; the stamps themselves when the model
        keeps them) and the clock's report.

    Raises:
        ContactResidualsError: an unknown mode, stamps that do not increase.
    """
    t = np.asarray(time, dtype=np.float64)
    if t.ndim != 1 or (t.shape[0] > 1 and not np.all(np.diff(t) > 0)):
        raise ContactResidualsError("clock: the times must be a strictly increasing (T,) array")
    clock = StreamClock(name, mode)
    ns = np.round((t - t[0]) * 1e9).astype(np.int64)
    model = clock.times(ns, final=True)
    assert clock.report is not None
    if clock.report.mode == "stamps":
        return t, clock.report
    out = t[0] + (model - model[0]).astype(np.float64) * 1e-9
    if not np.all(np.diff(out) > 0):  # pragma: no cover - the model's times increase
        return t, clock.report
    return out, clock.report
