"""Two-sided estimates of a recorded log: the Kalman residuals smoothed (``estimate --smooth``).

The causal Kalman observer (:mod:`~contact_residuals.observers.jump_filter`) runs as usual and
records its measured momenta, input rates and GLR onsets; the RTS smoother
(:mod:`~contact_residuals.observers.smoother`) then gives ``d̂_k|N`` of every channel, with
the onsets and releases as jumps it does not smooth across. The estimate's ``r_int``,
``r_ext_force``, ``r_ext_moment`` are the smoothed residuals; the causal ones (what a
controller sees) stay as ``r_int_causal``, ``r_ext_force_causal``, ``r_ext_moment_causal``
(and ``residual_noise_std_causal``). Detection runs on the smoothed residuals with the
causal observer's thresholds: what limits a smoothed residual off contact is model error (the
sway after a release, followed smoothly), not the propagated noise, whose thresholds would be
at the model-error floor (a Talos release raised a false detection 0.2 s later with them);
each detected interval's edges are then placed two-sidedly
(:func:`two_sided_flags`): the hysteresis detector's causal delays (moving average, ``min_on``,
``min_off``) do not apply to a residual that is already known on both sides.

``smooth_lag`` (s) smooths with a fixed lag instead (:class:`FixedLagSmoother`: every sample
with at least that much of the log after it), as a stream must (:func:`smoothed_chunks`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.contacts.detection import ContactDetector
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.log import RobotLog
from contact_residuals.observers.jump_filter import GLR_KAPPA, GLR_THRESHOLD
from contact_residuals.observers.kalman import (
    CONTACT_FORCE,
    KalmanResidualObserver,
    run_kalman_observer,
)
from contact_residuals.observers.smoother import (
    FixedLagSmoother,
    SmootherModel,
    rts_smooth,
    smoothed_noise_std,
)
from contact_residuals.observers.smoother_fit import design_rate_scale, fit_rate, segment

__all__ = [
    "CAUSAL_KEYS",
    "SMOOTHED_FORCE_WINDOW",
    "SMOOTHED_WINDOW",
    "SNAP_S",
    "SmoothedResiduals",
    "check_smoothing",
    "smooth_residuals",
    "two_sided_flags",
    "smoothed_chunks",
]

Array = NDArray[np.float64]

#: estimate keys of the causal residuals next to the smoothed ones
CAUSAL_KEYS = ("r_int_causal", "r_ext_moment_causal", "r_ext_force_causal")
#: averaging window of the localized force on the smoothed residuals, s (0: per sample)
SMOOTHED_FORCE_WINDOW = 0.0
#: localization window on the smoothed residuals, s: the causal one (with 30 ms the weights
#: met the model-error floor differently and a G1 shoulder push localized on the pelvis)
SMOOTHED_WINDOW = 0.15
#: a detected interval's edge moves to a smoother jump this close, s
SNAP_S = 0.03
#: samples on each side of a jump that tell a step's edge (in / out of contact)
_QUIET = 5
#: samples around the contacts whose likelihood fits the smoother's intensities, s
ACTIVE_MARGIN_S = 0.2
#: chunk of the in-memory fixed-lag run, samples
_LAG_CHUNK = 2000


def check_smoothing(kind: str, smooth: bool, smooth_lag: float | None) -> bool:
    """Whether the estimate is smoothed; errors for options that cannot be."""
    if smooth_lag is not None and not (np.isfinite(smooth_lag) and smooth_lag > 0):
        raise ContactResidualsError(f"--smooth-lag must be a positive time in s, got {smooth_lag}")
    on = smooth or smooth_lag is not None
    if on and kind != "kalman":
        raise ContactResidualsError(
            f"smoothing needs the kalman observer (its state model), not {kind!r}"
        )
    return on


def _model(obs: KalmanResidualObserver) -> SmootherModel:
    """The observer's per-channel model, its ḋ intensities designed for the smoother
    (:func:`~contact_residuals.observers.smoother_fit.design_rate_scale`, the online design's
    reference push)."""
    if obs.jumps is None or obs.noise is None:
        raise ContactResidualsError("smoothing needs the three-state Kalman observer")
    model = SmootherModel.from_design(obs.jumps)
    scale = design_rate_scale(model, CONTACT_FORCE * obs.noise.lever)
    return SmootherModel.from_design(obs.jumps, scale)


def _lag_samples(obs: KalmanResidualObserver, lag: float) -> int:
    assert obs.jumps is not None
    k = int(np.ceil(lag / obs.dt - 1e-9))
    W = obs.jumps.window
    if k < W:
        raise ContactResidualsError(
            f"--smooth-lag must be at least the GLR window, {W * obs.dt:g} s, got {lag:g} s"
        )
    return k


@dataclass
class SmoothedResiduals:
    """The smoothed and causal residuals of a log, (T, n + 6) ``[r_int | r_ext]`` each, the
    GLR onsets (samples) and the smoother's model."""

    R: Array
    causal: Array
    onsets: NDArray[np.int64]
    model: SmootherModel
    lag_s: float | None
    online_onsets: int = 0

    def causal_keys(self, n: int) -> dict[str, Array]:
        """The estimate keys of the causal residuals (:data:`CAUSAL_KEYS`)."""
        C = self.causal
        return dict(zip(CAUSAL_KEYS, (C[:, :n], C[:, n : n + 3], C[:, n + 3 :]), strict=True))

    def noise_std(self, smoothing: int = 1) -> Array:
        """Propagated noise std of the smoothed residuals (n + 6,), after the detector's
        causal moving average of ``smoothing`` samples."""
        return smoothed_noise_std(self.model, smoothing)

    def localization_inputs(
        self,
        log: RobotLog,
        flags: NDArray[np.bool_] | None,
        detector: ContactDetector | None,
        settle: float,
        causal_sigma: Array,
    ) -> tuple[Any, ContactDetector | None, dict[str, Any]]:
        """Contact flags, detector and ``localize_log`` options for the smoothed residuals.

        The flags' edges are placed two-sidedly (:func:`two_sided_flags`); the residuals
        are averaged over :data:`SMOOTHED_WINDOW` for the point and not at all for its force
        (they are low-noise and lag-free already: a causal average would add the lag back);
        the channels are weighted by the *causal* observer's noise levels: the smoothed
        residuals' error is mostly model error, not the propagated noise (with the log's own
        intensities some channels' σ are tiny, and 1/σ² weights made the fit follow their
        model error: a pushed G1 shoulder localized on a hip).
        """
        kw: dict[str, Any] = {"window": SMOOTHED_WINDOW, "force_window": SMOOTHED_FORCE_WINDOW}
        if flags is None or detector is None:
            return flags, detector, kw
        T = log.time.shape[0]
        k_settle = int(np.searchsorted(log.time, log.time[0] + settle, side="left")) if T else 0
        snap = int(round(SNAP_S / log.dt)) if T > 1 else 0
        edges = ContactDetector.from_noise(
            self.noise_std(detector.config.smoothing), detector.config, detector.bias
        )
        flags = two_sided_flags(flags, self.R, detector, k_settle, self.onsets, snap, edges)
        weights = ContactDetector(
            detector.bias, np.asarray(causal_sigma, dtype=float), detector.on, detector.off,
            detector.config,
        )  # fmt: skip
        return flags, weights, kw

    def hold_contacts(
        self, robot: RobotModel, log: RobotLog, loc: dict[str, NDArray[Any]],
        detector: ContactDetector | None,
    ) -> dict[str, NDArray[Any]]:  # fmt: skip
        """``localize_log``'s output with one contact point per interval
        (:func:`~contact_residuals.contacts.interval_contacts.hold_interval_contacts`), the
        force at it from the smoothed residuals, weighted as the localization was."""
        from contact_residuals.contacts.interval_contacts import hold_interval_contacts
        from contact_residuals.contacts.localizer import contact_localizer

        if detector is None:
            return loc
        dt = log.dt if log.time.shape[0] > 1 else 1e-3
        m_avg = max(1, int(round(SMOOTHED_WINDOW / dt)))
        s = detector.sigma * np.sqrt(detector.config.smoothing / m_avg)
        noise = np.maximum(s, 1e-6 * np.maximum(np.abs(detector.on), 1e-3))
        return hold_interval_contacts(
            robot, contact_localizer(robot), log.q, log.base_quaternion, log.base_position,
            self.R, loc, noise, detector.bias,
        )  # fmt: skip

    def metadata(self) -> dict[str, Any]:
        return {
            "smoothed": True,
            "two_sided": True,
            "smoother": "rts-fixed-lag" if self.lag_s is not None else "rts-fixed-interval",
            "smooth_lag_s": self.lag_s,
            "jumps": int(self.onsets.size),
            "jumps_online": self.online_onsets,
            "causal_keys": list(CAUSAL_KEYS),
        }


