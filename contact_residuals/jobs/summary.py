"""The batch's summary table: one row per log (``summary.parquet`` and ``summary.csv``).

Columns (:data:`COLUMNS`): the log's name, input and output paths, ``status`` ("ok",
"skipped": an up-to-date estimate of an earlier run, or "error") and ``error`` (one line);
``duration_s``, ``samples``, ``joints``; the observer and the base state ("given" /
"estimated", "fixed" for a fixed-base robot: then no r_ext peak, NaN, and no base figures);
with localization, ``detections`` (contact intervals), ``contact_time_s``,
``contact_intervals`` ("start-end s link peak N; …"), ``peak_force_N`` and its link; the
peak of the external residual's force ``peak_r_ext_force_N`` (F0, any run); the base-state
figures over the log (estimated base state when there is one, else the given one):
``base_tilt_max_deg`` (base z axis from world up), ``base_travel_m`` (largest horizontal
distance from the start), ``base_speed_max_m_s``; the warnings of the estimate (one line
each, ``; ``-separated); and the task's ``wall_s``, ``cpu_s`` (its process's CPU time: the
per-task cost of the scale-out figures) and ``worker``.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["COLUMNS", "SummaryAccumulator", "write_summary", "intervals_of"]

#: column → pyarrow type name (the CSV has the same columns, in this order)
COLUMNS: dict[str, str] = {
    "log": "string",
    "input": "string",
    "output": "string",
    "status": "string",
    "error": "string",
    "duration_s": "float64",
    "samples": "int64",
    "joints": "int64",
    "observer": "string",
    "base_state": "string",
    "detections": "int64",
    "contact_time_s": "float64",
    "contact_intervals": "string",
    "peak_force_N": "float64",
    "peak_force_link": "string",
    "peak_r_ext_force_N": "float64",
    "base_tilt_max_deg": "float64",
    "base_travel_m": "float64",
    "base_speed_max_m_s": "float64",
    "warnings": "string",
    "wall_s": "float64",
    "cpu_s": "float64",
    "worker": "string",
}


def intervals_of(flags: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """[start, stop) sample ranges where ``flags`` is true."""
    f = np.concatenate([[False], np.asarray(flags, dtype=bool), [False]]).astype(np.int8)
    d = np.diff(f)
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def _tilt_deg(quat: NDArray[np.float64]) -> NDArray[np.float64]:
    x, y = quat[:, 0], quat[:, 1]  # (x, y, z, w): cos of the base z axis' tilt
    return np.asarray(np.degrees(np.arccos(np.clip(1.0 - 2.0 * (x * x + y * y), -1, 1))))


class SummaryAccumulator:
    """The figures of one log's estimate, fed the whole estimate or its chunks in order
    (:func:`~contact_residuals.pipeline.estimate_file.estimate_file`'s ``on_estimate``)."""

    def __init__(self) -> None:
        self.samples = 0
        self.t_first = math.nan
        self.t_last = math.nan
        self.joints = 0
        self.peak_r_ext = 0.0
        self.meta: dict[str, Any] = {}
        self.loc: dict[str, Any] = {}
        self.base: dict[str, float] = {}

    def add(self, est: dict[str, NDArray[Any]], log: Any = None) -> None:
        """One estimate dictionary (and its log, None for a chunk of a stream)."""
        t = np.asarray(est["time"])
        if t.size == 0:
            return
        if self.samples == 0:
            self.t_first = float(t[0])
        self.t_last = float(t[-1])
        self.samples += int(t.size)
        self.joints = int(np.shape(est["r_int"])[1])
        if "metadata" in est and not self.meta:
            self.meta = json.loads(str(np.asarray(est["metadata"])[()]))
        if self.fixed:  # a fixed base: r_ext is not observable (NaN), the base does not move
            self.peak_r_ext = math.nan
        else:
            f = np.linalg.norm(np.asarray(est["r_ext_force"]), axis=1)
            self.peak_r_ext = max(self.peak_r_ext, float(np.max(f)))
        if "contact_detected" in est:
            self._localization(est)
        if self.fixed:
            pass
        elif "base_quaternion" in est:
            self._base(est["base_quaternion"], est.get("base_position"),
                       est.get("base_linear_velocity"))  # fmt: skip
        elif log is not None:
            self._base(log.base_quaternion, log.base_position, log.base_linear_velocity)

    @property
    def fixed(self) -> bool:
        """Whether the estimate is of a fixed-base robot (metadata ``"base": "fixed"``)."""
        return self.meta.get("base") == "fixed"

    def _localization(self, est: dict[str, NDArray[Any]]) -> None:
        t = np.asarray(est["time"])
        flags = np.asarray(est["contact_detected"], dtype=bool)
        links = np.asarray(est["contact_link"]).astype(str)
        force = np.linalg.norm(np.asarray(est["contact_force_world"], dtype=float), axis=1)
        force = np.where(np.isfinite(force), force, 0.0)
        dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
        parts, peak, peak_link, total = [], 0.0, "", 0.0
        for a, b in intervals_of(flags):
            named = links[a:b][links[a:b] != ""]
            if named.size:
                vals, counts = np.unique(named, return_counts=True)
                link = str(vals[int(np.argmax(counts))])
            else:
                link = ""
            p = float(np.max(force[a:b]))
            if p > peak:
                peak, peak_link = p, str(links[a + int(np.argmax(force[a:b]))])
            stop = float(t[b - 1]) + dt
            total += stop - float(t[a])
            parts.append(f"{float(t[a]):.3f}-{stop:.3f} s {link or '?'} {p:.1f} N")
        self.loc = {
            "detections": len(parts),
            "contact_time_s": total,
            "contact_intervals": "; ".join(parts),
            "peak_force_N": peak if parts else math.nan,
            "peak_force_link": peak_link,
        }

    def _base(self, quat: Any, position: Any, velocity: Any) -> None:
        q = np.asarray(quat, dtype=float)
        self.base["base_tilt_max_deg"] = float(np.max(_tilt_deg(q)))
        if position is not None:
            p = np.asarray(position, dtype=float)
            self.base["base_travel_m"] = float(np.max(np.linalg.norm(p[:, :2] - p[0, :2], axis=1)))
        if velocity is not None:
            v = np.asarray(velocity, dtype=float)
            self.base["base_speed_max_m_s"] = float(np.max(np.linalg.norm(v, axis=1)))

    def row(self) -> dict[str, Any]:
        """The summary columns this accumulator knows."""
        dt = (self.t_last - self.t_first) / (self.samples - 1) if self.samples > 1 else 0.0
        return {
            "duration_s": self.t_last - self.t_first + dt if self.samples else math.nan,
            "samples": self.samples,
            "joints": self.joints,
            "observer": str(self.meta.get("observer", "first-order")),
            "base_state": "fixed" if self.fixed else str(self.meta.get("base_state", "given")),
            "peak_r_ext_force_N": self.peak_r_ext,
            **self.loc,
            **self.base,
        }


def _normalized(row: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, kind in COLUMNS.items():
        v = row.get(key)
        if kind == "string":
            out[key] = "" if v is None else str(v)
        elif v is None or (isinstance(v, float) and math.isnan(v)):
            out[key] = None
        else:
            out[key] = int(v) if kind == "int64" else float(v)
    return out


def write_summary(rows: list[dict[str, Any]], out_dir: Path) -> tuple[Path, Path]:
    """Write ``summary.parquet`` and ``summary.csv`` (atomically) in ``out_dir``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from contact_residuals.io.files import atomic_output

    table_rows = [_normalized(r) for r in rows]
    schema = pa.schema([(k, getattr(pa, kind)()) for k, kind in COLUMNS.items()])
    table = pa.Table.from_pylist(table_rows, schema=schema)
    parquet, text = out_dir / "summary.parquet", out_dir / "summary.csv"
    with atomic_output(parquet) as tmp:
        pq.write_table(table, tmp)
    with atomic_output(text) as tmp, tmp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(list(COLUMNS))
        for r in table_rows:
            w.writerow(["" if r[k] is None else _cell(r[k]) for k in COLUMNS])
    return parquet, text


def _cell(v: Any) -> str:
    return repr(v) if isinstance(v, float) else str(v)
