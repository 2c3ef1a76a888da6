"""Contact detection: calibrated thresholds, hysteresis, batch == streaming, delay."""

from __future__ import annotations

import numpy as np
import pytest

from contact_residuals.contacts.detection import (
    ContactDetector,
    DetectorConfig,
    calibrate_detector,
    contact_intervals,
    detect_contacts,
    detection_delay,
    false_detections,
)
from contact_residuals.errors import ContactResidualsError


def synthetic(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """4 channels of white noise with biases; a first-order step (K = 50) at t = 2 s."""
    rng = np.random.default_rng(seed)
    t = np.arange(4000) * 1e-3
    x = rng.normal(0, [0.05, 0.1, 1.0, 0.02], size=(t.size, 4)) + [0.3, 0.0, -0.5, 0.0]
    step = (t >= 2.0) & (t < 3.0)
    resp = np.zeros(t.size)
    for k in range(1, t.size):  # first-order residual filter of a unit step
        resp[k] = resp[k - 1] + 50e-3 * ((1.0 if step[k] else 0.0) - resp[k - 1])
    x[:, 1] += 3.0 * resp
    return t, x


def test_detects_step_without_false_alarm() -> None:
    t, x = synthetic()
    flags, det = detect_contacts(x, t)
    assert not flags[t < 2.0].any()
    delay = detection_delay(flags, t, 2.0)
    assert 0.0 <= delay < 0.03
    assert flags[(t > 2.05) & (t < 3.0)].all()
    assert not flags[t > 3.3].any()
    iv = contact_intervals(flags, t)
    assert len(iv) == 1 and iv[0][0] == pytest.approx(2.0 + delay)
    assert false_detections(flags, t, [(0.1, 2.0), (3.3, 4.0)]) == 0
    np.testing.assert_allclose(det.bias, [0.3, 0.0, -0.5, 0.0], atol=0.1)
    assert np.all(det.off < det.on)


def test_streaming_equals_batch() -> None:
    t, x = synthetic(1)
    det = ContactDetector.calibrate(x, t)
    batch = det.run(x)
    det.reset()
    stream = np.array([det.update(v) for v in x])
    np.testing.assert_array_equal(batch, stream)


def test_hysteresis_and_min_on() -> None:
    t, x = synthetic(2)
    cfg = DetectorConfig(smoothing=1, min_on=5, min_off=30, n_sigma=6.0)
    det = ContactDetector.calibrate(x, t, cfg)
    y = x.copy()
    y[3600:3603, 0] += 10.0  # a 3-sample spike: shorter than min_on
    assert not det.run(y)[3500:3700].any()
    y[1500:1600, 0] += 10.0  # a 100-sample pulse: on, then off after min_off samples
    f = det.run(y)
    assert f[1520:1600].all() and not f[1640:1700].any()


def test_floor_and_config_errors() -> None:
    t, x = synthetic(3)
    det = calibrate_detector(x, t, floor=5.0)
    assert np.all(det.on >= 5.0)
    with pytest.raises(ContactResidualsError, match="calibration window"):
        ContactDetector.calibrate(x[:5], t[:5])
    with pytest.raises(ContactResidualsError, match="off_ratio"):
        ContactDetector.calibrate(x, t, DetectorConfig(off_ratio=1.5))
    with pytest.raises(ContactResidualsError, match="channels"):
        det.update(np.zeros(3))
    with pytest.raises(ContactResidualsError, match="NaN"):
        det.run(np.full((10, 4), np.nan))
    assert np.isnan(detection_delay(np.zeros(t.size, bool), t, 2.0))


def test_noise_thresholds_flag_a_signal_that_starts_in_contact() -> None:
    """From the propagated noise: no calibration window, a contact present from the start is
    flagged from the start, its release and a later push are detected."""
    from contact_residuals.contacts.detection import starts_in_contact

    rng = np.random.default_rng(4)
    t = np.arange(5000) * 1e-3
    sigma = np.array([0.05, 0.1, 1.0])
    x = rng.normal(0, sigma, size=(t.size, 3))
    x[t < 1.0, 2] += 20.0  # in contact when the log starts, released at 1 s
    x[(t >= 3.0) & (t < 4.0), 1] += 3.0  # a later push
    cfg = DetectorConfig(smoothing=1)
    det = ContactDetector.from_noise(sigma, cfg)
    np.testing.assert_allclose(det.on, np.maximum(cfg.n_sigma * sigma, cfg.floor))
    flags = det.run(x)
    assert starts_in_contact(flags, cfg)
    assert flags[(t > 0.1) & (t < 1.0)].all()
    assert not flags[(t > 1.1) & (t < 3.0)].any()
    assert 0.0 <= detection_delay(flags, t, 3.0) < 0.01
    assert not flags[t > 4.1].any()
    # the window calibration is contaminated by the same start: it misses the first contact
    det_w = ContactDetector.calibrate(x, t, cfg)
    assert not det_w.run(x)[(t > 0.1) & (t < 1.0)].all()
    with pytest.raises(ContactResidualsError):
        ContactDetector.from_noise([0.1, -1.0], cfg)


def test_log_starting_in_contact_warns_and_is_flagged(talos) -> None:  # type: ignore[no-untyped-def]
    """MuJoCo log whose push starts at 0.02 s: estimate --localize flags it from the start,
    says so (warning + metadata), even when asked for the (contaminated) window."""
    import json
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from noise_helpers import noisy, push_log

    from contact_residuals.io.log import log_from_dict
    from contact_residuals.pipeline.estimation import estimate_log

    clean = push_log("talos", t0=0.02, duration=1.4, force=(0.0, 20.0, 0.0))
    log = log_from_dict(noisy(clean, seed=5), talos)
    for calibration in ("noise", "window"):
        with pytest.warns(UserWarning) as rec:
            est = estimate_log(
                talos, log, classical=False, localize=True, noise="standard",
                calibration=calibration,
            )  # fmt: skip
        text = " ".join(str(w.message) for w in rec)
        assert "starts in contact" in text
        if calibration == "window":
            assert "not contact-free" in text
        assert json.loads(str(est["metadata"][()]))["starts_in_contact"]
        flags = est["contact_detected"]
        assert flags[log.time > 0.1].all()
        # (the push acts at a joint origin, inside the geometry: only the chain is known)
        assert set(est["contact_link"][log.time > 0.3]) <= {"arm_right_3_link", "arm_right_4_link"}
        f = est["contact_force_world"][-1]
        assert np.linalg.norm(f - clean["truth_contact_forces_world"][-1, 0]) < 0.12 * 20.0
        cov = est["contact_force_covariance_world"][-1]
        assert np.all(np.linalg.eigvalsh(cov) > 0)


def test_no_false_detection_on_contact_free_noisy_log(talos) -> None:  # type: ignore[no-untyped-def]
    import sys
    import warnings
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from noise_helpers import noisy, push_log

    from contact_residuals.io.log import log_from_dict
    from contact_residuals.pipeline.estimation import estimate_log

    clean = push_log("talos", t0=0.5, duration=4.0, force=(0.0, 0.0, 0.0))
    log = log_from_dict(noisy(clean, seed=6), talos)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        est = estimate_log(talos, log, classical=False, localize=True, noise="standard")
    assert not est["contact_detected"].any()


def test_transient_raises_thresholds_only_at_the_start() -> None:
    """with_transient: on_k = √(on² + (n_sigma e_k)²) in the first samples; a decaying error
    there is not flagged, the same signal after the transient is; streaming == batch."""
    t = np.arange(3000) * 1e-3
    rng = np.random.default_rng(1)
    x = rng.normal(0.0, 0.1, (t.size, 2))
    x[:, 1] += 3.0 * np.exp(-t / 0.1) * (t > 0.06)  # a converging input's error
    x[2000:2500, 1] += 3.0  # a contact later
    cfg = DetectorConfig(smoothing=5)
    det = ContactDetector.from_noise([0.05, 0.05], cfg)
    assert det.run(x)[60:200].any()  # without the transient model: a false detection
    extra = np.zeros((600, 2))
    extra[:, 1] = 3.0 * np.exp(-t[:600] / 0.1) / cfg.n_sigma * 1.5
    dt = det.with_transient(extra)
    np.testing.assert_allclose(dt.on, det.on)  # the fixed thresholds stay
    flags = dt.run(x)
    assert not flags[:2000].any() and flags[2020:2500].all()
    dt.reset()
    np.testing.assert_array_equal([dt.update(v) for v in x], flags)
    z = dt.normalized(x)
    np.testing.assert_allclose(z[700:], det.normalized(x)[700:])
    with pytest.raises(ContactResidualsError, match="extra_sigma"):
        det.with_transient(np.zeros((10, 3)))
    with pytest.raises(ContactResidualsError, match="extra_sigma"):
        det.with_transient(-np.ones((10, 2)))


def test_transient_on_only_holds_a_detection_but_starts_none() -> None:
    """with_transient(extra, off_extra=0): the on-threshold is raised (an error of that size
    starts no detection) while the off-threshold stays (a detection is not ended by it)."""
    cfg = DetectorConfig(smoothing=1, min_on=1, min_off=5, ignore_first=0)
    det = ContactDetector.from_noise([1.0 / cfg.n_sigma], cfg)  # on = 1, off = 0.6
    x = np.concatenate([np.zeros(10), np.full(10, 8.0), np.full(30, 0.8), np.zeros(10),
                        np.full(10, 2.0)])[:, None]  # fmt: skip
    extra = np.zeros((x.shape[0], 1))
    extra[20:] = 1.0  # on_k = √(1 + 36) from the 21st sample
    both = det.with_transient(extra).run(x)
    assert both[10:20].all() and not both[25:].any()  # off_k = 0.6 on_k: ended in the 0.8 run
    held = det.with_transient(extra, np.zeros_like(extra)).run(x)
    assert held[10:50].all()  # off stays 0.6: held through the 0.8 run
    assert not held[55:].any()  # the 2.0 run is below on_k: no new detection
    assert det.run(x)[65:].all()  # ...which the fixed thresholds would flag
    with pytest.raises(ContactResidualsError, match="off_extra_sigma"):
        det.with_transient(extra, 2.0 * extra)


def test_jump_evidence_raises_early_holds_and_needs_a_level() -> None:
    """A significant GLR jump whose level leaves the on-band raises the flag before the
    averaged residual does; one whose level stays inside the band raises nothing; the level
    above the off-band holds the flag; streaming equals batch; evidence off without
    with_jumps."""
    cfg = DetectorConfig(smoothing=15, min_on=3, min_off=20, ignore_first=10)
    det = ContactDetector.from_noise([0.1, 0.1], cfg)  # on 0.6, off 0.36
    T = 300
    x = np.zeros((T, 2))
    x[150:, 0] = np.minimum(np.arange(T - 150) * 0.02, 1.0)  # the filtered residual rises
    stat = np.zeros(T)
    level = np.zeros((T, 2))
    stat[155:185] = 80.0  # the GLR sees the step from sample 155 on
    level[155:185, 0] = 1.0
    plain = det.run(x)
    fast = det.with_jumps(50.0)
    flags = fast.run(x, stat, level)
    k_plain, k_fast = int(np.argmax(plain)), int(np.argmax(flags))
    assert k_fast == 157  # min_on samples of evidence
    assert k_plain > 170 and flags[k_fast:].all()  # held until the residual takes over
    # the same jump, its level inside the band (a model error below the floor): nothing new
    low = level.copy()
    low[155:185, 0] = 0.5
    np.testing.assert_array_equal(fast.run(x, stat, low), plain)
    # below the threshold: nothing new; without with_jumps the evidence is ignored
    np.testing.assert_array_equal(fast.run(x, 0.5 * stat, level), plain)
    np.testing.assert_array_equal(det.run(x, stat, level), plain)
    # the level above the off-band holds a flag the residual alone would drop
    y = np.zeros((T, 2))
    y[100:130, 1] = 2.0
    hold = np.zeros(T)
    hold[100:200] = 80.0
    lv = np.zeros((T, 2))
    lv[100:200, 1] = 0.4
    held = fast.run(y, hold, lv)
    assert held[150:200].all() and not det.run(y)[170:].any()
    # streaming equals batch
    fast.reset()
    stream = np.array([fast.update(x[k], stat[k], level[k]) for k in range(T)])
    np.testing.assert_array_equal(stream, flags)
    with pytest.raises(ContactResidualsError, match="jump evidence"):
        fast.run(x, stat[:10], level)
    with pytest.raises(ContactResidualsError, match="both"):
        fast.run(x, stat, None)
    with pytest.raises(ContactResidualsError, match="jump threshold"):
        det.with_jumps(0.0)
    # a transient detector keeps its evidence setting and the other way round
    tr = fast.with_transient(np.zeros((5, 2)))
    assert tr.jump_threshold == 50.0
    assert det.with_transient(np.zeros((5, 2))).with_jumps(50.0).transient.shape == (5, 2)
