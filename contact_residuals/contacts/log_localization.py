"""Detection and single-contact localization at every sample of a log (the ``estimate
--localize`` keys of DESIGN.md), from residual arrays: residuals averaged over the flagged
samples of a window, noise levels from the detector's calibration.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_residuals.contacts.detection import ContactDetector, DetectorConfig, starts_in_contact
from contact_residuals.contacts.forces import weighted_point_force
from contact_residuals.contacts.localizer import ContactLocalizer, contact_localizer
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.errors import ContactResidualsError

Array = NDArray[np.float64]

__all__ = ["localize_log", "SECOND_LOOK_AMBIGUITY", "LONG_WINDOW"]

#: first-look ambiguity (best / second body mismatch) from which a second look is taken
SECOND_LOOK_AMBIGUITY = 0.5
#: longest averaging window of a second look (s)
LONG_WINDOW = 0.5


def _log_arrays(log: Any) -> dict[str, Any]:
    if isinstance(log, Mapping):
        return dict(log)
    keys = ("time", "q", "base_quaternion", "base_position")
    return {k: getattr(log, k) for k in keys}


def localize_log(
    robot: RobotModel,
    log: Any,
    r_int: ArrayLike | Mapping[str, Any],
    r_ext: ArrayLike | None = None,
    *,
    contact_detected: ArrayLike | None = None,
    detector: ContactDetector | None = None,
    detector_config: DetectorConfig | None = None,
    window: float = 0.15,
    subtract_bias: bool = True,
    use_noise_weights: bool = True,
    localizer: ContactLocalizer | None = None,
    progress: bool | Callable[[int], object] | None = None,
    samples: ArrayLike | None = None,
    residual_noise: ArrayLike | None = None,
    calibration: str = "noise",
    force_window: float | None = None,
    settle_time: float = 0.0,
    jumps: tuple[ArrayLike, ArrayLike, float] | None = None,
    second_look: float = SECOND_LOOK_AMBIGUITY,
    long_window: float = LONG_WINDOW,
) -> dict[str, NDArray[Any]]:
    """Detect and localize a single contact at every sample of a log (DESIGN.md estimate keys).

    With ``residual_noise`` (noise std of the residuals after the detector's smoothing,
    propagated from the sensor noise) the thresholds come from it (no calibration window,
    no bias): a log that starts in contact is flagged from its start (``starts_in_contact``
    and a warning), and later changes are still detected. Without it, the window
    calibration of the first ``calibration_time`` is used; it warns when the window looks
    contaminated. The force at a localized contact is the noise-weighted least squares of
    both residuals at the found point
    (:func:`~contact_residuals.contacts.forces.weighted_point_force`), its covariance in
    ``contact_force_covariance_world``, from residuals averaged over ``force_window``
    (default: ``window``; the low-noise Kalman residuals need less).

    Detection (:mod:`detection`) runs on ``[r_int, r_ext]`` calibrated on the log's first
    ``calibration_time`` (contact-free). At each flagged sample the residuals are averaged
    over the flagged samples of the last ``window`` seconds (at most back to the onset) and,
    with ``subtract_bias``, the calibration mean (model error) is removed; the detector's
    calibration standard deviations weight the fused per-body fit and the refinement
    (``use_noise_weights``). Averaging 150 samples divides white residual noise by ≈ 12
    (the K = 50 s⁻¹ external residual carries several newtons of per-sample noise from the
    base-velocity noise). On 150 MuJoCo pushes under the standard noise profile (fused
    search of :meth:`ContactLocalizer.localize_posed`): within 2 cm 98.0 % with a 20 ms
    window, 99.3 % with 80 ms and 150 ms (median error 0.9, 0.7, 0.5 mm); the price of a
    long window is a lag of ``window/2`` on moving contacts and a line that settles only
    ``window`` after the onset. The second look (``second_look``) settles fits that are
    ambiguous between bodies with the contact's older samples: on 300 G1 pushes of 8-20 N
    (standard noise), correct body 99.3 % → 99.7 %.

    Args:
        robot: the robot.
        log: a :class:`~contact_residuals.io.log.RobotLog` or a mapping with ``time``, ``q``,
            ``base_quaternion`` and optionally ``base_position``.
        r_int: (T, n) internal residual, or an estimate mapping with ``r_int``,
            ``r_ext_moment`` and ``r_ext_force`` (then ``r_ext`` is omitted).
        r_ext: (T, 6) [moment; force] in F0.
        contact_detected: precomputed flags (T,); default: detect.
        detector, detector_config: a calibrated detector, or the config to calibrate one.
        window: averaging window, s (0: per-sample residuals).
        subtract_bias: remove the detector's calibration bias before localizing.
        use_noise_weights: weight by the calibration noise levels.
        localizer: a configured :class:`ContactLocalizer` (default: cached one).
        progress: True for a progress bar on stderr, or a callable given the number of
            localized samples every 1000.
        samples: localize only at these sample indices (default: every flagged sample);
            detection still covers every sample.
        residual_noise, calibration, force_window: see above.
        settle_time: seconds from the log's start in which the inputs are still settling (an
            estimated base state converging): not evaluated, no contact is reported there,
            and ``starts_in_contact`` is judged at its end.
        jumps: the Kalman observer's GLR detection evidence ``(statistic (T,), jumped level
            (T, n + 6), threshold)`` (``run_kalman_observer(..., evidence=ev)``: ``ev["glr"]``,
            ``ev["glr_level"]``, ``observer.glr_threshold``), used when this call detects
            (:meth:`ContactDetector.with_jumps`).
        second_look: the first look's ambiguity (best / second body mismatch, 0-1) from which
            a sample whose contact is older than ``window`` is localized again from the
            residuals averaged back to the onset, at most ``long_window`` s; its answer is
            taken when the first look's candidates do not exclude its body (within a
            log-likelihood ratio of 3 of the best). > 1 disables it.
        long_window: the second look's longest window, s.

    Returns:
        ``contact_detected`` (T,) bool, ``contact_link`` (T,) str, ``contact_point_world``,
        ``contact_force_world`` (T, 3) (NaN when none), plus ``contact_body`` (T,) int
        (−1 when none) and ``contact_ambiguity`` (T,).
    """
    a = _log_arrays(log)
    time = np.asarray(a["time"], dtype=float)
    T = time.shape[0]
    n = robot.n
    if isinstance(r_int, Mapping):
        est = r_int
        try:
            ri = np.asarray(est["r_int"], dtype=float)
            re = np.hstack([est["r_ext_moment"], est["r_ext_force"]]).astype(float)
        except KeyError as exc:
            raise ContactResidualsError(f"estimate is missing key {exc.args[0]!r}") from None
    else:
        if r_ext is None:
            raise ContactResidualsError("r_ext is required with an r_int array")
        ri = np.asarray(r_int, dtype=float)
        re = np.asarray(r_ext, dtype=float)
    bar = None
    report: Callable[[int], object] | None = None
    if progress is True:
        import sys

        from tqdm import tqdm

        bar = tqdm(desc="localization", unit="sample", file=sys.stderr, leave=False)
        report = bar.update
    elif callable(progress):
        report = progress
    if ri.shape != (T, n) or re.shape != (T, 6):
        raise ContactResidualsError(f"r_int and r_ext must be ({T}, {n}) and ({T}, 6)")
    X = np.hstack([ri, re])
    if detector is None and (contact_detected is None or subtract_bias or use_noise_weights):
        detector = _detector(X, time, detector_config, residual_noise, calibration)
    if contact_detected is None:
        assert detector is not None
        if jumps is None:
            flags = detector.run(X)
        else:
            detector = detector.with_jumps(jumps[2])
            flags = detector.run(X, jumps[0], jumps[1])
    else:
        flags = np.asarray(contact_detected, bool)
    if flags.shape != (T,):
        raise ContactResidualsError(f"contact_detected must have shape ({T},)")
    if not settle_time >= 0:
        raise ContactResidualsError(f"settle_time must be >= 0, got {settle_time}")
    # samples in which the inputs themselves are still settling (an estimated base state
    # converging) are not evaluated: no contact is reported there
    k_settle = int(np.searchsorted(time, time[0] + settle_time, side="left")) if T else 0
    if k_settle:
        flags = flags.copy()
        flags[:k_settle] = False
    loc = localizer or contact_localizer(robot)
    bias = detector.bias if (subtract_bias and detector is not None) else np.zeros(n + 6)
    noise = None
    if use_noise_weights and detector is not None:
        dt = float(np.median(np.diff(time))) if T > 1 else 1e-3
        m_avg = max(1, int(round(window / dt)))
        # the detector's σ is of its own moving average; scale to this window's average
        s = detector.sigma * np.sqrt(detector.config.smoothing / m_avg)
        noise = np.maximum(s, 1e-6 * np.maximum(np.abs(detector.on), 1e-3))
    link = np.full(T, "", dtype=object)
    body = np.full(T, -1, dtype=np.int64)
    point = np.full((T, 3), np.nan)
    force = np.full((T, 3), np.nan)
    amb = np.full(T, np.nan)
    force_cov = np.full((T, 3, 3), np.nan)
    q = np.asarray(a["q"], dtype=float)
    quat = np.asarray(a["base_quaternion"], dtype=float)
    pos = a.get("base_position")
    pos = None if pos is None else np.asarray(pos, dtype=float)
    c = np.cumsum(np.vstack([np.zeros((1, n + 6)), X]), axis=0)
    todo = np.ones(T, dtype=bool)
    if samples is not None:
        todo[:] = False
        todo[np.asarray(samples, dtype=np.int64)] = True
    onset = -1
    done = 0
    for k in range(T):
        if not flags[k]:
            onset = -1
            continue
        if onset < 0:
            onset = k
        if not todo[k]:
            continue
        k0 = min(k, max(onset, int(np.searchsorted(time, time[k] - window, side="right"))))
        xm = (c[k + 1] - c[k0]) / (k + 1 - k0) - bias
        posed = loc.pose_arrays(q[k], quat[k], None if pos is None else pos[k])
        res = loc.localize_posed(posed, xm[:n], xm[n:], noise)
        nk = noise
        k0l = max(onset, int(np.searchsorted(time, time[k] - long_window, side="right")))
        if res.localized and noise is not None and res.ambiguity >= second_look and k0l < k0:
            # a second look: the fit is ambiguous between bodies and the contact is older
            # than the window, so average back to its onset (at most long_window)
            xl = (c[k + 1] - c[k0l]) / (k + 1 - k0l) - bias
            nl = noise * np.sqrt((k + 1 - k0) / (k + 1 - k0l))
            look = loc.localize_posed(posed, xl[:n], xl[n:], nl)
            if look.localized and _consistent(res, look.body):
                res, xm, nk = look, xl, nl
        force[k] = res.force_world
        if res.localized and nk is not None:
            xf = xm
            if force_window is not None:
                t_f = time[k] - force_window
                k0f = min(k, max(onset, int(np.searchsorted(time, t_f, side="right"))))
                xf = (c[k + 1] - c[k0f]) / (k + 1 - k0f) - bias
                nk = noise if noise is not None else nk
            sig = loc.effective_noise(nk, xf[:n], xf[n:])
            if not robot.floating:  # the mount takes r_ext: the force from r alone (eq. 15)
                sig[n:] = 1e300
            f_F0, cov_F0 = weighted_point_force(
                posed.joint_axes, posed.G, loc.ancestors[res.body], res.point_base,
                xf[:n], xf[n:], sig,
            )  # fmt: skip
            force[k] = posed.world_R_base @ f_F0
            force_cov[k] = posed.world_R_base @ cov_F0 @ posed.world_R_base.T
        if res.localized:
            link[k] = res.link
            body[k] = res.body
            point[k] = res.point_world
            amb[k] = res.ambiguity
        done += 1
        if report is not None and done % 1000 == 0:
            report(1000)
    if bar is not None:
        bar.close()
    start = starts_in_contact(flags[k_settle:], detector.config if detector is not None else None)
    if start:
        warnings.warn(
            "the log starts in contact: residuals are above the noise thresholds from its "
            "first samples (flagged from the start)",
            stacklevel=2,
        )
    return {
        "contact_detected": flags,
        "contact_link": link.astype(str),
        "contact_point_world": point,
        "contact_force_world": force,
        "contact_body": body,
        "contact_ambiguity": amb,
        "contact_force_covariance_world": force_cov,
        "starts_in_contact": np.array(bool(start)),
    }


def _consistent(res: Any, body: int, tolerance: float = 3.0) -> bool:
    """True when ``body`` is among the candidates of the first look ``res`` within
    ``tolerance`` of its best score (½ mismatch²: a log-likelihood ratio): the second look
    may settle an ambiguity, never overrule what the recent samples exclude (a contact that
    moved or changed within the longer window)."""
    if body == res.body:
        return True
    cand = np.asarray(res.candidate_bodies)
    hit = np.flatnonzero(cand == body)
    if hit.size == 0:
        return False
    e = np.asarray(res.candidate_mismatches, dtype=float)
    return bool(0.5 * (e[hit[0]] ** 2 - res.mismatch**2) <= tolerance)


def _detector(
    X: Array,
    time: Array,
    config: DetectorConfig | None,
    residual_noise: ArrayLike | None,
    calibration: str,
) -> ContactDetector:
    """Noise-based detector when the residual noise is known (``calibration="noise"``), else
    the window calibration; a window whose mean is above the noise thresholds (a contact in
    it) is refused with a warning and the noise thresholds are used."""
    if calibration not in ("noise", "window"):
        raise ContactResidualsError(f"calibration must be 'noise' or 'window', got {calibration!r}")
    if residual_noise is None:
        return ContactDetector.calibrate(X, time, config)
    det_noise = ContactDetector.from_noise(residual_noise, config)
    if calibration == "noise":
        return det_noise
    det = ContactDetector.calibrate(X, time, config)
    bad = np.abs(det.bias) > det_noise.on
    if np.any(bad):
        warnings.warn(
            f"the calibration window is not contact-free ({int(bad.sum())} residual channels "
            "above the noise thresholds): using the noise thresholds",
            stacklevel=3,
        )
        return det_noise
    return det
