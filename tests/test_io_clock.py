"""The clock model of jittered stamps (io/clock.py), against the true sampling instants."""

from __future__ import annotations

import numpy as np
import pytest

from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.bag_mapping import parse_mapping
from contact_residuals.io.clock import StreamClock, model_times


def _stream(
    rng: np.random.Generator, n: int, period_ns: float, scatter_ns: float, lost: float
) -> tuple[np.ndarray, np.ndarray]:
    """(stamps, true instants) of a regular loop whose stamps scatter uniformly; ``lost``: the
    fraction of messages lost (never the first)."""
    true = np.round(period_ns * np.arange(n)).astype(np.int64) + 1_700_000_000_000_000_000
    keep = rng.random(n) > lost
    keep[0] = True
    s = true + np.round(rng.uniform(-scatter_ns, scatter_ns, n)).astype(np.int64)
    return s[keep], true[keep]


@pytest.mark.parametrize("seed", range(4))
def test_recovers_instants_and_holes(seed: int) -> None:
    rng = np.random.default_rng(seed)
    period = 1e6 * (1.0 + rng.uniform(-50e-6, 50e-6))  # the loop's rate drifts from nominal
    scatter = rng.uniform(0.05, 0.25) * 1e6
    s, true = _stream(rng, 8000, period, scatter, 0.002)
    clock = StreamClock("/js")
    t = clock.times(s, final=True)
    assert clock.report is not None and clock.report.mode == "regular"
    assert clock.report.rate_hz == pytest.approx(1e9 / period, rel=5e-5)
    assert clock.report.interval_autocorrelation == pytest.approx(-0.5, abs=0.1)
    dev = (t - true).astype(float)
    dev -= dev.mean()
    assert np.sqrt(np.mean(dev**2)) < 0.15 * scatter and np.max(np.abs(dev)) < 0.6 * scatter
    # every interval within 1 % of the true one, lost messages included (two periods)
    np.testing.assert_allclose(np.diff(t), np.diff(true), rtol=1e-2)
    np.testing.assert_array_equal(model_times(s), t)


def test_chunking_does_not_change_the_times() -> None:
    rng = np.random.default_rng(9)
    s, _ = _stream(rng, 6000, 1e6, 2e5, 0.003)
    ref = StreamClock("/js").times(s, final=True)
    for sizes in ((97,), (1000,), (1, 5, 300, 2500)):
        clock, out, used, fed, i = StreamClock("/js"), [], 0, 0, 0
        while used < s.size:
            fed = min(s.size, fed + sizes[i % len(sizes)])
            i += 1
            t = clock.times(s[used:fed], final=fed == s.size)
            clock.consume(t.size)
            used += t.size
            out.append(t)
        np.testing.assert_array_equal(np.concatenate(out), ref)


def test_uneven_sampling_and_exact_stamps_are_kept() -> None:
    rng = np.random.default_rng(1)
    wander = np.cumsum(np.round(1e6 * (1 + 0.2 * rng.uniform(-1, 1, 3000)))).astype(np.int64)
    clock = StreamClock("/js")
    np.testing.assert_array_equal(clock.times(wander, final=True), wander)
    assert clock.report is not None and clock.report.mode == "stamps"
    assert clock.report.reason == "the stream samples unevenly"
    exact = np.arange(3000, dtype=np.int64) * 1_000_000
    clock = StreamClock("/js")
    np.testing.assert_array_equal(clock.times(exact, final=True), exact)
    assert clock.report is not None and clock.report.reason == "stamps regular already"
    forced = StreamClock("/js", "stamps")
    s, _ = _stream(rng, 2000, 1e6, 2e5, 0.0)
    np.testing.assert_array_equal(forced.times(s, final=True), s)


def test_short_streams_and_bad_modes() -> None:
    s = np.array([0, 1_000_100, 1_999_900, 3_000_050], dtype=np.int64)
    t = StreamClock("/js", "regular").times(s, final=True)
    assert t.shape == s.shape and np.all(np.diff(t) > 0)
    assert StreamClock("/js").times(s[:2], final=True).tolist() == s[:2].tolist()
    with pytest.raises(ContactResidualsError, match="time.clock"):
        StreamClock("/js", "smooth")
    with pytest.raises(ContactResidualsError, match="time.clock must be one of"):
        parse_mapping({"topics": {"joint_states": "/js", "odometry": "/o"}, "time": {"clock": "x"}})