def smooth_residuals(
    obs: KalmanResidualObserver,
    log: RobotLog,
    lag: float | None = None,
    progress: Callable[[int], object] | None = None,
    evidence: dict[str, Any] | None = None,
) -> SmoothedResiduals:
    """Run the causal Kalman observer over the log and smooth its states (module doc):
    fixed-interval, or with ``lag`` s a fixed lag (the stream's result, in memory);
    ``evidence``: the causal run's GLR detection evidence (``run_kalman_observer``)."""
    model = _model(obs)
    rec: dict[str, Any] = {}
    causal, _ = run_kalman_observer(
        obs, log.time, log.q, log.dq, log.base_quaternion, log.base_angular_velocity,
        log.base_linear_velocity, log.tau_motor, log.ft_force, log.ft_moment,
        progress=progress, record=rec, evidence=evidence,
    )  # fmt: skip
    y, u, onsets = rec["y"], rec["u"], rec["onsets"]
    if lag is None:
        assert obs.jumps is not None
        seg = segment(model, y, u, onsets, obs.jumps.window, GLR_THRESHOLD, GLR_KAPPA)
        active = _active(seg.d, model, int(round(ACTIVE_MARGIN_S / obs.dt)))
        fitted = model.with_rate(fit_rate(model, y, u, seg.onsets, active))
        # the jumps on every channel: with the log's own (often low) intensities a channel
        # left without its small jump would be fit across it
        R, _ = rts_smooth(fitted, y, u, seg.onsets)
        return SmoothedResiduals(R, causal, seg.onsets, fitted, None, int(onsets.size))
    else:
        fl = FixedLagSmoother(model, _lag_samples(obs, lag), min_lag=obs.jumps.window)  # type: ignore[union-attr]
        parts, T = [], y.shape[0]
        for a in range(0, T, _LAG_CHUNK):
            b = min(a + _LAG_CHUNK, T)
            # onsets are known when declared: up to the GLR window after them
            now = (rec["declared"] >= a) & (rec["declared"] < b)
            parts.append(fl.push(y[a:b], u[a:b], onsets[now], rec["declared"][now]))
        parts.append(fl.flush())
        R = np.concatenate(parts)
    return SmoothedResiduals(R, causal, onsets, model, lag, int(onsets.size))


