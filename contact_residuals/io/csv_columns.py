"""Header-less CSV logs (a robot's own logger) read through a column mapping (DESIGN.md
"Files": "A header-less CSV ... is read through the same kind of mapping").

The mapping is a TOML file with a ``[csv]`` table; columns are given by index (0-based), each
signal with a scale factor into SI units (e.g. torque = drive gain × motor current):

.. code-block:: toml

    [csv]
    header = false                # true: skip the first non-comment line
    delimiter = ","
    [joints]
    names = ["shoulder_pan_joint", "shoulder_lift_joint", ...]   # URDF names, column order
    [time]
    column = 0
    scale = 1.0                   # s per unit (1e-9 for ns stamps)
    [q]
    columns = 1                   # first of n consecutive columns, or a list of n indices
    scale = 1.0                   # rad per unit (0.0174533 for degrees)
    [dq]
    columns = 7
    [tau]
    columns = 13
    units = "A"                   # what the column holds (for people)
    scale = [10.0, 10.6956, ...]  # drive gains, N·m per unit: τ = gain × current
    [target_current]              # optional: the controller's commanded current (A) and
    columns = 19                  # the torque it commanded it for (N·m): the drive gains
    [target_torque]               # are identified from them (calibration.drive_gains)
    columns = 25
    [limits]                      # optional: |value| (SI, after scaling) beyond = corrupt row
    q = 50.0
    dq = 50.0
    tau = 2000.0
    time = 1e9

A fixed-base arm logs no base state: the log gets the base at rest, world_R_base = identity
(the mount of a fixed base). Bad rows are dropped with a warning naming them, never a crash:
a row with fewer values than the first row (a truncated last line), a non-number, NaN or
Inf, a value beyond its ``[limits]`` (a logger's uninitialised buffer), a time not after the
previous kept row's. A mapping without ``[csv]`` is a bag's topic mapping
(:mod:`~contact_residuals.io.bag_mapping`).
"""

from __future__ import annotations

import json
import math
import sys
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.log import PathLike, RobotLog, log_from_dict

if TYPE_CHECKING:
    from contact_residuals.dynamics.model import RobotModel

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "ColumnMapping",
    "parse_column_mapping",
    "read_column_mapping",
    "is_column_mapping",
    "read_columns_csv",
]

Array = NDArray[np.float64]
SIGNALS = ("q", "dq", "tau", "target_current", "target_torque")
#: optional signals (a missing table: no such key in the log)
OPTIONAL_SIGNALS = ("tau", "target_current", "target_torque")
#: log key of each optional controller signal (io.log DRIVE_TARGET_KEYS)
TARGET_KEYS = {"target_current": "drive_target_current", "target_torque": "drive_target_torque"}
#: Rows named one by one in the warning; the rest are counted.
_NAMED_ROWS = 5


@dataclass(frozen=True)
class ColumnMapping:
    """Where each signal is in a header-less CSV row, and its scale into SI units.

    Attributes:
        joint_names: URDF joint names, in the order of the columns.
        time_column: index of the time column; time_scale: s per unit.
        columns: signal ("q", "dq", "tau", "target_current", "target_torque") → (n,) column
            indices.
        scale: signal → (n,) factors into SI (rad, rad/s, N·m), e.g. drive gains for currents.
        units: signal → what the raw column holds (informative, e.g. "A").
        limits: signal or "time" → largest plausible |value| (SI); beyond = corrupt row.
        header: skip the first non-comment line.
        delimiter: the column separator.
        source: where the mapping came from (for messages).
    """

    joint_names: tuple[str, ...]
    time_column: int
    columns: dict[str, NDArray[np.int64]]
    scale: dict[str, Array]
    time_scale: float = 1.0
    units: dict[str, str] = field(default_factory=dict)
    limits: dict[str, float] = field(default_factory=dict)
    header: bool = False
    delimiter: str = ","
    source: str = "mapping"

    @property
    def width(self) -> int:
        """Values a row needs: one past the largest column used."""
        used = [self.time_column, *(int(c.max()) for c in self.columns.values())]
        return max(used) + 1

    def to_dict(self) -> dict[str, Any]:
        """JSON-able summary (the log's metadata keeps it: drive gains, units)."""
        return {
            "joint_names": list(self.joint_names),
            "time": {"column": self.time_column, "scale": self.time_scale},
            **{
                s: {
                    "columns": self.columns[s].tolist(),
                    "scale": self.scale[s].tolist(),
                    "units": self.units.get(s, ""),
                }
                for s in self.columns
            },
        }


