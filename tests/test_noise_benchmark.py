"""benchmark-noise: the quick run produces a table with both observers."""

from __future__ import annotations

import numpy as np

from contact_residuals.experiments.noise_benchmark import format_table, run_noise_benchmark


def test_quick_benchmark_runs() -> None:
    res = run_noise_benchmark(quick=True)
    r = res["robots"]["talos"]
    for m in ("r_int", "force", "moment"):
        assert np.isfinite(r["kalman"][m]) and r["first_order_best"][m]["rel_rms"] > 0
    assert r["kalman"]["force"] < r["first_order_best"]["force"]["rel_rms"]
    assert r["timing"]["kalman_over_first_order"] > 0
    text = format_table(res)
    assert "kalman" in text and "first-order best" in text