def _active(d: Array, model: SmootherModel, margin: int) -> NDArray[np.bool_]:
    """Samples near a contact: some channel of the smoothed d beyond the detector's
    noise thresholds (:meth:`ContactDetector.from_noise`, no hysteresis), ± ``margin``."""
    from scipy.ndimage import maximum_filter1d

    det = ContactDetector.from_noise(smoothed_noise_std(model))
    hit = np.any(np.abs(d) > det.on, axis=1)
    return np.asarray(maximum_filter1d(hit, size=2 * margin + 1, mode="constant"), dtype=bool)


def two_sided_flags(
    flags: NDArray[np.bool_],
    R: Array,
    detector: ContactDetector,
    k_start: int = 0,
    onsets: Any = (),
    snap: int = 0,
    edges: ContactDetector | None = None,
) -> NDArray[np.bool_]:
    """Contact intervals of smoothed residuals with two-sided edges.

    Every interval the hysteresis detector flagged keeps its core; its start moves back to
    the first sample of the run in which some channel's ``|R − bias|`` stays above its
    off-threshold (of ``edges`` when given: thresholds of the smoothed residuals' own noise,
    which only extend an interval the detector confirmed), its end forward to the last such
    sample + 1 (the detector's moving average,
    ``min_on`` and ``min_off`` delay both edges causally; the smoothed residual is known on
    both sides and a step is a step in it, so its off-crossings are the edges). Intervals
    never start before ``k_start`` nor merge with the previous one, and a walk does not reach
    the first samples the detector could flag (a log starting in contact stays so flagged,
    one that does not is not made to). A step's edges are its
    jumps: a jump of the smoother (onset θ: d takes its new value at θ − 1) up to ``snap``
    samples before the causal rise, after which the residuals leave their on-thresholds, is
    the start; the last jump in the interval after which they are back within them, the end
    (the sway after a release can keep them above the off-thresholds for tens of ms).
    """
    T = flags.shape[0]
    if T == 0 or not flags.any():
        return flags.copy()
    x = np.abs(R - detector.bias)
    above = np.any(x >= (edges or detector).off, axis=1)
    # out of contact: every channel below its on-threshold, over a few samples
    quiet = np.all(x < detector.on, axis=1).astype(float)
    c = np.concatenate([[0.0], np.cumsum(quiet)])

    def quiet_between(i: int, j: int) -> bool:
        i, j = max(i, 0), min(j, T)
        return j > i and (c[j] - c[i]) >= 0.8 * (j - i)

    f = np.concatenate([[False], flags, [False]]).astype(np.int8)
    starts = np.flatnonzero(np.diff(f) == 1)
    ends = np.flatnonzero(np.diff(f) == -1)
    out = np.zeros(T, dtype=bool)
    prev_end = k_start
    cfg = detector.config
    earliest = k_start + cfg.ignore_first + cfg.min_on + cfg.smoothing + 1
    jumps = [int(t) - 1 for t in np.asarray(onsets, dtype=np.int64).reshape(-1)]
    for i, (a_, b_) in enumerate(zip(starts, ends, strict=True)):
        a, b = int(a_), int(b_)
        core = np.flatnonzero(above[a:b])
        if core.size == 0:
            out[a:b] = True
            prev_end = b
            continue
        on = [j for j in jumps if max(a - snap, prev_end) <= j <= a
              and quiet_between(j - _QUIET, j) and not quiet_between(j, j + _QUIET)]  # fmt: skip
        if on:  # a step: the last jump before the causal rise
            start = int(on[-1])
        else:
            start = a + int(core[0])
            # not back to the first sample the detector could flag: that is "starts in
            # contact" (``starts_in_contact``), which the walk must not invent
            stop = max(prev_end, min(a, earliest))
            while start > stop and above[start - 1]:
                start -= 1
        off = [j for j in jumps if start < j <= b
               and quiet_between(j, j + _QUIET) and not quiet_between(j - _QUIET, j)]  # fmt: skip
        if off:
            end = int(off[-1])
        else:
            end = a + int(core[-1]) + 1
            limit = int(starts[i + 1]) if i + 1 < starts.size else T
            while end < limit and above[end]:
                end += 1
        out[start:end] = True
        prev_end = end
    return out