def is_column_mapping(path: PathLike) -> bool:
    """True when the TOML file at ``path`` has a ``[csv]`` table (a column mapping)."""
    p = Path(path)
    try:
        return "csv" in tomllib.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False


def _number(x: Any, where: str, positive: bool = False) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise ContactResidualsError(f"{where} must be a finite number, got {x!r}")
    if positive and x <= 0:
        raise ContactResidualsError(f"{where} must be positive, got {x!r}")
    return float(x)


def _index(x: Any, where: str) -> int:
    if isinstance(x, bool) or not isinstance(x, int) or x < 0:
        raise ContactResidualsError(f"{where} must be a column index >= 0, got {x!r}")
    return int(x)


def parse_column_mapping(data: Mapping[str, Any], source: str = "mapping") -> ColumnMapping:
    """Validate a column mapping given as a dict (the parsed TOML, module docstring).

    Raises:
        ContactResidualsError: unknown keys, missing tables, bad indices or scales.
    """
    allowed = {"csv", "joints", "time", "limits", *SIGNALS}
    for key in data:
        if key not in allowed:
            raise ContactResidualsError(
                f"{source}: unknown table {key!r} (allowed: {', '.join(sorted(allowed))})"
            )
    csv_t = data.get("csv", {})
    if not isinstance(csv_t, Mapping) or set(csv_t) - {"header", "delimiter"}:
        raise ContactResidualsError(f"{source}: [csv] takes header and delimiter only")
    header = csv_t.get("header", False)
    delimiter = csv_t.get("delimiter", ",")
    if not isinstance(header, bool):
        raise ContactResidualsError(f"{source}: csv.header must be true or false")
    if not isinstance(delimiter, str) or len(delimiter) != 1:
        raise ContactResidualsError(f"{source}: csv.delimiter must be one character")
    joints_t = data.get("joints", {})
    names = joints_t.get("names") if isinstance(joints_t, Mapping) else None
    if not isinstance(names, list) or not names or not all(isinstance(s, str) for s in names):
        raise ContactResidualsError(f"{source}: [joints] names must be a list of joint names")
    if len(set(names)) != len(names):
        raise ContactResidualsError(f"{source}: joints.names has duplicates")
    n = len(names)
    time_t = data.get("time")
    if not isinstance(time_t, Mapping) or "column" not in time_t:
        raise ContactResidualsError(f"{source}: [time] column is required")
    if set(time_t) - {"column", "scale", "units"}:
        raise ContactResidualsError(f"{source}: [time] takes column, scale and units")
    t_col = _index(time_t["column"], f"{source}: time.column")
    t_scale = _number(time_t.get("scale", 1.0), f"{source}: time.scale", positive=True)
    columns: dict[str, NDArray[np.int64]] = {}
    scale: dict[str, Array] = {}
    units: dict[str, str] = {}
    for s in SIGNALS:
        t = data.get(s)
        if t is None:
            if s in OPTIONAL_SIGNALS:
                continue
            raise ContactResidualsError(f"{source}: [{s}] columns are required")
        if not isinstance(t, Mapping) or set(t) - {"columns", "scale", "units"}:
            raise ContactResidualsError(f"{source}: [{s}] takes columns, scale and units")
        cols = t.get("columns")
        if isinstance(cols, list):
            if len(cols) != n:
                raise ContactResidualsError(
                    f"{source}: {s}.columns has {len(cols)} indices for {n} joints"
                )
            idx = [_index(c, f"{source}: {s}.columns") for c in cols]
        else:
            first = _index(cols, f"{source}: {s}.columns")
            idx = list(range(first, first + n))
        columns[s] = np.array(idx, dtype=np.int64)
        sc = t.get("scale", 1.0)
        if isinstance(sc, list):
            if len(sc) != n:
                raise ContactResidualsError(
                    f"{source}: {s}.scale has {len(sc)} values for {n} joints"
                )
            vals = [_number(v, f"{source}: {s}.scale") for v in sc]
        else:
            vals = [_number(sc, f"{source}: {s}.scale")] * n
        if any(v == 0 for v in vals):
            raise ContactResidualsError(f"{source}: {s}.scale must not be 0")
        scale[s] = np.array(vals)
        u = t.get("units", "")
        if not isinstance(u, str):
            raise ContactResidualsError(f"{source}: {s}.units must be a string")
        units[s] = u
    used = [t_col, *(int(c) for cols in columns.values() for c in cols)]
    if len(set(used)) != len(used):
        raise ContactResidualsError(f"{source}: a column is mapped twice")
    lim_t = data.get("limits", {})
    if not isinstance(lim_t, Mapping):
        raise ContactResidualsError(f"{source}: [limits] must be a table")
    limits: dict[str, float] = {}
    for key, v in lim_t.items():
        if key not in (*SIGNALS, "time"):
            raise ContactResidualsError(
                f"{source}: unknown limit {key!r} ({', '.join(SIGNALS)}, time)"
            )
        limits[key] = _number(v, f"{source}: limits.{key}", positive=True)
    return ColumnMapping(
        tuple(names), t_col, columns, scale, t_scale, units, limits, header, delimiter, source
    )


