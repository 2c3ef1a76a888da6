"""benchmark-localization helpers and a short run with the estimated base state (the
Monte-Carlo run itself is a benchmark, not a test)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from contact_residuals.cli import main
from contact_residuals.errors import ContactResidualsError
from contact_residuals.jobs.localization_benchmark import (
    run_localization_benchmark,
    slowest_detections,
)


def test_slowest_detections_lists_missed_then_slowest() -> None:
    rows = {
        "delay": [0.008, np.nan, 0.0301, 0.012],
        "push_link": ["a", "b", "c", "d"],
        "push_force": [20.0, 11.04, 10.0, 30.0],
    }
    out = slowest_detections(rows, count=3)
    assert [r["link"] for r in out] == ["b", "c", "d"]
    assert out[0]["delay_ms"] is None and out[1] == {"link": "c", "force_N": 10.0, "delay_ms": 30.1}


def test_imu_base_state_localizes_on_the_estimate() -> None:
    """--base-state imu: the residuals use the base state estimated from the simulated IMU
    (it differs from the simulator's), and pushes after the estimator's settle are localized
    on it (errors against the simulator's truth), next to the given base on the same logs."""
    res = run_localization_benchmark(
        "talos", contacts=4, pairs=0, seed=3, chunk=4, base_state="imu", timing=False
    )
    assert res["base_state"] == "estimated" and not res["falls"]
    est, given = res["standard_noise"], res["standard_noise_given_base"]
    assert "noise_free" not in res and est["n"] == given["n"] == 4
    # the estimate is not the simulator's base state, but close to it
    assert 1e-5 < est["median_base_position_error_m"] < 0.02
    assert 1e-4 < est["median_base_rotation_error_deg"] < 1.0
    assert est["median_error_m"] != given["median_error_m"]
    assert est["within_3cm"] >= 0.75 and est["within_3cm_base_frame"] >= 0.75
    assert est["detected"] == 1.0 and est["correct_body"] >= 0.75


def test_bad_base_state_is_a_one_line_error(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["benchmark-localization", "--base-state", "given-ish", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.splitlines()) == 1 and err.startswith("error: "), err
    assert "--base-state" in err and "Traceback" not in err
    with pytest.raises(ContactResidualsError, match="base state must be one of given, imu"):
        run_localization_benchmark("talos", contacts=1, pairs=0, base_state="estimated")
    # a robot without foot F/T: pairs and the IMU path are refused in one line naming it
    rc = main(["benchmark-localization", "--robot", "go2", "--contacts", "2", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.splitlines()) == 1 and "go2 has no foot force" in err, err
    # a fixed-base arm: one line (was an internal KeyError 'base_quaternion')
    rc = main(["benchmark-localization", "--robot", "panda", "--contacts", "2", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.splitlines()) == 1 and "panda is fixed-base" in err, err


def test_a_robot_without_foot_ft_is_benchmarked_through_the_estimate() -> None:
    """Go2 (point feet, no F/T keys in its logs): the pushes are 5-20 % of its weight and
    are evaluated on ``estimate --noise standard --localize`` (the feet's reactions
    estimated), standard noise only."""
    from contact_residuals.jobs.cluster import cached_robot
    from contact_residuals.jobs.localization_benchmark import push_forces

    go2 = cached_robot("go2")
    low, high = push_forces(go2)
    weight = go2.total_mass * 9.81
    assert low == pytest.approx(0.05 * weight, abs=0.05) and high == pytest.approx(
        0.2 * weight, abs=0.05
    )
    res = run_localization_benchmark("go2", contacts=2, pairs=0, seed=9, chunk=2, timing=False)
    assert "noise_free" not in res and res["force_range_n"] == [low, high]
    rows = res["standard_noise"]
    assert rows["n"] == 2 and rows["detected"] == 1.0 and rows["false_detections"] == 0
    assert rows["median_delay_s"] < 0.03 and rows["median_force_error_N"] < 0.5 * low


def test_figures_equal_on_a_local_cluster() -> None:
    """Each run of pushes is a task with its own random stream: on a Dask LocalCluster of 2
    workers the figures are a serial run's (the timings aside)."""
    kw = {"contacts": 1, "pairs": 1, "chunk": 1, "seed": 5, "timing": False}
    serial = run_localization_benchmark("talos", **kw)  # type: ignore[arg-type]
    dist = run_localization_benchmark("talos", scheduler="local", workers=2, **kw)  # type: ignore[arg-type]
    timings = {"localize_log_time_per_push_ms", "median_query_ms"}

    def figures(res: dict) -> str:  # type: ignore[type-arg]
        out = {k: ({kk: vv for kk, vv in v.items() if kk not in timings}
                   if isinstance(v, dict) else v) for k, v in res.items()}  # fmt: skip
        return json.dumps(out, sort_keys=True, default=float)  # NaN-safe

    assert figures(dist) == figures(serial)
    assert serial["noise_free"]["n"] == 1 and serial["pairs_noise_free"]["n"] == 1


def test_push_force_range_per_robot_and_option(capsys: pytest.CaptureFixture[str]) -> None:
    """G1 and iCub are pushed with 8-20 N (issue 25), other robots with 10-50 N; the range is
    an option, recorded in the results, and a bad one is a one-line error."""
    from contact_residuals.jobs.localization_benchmark import push_forces

    assert push_forces("g1") == push_forces("icub") == (8.0, 20.0)
    assert push_forces("talos") == (10.0, 50.0)
    res = run_localization_benchmark(
        "talos", contacts=2, pairs=0, seed=4, chunk=2, timing=False, force_range=(12.0, 13.0)
    )
    assert res["force_range_n"] == [12.0, 13.0]
    rows = res["noise_free"]
    assert rows["n"] == 2 and rows["detected"] == 1.0 and rows["over_30ms_10N"] == 0
    forces = [r["force_N"] for r in rows["slowest_detections"]]
    assert len(forces) == 2 and all(12.0 <= f <= 13.0 for f in forces)
    rc = main(["benchmark-localization", "--force-range", "5", "0", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.splitlines()) == 1 and "force range" in err, err
