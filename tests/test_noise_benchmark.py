"""benchmark-noise: the quick run produces the side-by-side table (first-order at its best
gain and Kalman, each with the given and the IMU-estimated base state)."""

from __future__ import annotations

import numpy as np

from contact_residuals.experiments.noise_benchmark import (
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
    # ratios are against the first column (first-order, given base state)
    ref = g["first_order_best"]["force"]["rel_rms"]
    assert np.isclose(r["ratio"]["kalman est."]["force"], r["estimated"]["kalman"]["force"] / ref)
    assert np.isclose(r["ratio"]["FO given"]["force"], 1.0) and set(r["ratio"]) == set(COLUMNS)
    assert r["timing"]["kalman_over_first_order"] > 0
    text = format_table(res)
    assert "FO est." in text and "kalman est." in text and "seeds 3-3" in text
    # the cache is reused (no new simulation) and gives the same figures
    cached = sorted((tmp_path / "cache").glob("*.pkl"))
    assert len(cached) == 4  # three pushes and the contact-free log
    again = run_noise_benchmark(quick=True, seed_offset=3, cache=str(tmp_path / "cache"))
    assert again["all"]["estimated"]["kalman"] == res["all"]["estimated"]["kalman"]
    assert sorted((tmp_path / "cache").glob("*.pkl")) == cached