def read_column_mapping(path: PathLike) -> ColumnMapping:
    """Read and validate a column-mapping TOML file.

    Raises:
        ContactResidualsError: missing file, TOML syntax error or invalid content.
    """
    from contact_residuals.io.bag_mapping import read_mapping_toml

    p = Path(path)
    data = read_mapping_toml(p)
    if "csv" not in data:
        raise ContactResidualsError(f"mapping {p}: no [csv] table (not a column mapping)")
    return parse_column_mapping(data, f"mapping {p.name}")


def _rows_text(rows: list[int]) -> str:
    head = ", ".join(str(r) for r in rows[:_NAMED_ROWS])
    more = f" and {len(rows) - _NAMED_ROWS} more" if len(rows) > _NAMED_ROWS else ""
    return head + more


def read_columns_csv(
    path: PathLike, mapping: ColumnMapping, robot: RobotModel | None = None, torques: bool = True
) -> RobotLog:
    """Read a header-less CSV log through its column mapping (module docstring).

    Args:
        path: the CSV file.
        mapping: the columns (:func:`read_column_mapping`).
        robot: if given, joints are matched by name and put into the robot's order.
        torques: False: a mapping without ``[tau]`` is accepted (``tau_motor`` NaN).

    Returns:
        The log (base at rest, identity orientation; ``drive_target_current`` /
        ``drive_target_torque`` when mapped and the file has their columns; metadata
        ``csv_columns`` = the mapping, ``dropped_rows`` = the line numbers dropped, ``base`` =
        "fixed").

    Raises:
        ContactResidualsError: missing file, no valid row, a mapping without torques, a joint
            the robot lacks.
    """
    p = Path(path)
    if not p.is_file():
        raise ContactResidualsError(f"CSV file not found: {p}")
    if torques and "tau" not in mapping.columns:
        raise ContactResidualsError(f"{mapping.source}: [tau] columns are required here")
    # the controller's columns are optional in the file (a logger version without them)
    needed = {s: c for s, c in mapping.columns.items() if s not in TARGET_KEYS}
    width = max([mapping.time_column, *(int(c.max()) for c in needed.values())]) + 1
    rows: list[list[float]] = []
    linenos: list[int] = []
    dropped: dict[str, list[int]] = {}
    expected: int | None = None
    present: dict[str, NDArray[np.int64]] = dict(mapping.columns)
    want = np.zeros(0, dtype=np.int64)

    def drop(reason: str, lineno: int) -> None:
        dropped.setdefault(reason, []).append(lineno)

    try:
        with open(p, encoding="utf-8") as f:
            skip_header = mapping.header
            for lineno, line in enumerate(f, start=1):
                s = line.strip()
                if not s or s.startswith("#"):
                    continue
                if skip_header:
                    skip_header = False
                    continue
                cells = s.split(mapping.delimiter)
                if expected is None:
                    expected = len(cells)
                    if expected < width:
                        raise ContactResidualsError(
                            f"CSV {p}: line {lineno} has {expected} values, the mapping uses "
                            f"{width} columns"
                        )
                    present = {s: c for s, c in mapping.columns.items() if int(c.max()) < expected}
                    want = np.concatenate([[mapping.time_column], *present.values()])
                if len(cells) < expected:
                    drop(f"fewer than {expected} values (truncated)", lineno)
                    continue
                try:
                    vals = [float(cells[i]) for i in want]
                except ValueError:
                    drop("a value that is not a number", lineno)
                    continue
                rows.append(vals)
                linenos.append(lineno)
    except UnicodeDecodeError:
        raise ContactResidualsError(f"CSV {p} is not UTF-8 text") from None
    n = len(mapping.joint_names)
    table = np.array(rows, dtype=np.float64).reshape(len(rows), 1 + len(present) * n)
    lines = np.array(linenos, dtype=np.int64)
    time = table[:, 0] * mapping.time_scale
    signals: dict[str, Array] = {}
    for i, s in enumerate(present):
        signals[s] = table[:, 1 + i * n : 1 + (i + 1) * n] * mapping.scale[s]
    ok = np.isfinite(table).all(axis=1)
    for r in np.flatnonzero(~ok):
        drop("NaN or Inf", int(lines[r]))
    for key, lim in mapping.limits.items():
        a = time[:, None] if key == "time" else signals.get(key)
        if a is None:
            continue
        bad = ok & ~(np.abs(a) <= lim).all(axis=1)
        for r in np.flatnonzero(bad):
            drop(f"|{key}| beyond its limit {lim:g} (corrupt)", int(lines[r]))
        ok &= ~bad
    keep = np.flatnonzero(ok)
    kept: list[int] = []
    last = -math.inf
    for r in keep:  # time must increase: a row at or before the previous kept one goes
        if time[r] > last:
            kept.append(int(r))
            last = time[r]
        else:
            drop("a time not after the previous row's", int(lines[r]))
    if dropped:
        parts = [f"{len(v)} with {k} (line {_rows_text(v)})" for k, v in dropped.items()]
        warnings.warn(f"CSV {p}: dropped {'; '.join(parts)}", stacklevel=2)
    if len(kept) < 2:
        raise ContactResidualsError(f"CSV {p}: fewer than 2 valid rows")
    sel = np.array(kept, dtype=np.int64)
    T = sel.size
    data: dict[str, Any] = {
        "time": time[sel],
        "joint_names": np.array(mapping.joint_names, dtype=str),
        "q": signals["q"][sel],
        "dq": signals["dq"][sel],
        "base_quaternion": np.tile([0.0, 0.0, 0.0, 1.0], (T, 1)),
        "base_angular_velocity": np.zeros((T, 3)),
        "base_linear_velocity": np.zeros((T, 3)),
        "ft_frames": np.zeros(0, dtype="<U1"),
        "ft_force": np.zeros((T, 0, 3)),
        "ft_moment": np.zeros((T, 0, 3)),
        "metadata": json.dumps(
            {
                "csv_columns": mapping.to_dict(),
                "dropped_rows": sorted(r for v in dropped.values() for r in v),
                "base": "fixed",  # no base state logged: the base keys are the mount at rest
            }
        ),
    }
    if "tau" in signals:
        data["tau_motor"] = signals["tau"][sel]
    for s, key in TARGET_KEYS.items():
        if s in signals:
            data[key] = signals[s][sel]
    try:
        return log_from_dict(data, robot, torques)
    except ContactResidualsError as exc:
        raise ContactResidualsError(f"CSV {p}: {exc}") from None