def smoothed_chunks(
    robot: RobotModel,
    chunks: Iterable[tuple[int, RobotLog]],
    lag: float,
    make: Callable[[RobotLog], KalmanResidualObserver],
    join: Callable[[RobotLog, RobotLog], RobotLog],
    classical: Callable[[RobotLog], Any] | None = None,
    run: Callable[..., Array] | None = None,
) -> Iterator[dict[str, NDArray[Any]]]:
    """Fixed-lag smoothed estimates of a log given as consecutive chunks (a bag), in memory
    of the lag and one chunk: rows are released once ``lag`` s of the log after them are
    known (and at the end of each segment).

    Args:
        robot: the robot (chunks in its joint order).
        chunks: (segment, chunk) pairs; a new segment restarts the observers (warm start).
        lag: the smoothing lag, s (≥ the GLR window).
        make: the Kalman observer for the first chunk (its gains from the noise model).
        join: a chunk preceded by the last sample of the previous one (a resumed run).
        classical: the classical observer for the first chunk, or None.
        run: ``run(observer, chunk_log, resume)`` → (T, ·) residuals of the classical one.

    Yields:
        Estimate dictionaries (``time``, ``r_int``, ``r_ext_moment``, ``r_ext_force`` smoothed,
        the :data:`CAUSAL_KEYS`, ``r_classical`` when classical), rows in log order.
    """
    n = robot.n
    obs: KalmanResidualObserver | None = None
    obs_c: Any = None
    fl: FixedLagSmoother | None = None
    prev: RobotLog | None = None
    segment = None
    base = 0  # absolute index of the segment's next new sample
    pend: dict[str, list[Array]] = {}

    def release(d: Array) -> dict[str, NDArray[Any]] | None:
        if d.shape[0] == 0:
            return None
        r = d.shape[0]
        out: dict[str, NDArray[Any]] = {}
        for key in list(pend):
            cat = np.concatenate(pend[key])
            out[key] = cat[:r]
            pend[key] = [cat[r:]]
        out.update(r_int=d[:, :n], r_ext_moment=d[:, n : n + 3], r_ext_force=d[:, n + 3 :])
        return out

    for seg, log in chunks:
        if obs is None:
            obs = make(log)
            model = _model(obs)
            assert obs.jumps is not None
            fl = FixedLagSmoother(model, _lag_samples(obs, lag), min_lag=obs.jumps.window)
            obs_c = classical(log) if classical is not None else None
        assert fl is not None
        resume = prev is not None and seg == segment
        if prev is not None and not resume:
            est = release(fl.flush())
            if est is not None:
                yield est
            base = 0
        run_log = join(prev, log) if resume and prev is not None else log
        s = 1 if resume else 0
        rec: dict[str, Any] = {}
        C, _ = run_kalman_observer(
            obs, run_log.time, run_log.q, run_log.dq, run_log.base_quaternion,
            run_log.base_angular_velocity, run_log.base_linear_velocity, run_log.tau_motor,
            run_log.ft_force, run_log.ft_moment, record=rec, resume=resume,
        )  # fmt: skip
        C = C[s:]
        onsets = rec["onsets"] - s + base
        declared = rec["declared"] - s + base
        new = {
            "time": log.time.copy(),
            "r_int_causal": C[:, :n],
            "r_ext_moment_causal": C[:, n : n + 3],
            "r_ext_force_causal": C[:, n + 3 :],
        }
        if obs_c is not None and run is not None:
            new["r_classical"] = run(obs_c, run_log, resume)[s:]
        for key, v in new.items():
            pend.setdefault(key, []).append(v)
        est = release(fl.push(rec["y"][s:], rec["u"][s:], onsets, declared))
        base += log.time.shape[0]
        prev, segment = log, seg
        if est is not None:
            yield est
    if fl is not None:
        est = release(fl.flush())
        if est is not None:
            yield est
