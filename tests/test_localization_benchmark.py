"""benchmark-localization helpers (the Monte-Carlo run itself is a benchmark, not a test)."""

from __future__ import annotations

import numpy as np

from contact_residuals.experiments.localization_benchmark import slowest_detections


def test_slowest_detections_lists_missed_then_slowest() -> None:
    rows = {
        "delay": [0.008, np.nan, 0.0301, 0.012],
        "push_link": ["a", "b", "c", "d"],
        "push_force": [20.0, 11.04, 10.0, 30.0],
    }
    out = slowest_detections(rows, count=3)
    assert [r["link"] for r in out] == ["b", "c", "d"]
    assert out[0]["delay_ms"] is None and out[1] == {"link": "c", "force_N": 10.0, "delay_ms": 30.1}
