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


def _late_stream(rng: np.random.Generator, n: int, period_ns: float) -> tuple[np.ndarray, ...]:
    """(stamps, true instants) of a regular loop whose logger stalls for 6-17 periods every
    0.5-1.5 s and then delivers what it buffered 0.3 ms apart; 0.3 ms of jitter otherwise."""
    true = np.round(period_ns * np.arange(n)).astype(np.int64) + 1_600_000_000_000_000_000
    arrive = true + np.round(rng.uniform(0.0, 3e5, n)).astype(np.int64)
    k = 50
    while k < n - 20:
        stall = int(rng.integers(6, 18))
        release = true[k + stall] + 1_000_000
        for j in range(stall):  # buffered: delivered in a burst once the logger wakes up
            arrive[k + j] = release + j * 300_000
        arrive[k + stall :] = np.maximum(arrive[k + stall :], release + stall * 300_000)
        k += stall + int(rng.integers(50, 150))
    arrive = np.maximum.accumulate(arrive) + np.arange(n)  # strictly increasing
    return arrive, true


@pytest.mark.parametrize("seed", range(3))
def test_late_deliveries_in_bursts_get_the_loop_instants(seed: int) -> None:
    """Stalls and bursts (the iCub recordings): regular with late deliveries; the intervals
    are the loop's within 0.2 periods, where the stamps' are off by up to 17 periods."""
    rng = np.random.default_rng(seed)
    s, true = _late_stream(rng, 3000, 1e7)
    clock = StreamClock("/js")
    t = clock.times(s, final=True)
    assert clock.report is not None and clock.report.mode == "regular"
    assert clock.report.reason.startswith("late deliveries"), clock.report
    assert clock.report.rate_hz == pytest.approx(100.0, rel=2e-3)
    assert np.abs(np.diff(s) - 1e7).max() > 5e7  # the stamps: stalls of 6+ periods
    assert np.abs(np.diff(t) - np.diff(true)).max() < 0.2e7
    np.testing.assert_array_equal(model_times(s), t)
    clock, out, used, fed = StreamClock("/js"), [], 0, 0  # in chunks: the same times
    while used < s.size:
        fed = min(s.size, fed + 257)
        part = clock.times(s[used:fed], final=fed == s.size)
        clock.consume(part.size)
        used += part.size
        out.append(part)
    np.testing.assert_array_equal(np.concatenate(out), t)


def test_log_times_on_a_log_s_rows(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """``read_source`` of an npz log with late-delivered rows gives the loop's times and
    metadata ``clock``; ``--clock stamps`` keeps the stamps; an exact log is untouched."""
    from fixed_helpers import as_log, synthetic_log, ur10

    from contact_residuals.io.log import write_log
    from contact_residuals.pipeline.estimate_file import read_source

    robot = ur10()
    lg = as_log(synthetic_log(robot, duration=30.0, dt=1e-2, seed=1))
    exact = tmp_path / "exact.npz"
    write_log(exact, lg)
    assert read_source(exact, robot).time is not None
    np.testing.assert_array_equal(read_source(exact, robot).time, lg.time)
    assert "clock" not in read_source(exact, robot).metadata
    s, true = _late_stream(np.random.default_rng(4), len(lg), 1e7)
    from dataclasses import replace

    late = tmp_path / "late.npz"
    write_log(late, replace(lg, time=(s - s[0]) * 1e-9))
    got = read_source(late, robot)
    assert got.metadata["clock"]["reason"].startswith("late deliveries")
    np.testing.assert_allclose(np.diff(got.time), np.diff(true) * 1e-9, atol=2e-3)
    kept = read_source(late, robot, clock="stamps")
    np.testing.assert_array_equal(kept.time, (s - s[0]) * 1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_uneven_sampling_with_short_intervals_keeps_its_stamps(seed: int) -> None:
    """A stream that truly samples unevenly, intervals 0.1-1.9 periods (1 in 9 under a
    quarter period, as a burst's): its phase wanders, late deliveries catch up; it keeps its
    stamps (it used to be re-timed as late deliveries)."""
    d = np.round(1e7 * np.random.default_rng(seed).uniform(0.1, 1.9, 3000)).astype(np.int64)
    s = np.cumsum(d)
    clock = StreamClock("/js")
    np.testing.assert_array_equal(clock.times(s, final=True), s)
    assert clock.report is not None and clock.report.reason == "the stream samples unevenly"
