"""benchmark-noise: the quick run produces the side-by-side table (first-order at its best
gain and Kalman, each with the given and the IMU-estimated base state)."""

from __future__ import annotations

import json

import numpy as np

from contact_residuals.jobs.noise_benchmark import (
    COLUMNS,
    format_table,
    run_noise_benchmark,
)


def test_quick_benchmark_runs(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    res = run_noise_benchmark(quick=True, seed_offset=3, cache=str(tmp_path / "cache"))
    assert res["seeds"] == [3]
    r = res["robots"]["talos"]
    for v in ("given", "estimated"):
        x = r[v]
        for m in ("r_int", "force", "moment"):
            assert np.isfinite(x["kalman"][m]) and x["first_order_best"][m]["rel_rms"] > 0
        assert x["step_pushes"] == 2 and np.isfinite(x["early_push_delay_ms_max"])
        assert x["detection_delay_ms_max"] < 60
    g = r["given"]
    assert g["kalman"]["force"] < g["first_order_best"]["force"]["rel_rms"]
    # the two-sided (smoothed) line: below the causal Kalman estimate, both base states
    for v in ("given", "estimated"):
        for m in ("r_int", "force", "moment"):
            assert r[v]["smoothed"][m] < r[v]["kalman"][m], (v, m)
        assert np.isfinite(r[v]["localized_force_smoothed_rel_rms"])
    # ratios are against the first column (first-order, given base state)
    ref = g["first_order_best"]["force"]["rel_rms"]
    assert np.isclose(r["ratio"]["kalman est."]["force"], r["estimated"]["kalman"]["force"] / ref)
    assert np.isclose(r["ratio"]["FO given"]["force"], 1.0) and set(r["ratio"]) == set(COLUMNS)
    assert r["timing"]["kalman_over_first_order"] > 0
    text = format_table(res)
    assert "FO est." in text and "kalman est." in text and "seeds 3-3" in text
    assert "smoothed given" in text and "smoothed est." in text
    # the cache is reused (no new simulation) and gives the same figures, also with the tasks
    # (a seed's pushes, the contact-free log) on a local Dask cluster of 2 workers
    cached = sorted((tmp_path / "cache").glob("*.pkl"))
    assert len(cached) == 4  # three pushes and the contact-free log
    again = run_noise_benchmark(
        quick=True, seed_offset=3, cache=str(tmp_path / "cache"), scheduler="local", workers=2
    )

    def figures(r: dict) -> str:  # type: ignore[type-arg]
        talos = {k: v for k, v in r["robots"]["talos"].items() if k != "timing"}
        return json.dumps([talos, r["all"]], sort_keys=True, default=float)  # NaN-safe

    assert figures(again) == figures(res)
    assert sorted((tmp_path / "cache").glob("*.pkl")) == cached


def test_a_push_after_which_the_robot_falls_is_drawn_again(tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """A run in which the simulated robot falls is not "a push on the standing robot": it is
    listed under falls and replaced by a new draw (one more simulation), not scored."""
    from contact_residuals.jobs import noise_benchmark as nb

    calls: list[float | None] = []
    real = nb.fell

    def fell_once(log):  # type: ignore[no-untyped-def]
        out = 0.3 if not calls else real(log)
        calls.append(out)
        return out

    monkeypatch.setattr(nb, "fell", fell_once)
    res = run_noise_benchmark(robots=("g1",), quick=True, cache=str(tmp_path / "c"))
    g = res["robots"]["g1"]["given"]
    # the faked fall first; a strong push may really tip the G1 over (then also drawn again)
    falls = g["falls"]
    assert falls[0]["time_s"] == 0.3 and all(f["time_s"] > 0 for f in falls)
    assert g["step_pushes"] == 2 and len(calls) == 3 + len(falls)
    assert calls.count(None) == 3  # every scored push stood
    assert len(list((tmp_path / "c").glob("*.pkl"))) == 3 + len(falls) + 1  # + quiet log
    assert "drawn again because the robot fell" in format_table(res)


def test_zero_seeds_is_a_user_error(capsys) -> None:  # type: ignore[no-untyped-def]
    """Was an internal ZeroDivisionError after the whole setup."""
    from contact_residuals.cli import main

    assert main(["benchmark-noise", "--seeds", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "positive integer" in err[0]
