"""Robot logs as one CSV file (robots that do not log ROS bags).

One header row, then one row per sample, comma-separated, SI units. Columns (any order):

- ``time`` (s, strictly increasing);
- ``q/<joint>``, ``dq/<joint>``, ``tau/<joint>`` for every joint (URDF names; joints the robot
  lacks are ignored with a warning, joints of the robot that are missing are an error);
- ``ft/<frame>/force_x`` … ``force_z``, ``ft/<frame>/moment_x`` … ``moment_z`` per F/T sensor
  (the wrench the environment applies to the robot, sensor frame, moment about its origin);
- optional ``imu/<frame>/angular_velocity_x`` … ``_z``, ``imu/<frame>/linear_acceleration_x`` …
  ``_z`` (gyroscope and accelerometer in the IMU frame ``<frame>``);
- ``base/quaternion_x`` … ``_w`` (world_R_base), ``base/angular_velocity_x`` … ``_z``,
  ``base/linear_velocity_x`` … ``_z`` (base frame), optional ``base/position_x`` … ``_z`` (world).

Lines starting with ``#`` are comments; ``# metadata: {json}`` carries the log's metadata.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.files import atomic_output
from contact_residuals.io.log import PathLike, RobotLog, log_from_dict

if TYPE_CHECKING:
    from contact_residuals.dynamics.model import RobotModel

__all__ = ["read_csv", "write_csv", "log_to_columns", "is_csv"]

_XYZ = ("x", "y", "z")
_BASE = {
    "base_quaternion": ("quaternion", ("x", "y", "z", "w")),
    "base_angular_velocity": ("angular_velocity", _XYZ),
    "base_linear_velocity": ("linear_velocity", _XYZ),
    "base_position": ("position", _XYZ),
}


def is_csv(path: PathLike) -> bool:
    """True when ``path`` names a ``.csv`` file."""
    return Path(path).suffix.lower() == ".csv"


def log_to_columns(log: RobotLog) -> tuple[list[str], NDArray[np.float64]]:
    """Column names and the (T, columns) table of a log (the layout of :func:`write_csv`)."""
    names: list[str] = ["time"]
    cols: list[NDArray[np.float64]] = [log.time[:, None]]
    for prefix, a in (("q", log.q), ("dq", log.dq), ("tau", log.tau_motor)):
        names += [f"{prefix}/{j}" for j in log.joint_names]
        cols.append(a)
    for i, frame in enumerate(log.ft_frames):
        names += [f"ft/{frame}/force_{c}" for c in _XYZ] + [f"ft/{frame}/moment_{c}" for c in _XYZ]
        cols += [log.ft_force[:, i], log.ft_moment[:, i]]
    if log.imu_frame is not None:
        frame = log.imu_frame
        for key in ("angular_velocity", "linear_acceleration"):
            names += [f"imu/{frame}/{key}_{c}" for c in _XYZ]
            cols.append(np.asarray(getattr(log, f"imu_{key}"), dtype=float))
    for key, (name, comps) in _BASE.items():
        base: NDArray[np.float64] | None = getattr(log, key)
        if base is None or not log.base_given:  # no base state: it is estimated from the IMU
            continue
        names += [f"base/{name}_{c}" for c in comps]
        cols.append(base)
    return names, np.concatenate([c.reshape(len(log), -1) for c in cols], axis=1)


def write_csv(path: PathLike, log: RobotLog) -> Path:
    """Atomically write a log as CSV (``%.17g``: float64 values read back exactly)."""
    names, table = log_to_columns(log)
    with atomic_output(path) as tmp, open(tmp, "w", encoding="utf-8", newline="\n") as f:
        if "metadata" in log.extra:
            meta = json.dumps(json.loads(str(log.extra["metadata"][()])), separators=(",", ":"))
            f.write(f"# metadata: {meta}\n")
        f.write(",".join(names) + "\n")
        np.savetxt(f, table, delimiter=",", fmt="%.17g")
    return Path(path)


def _parse(path: Path) -> tuple[list[str], NDArray[np.float64], dict[str, Any] | None, int]:
    """Header names, the numeric table, metadata and the line number of the header."""
    if not path.is_file():
        raise ContactResidualsError(f"CSV file not found: {path}")
    meta: dict[str, Any] | None = None
    try:
        with open(path, encoding="utf-8") as f:
            header_line = 0
            for line in f:
                header_line += 1
                s = line.strip()
                if not s:
                    continue
                if s.startswith("#"):
                    body = s[1:].strip()
                    if body.startswith("metadata:"):
                        try:
                            value = json.loads(body[len("metadata:") :])
                        except json.JSONDecodeError as exc:
                            raise ContactResidualsError(
                                f"CSV {path}: line {header_line}: metadata is not valid JSON "
                                f"({exc.msg})"
                            ) from None
                        meta = value if isinstance(value, dict) else {"value": value}
                    continue
                names = [c.strip() for c in s.split(",")]
                break
            else:
                raise ContactResidualsError(f"CSV {path} has no header row")
            rows: list[list[float]] = []
            lineno = header_line
            for line in f:
                lineno += 1
                s = line.strip()
                if not s or s.startswith("#"):
                    continue
                cells = s.split(",")
                if len(cells) != len(names):
                    raise ContactResidualsError(
                        f"CSV {path}: line {lineno} has {len(cells)} values for "
                        f"{len(names)} columns (truncated?)"
                    )
                try:
                    rows.append([float(c) for c in cells])
                except ValueError:
                    bad = next(c for c in cells if not _is_float(c))
                    col = names[cells.index(bad)]
                    raise ContactResidualsError(
                        f"CSV {path}: line {lineno}, column {col!r}: {bad.strip()!r} is not a "
                        "number"
                    ) from None
    except UnicodeDecodeError:
        raise ContactResidualsError(f"CSV {path} is not UTF-8 text") from None
    table = np.array(rows, dtype=np.float64).reshape(len(rows), len(names))
    return names, table, meta, header_line


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def read_csv(path: PathLike, robot: RobotModel | None = None, torques: bool = True) -> RobotLog:
    """Read and validate a CSV log (columns in the module docstring).

    Args:
        path: the ``.csv`` file.
        robot: if given, joints are matched by name (extra joints ignored with a warning,
            missing ones an error) and put into the robot's order; frames must be the robot's.
        torques: False: the ``tau/<joint>`` columns may be missing (``tau_motor`` NaN).

    Raises:
        ContactResidualsError: one line naming the file, the column and the time of the
            first problem (unknown or duplicated column, missing joint, NaN, time order, ...).
    """
    p = Path(path)
    names, table, meta, _ = _parse(p)
    index: dict[str, int] = {}
    for i, c in enumerate(names):
        if c in index:
            raise ContactResidualsError(f"CSV {p}: column {c!r} appears twice")
        index[c] = i
    if "time" not in index:
        raise ContactResidualsError(f"CSV {p}: no 'time' column")
    time = table[:, index["time"]]
    bad = ~np.isfinite(table)
    if bad.any():
        row, col = (int(x) for x in np.argwhere(bad)[0])
        when = f"t = {time[row]:.9g} s" if np.isfinite(time[row]) else f"row {row + 1}"
        raise ContactResidualsError(f"CSV {p}: column {names[col]!r} is NaN or Inf at {when}")
    joints: list[str] = []
    ft: list[str] = []
    imu: list[str] = []
    for c in names:
        parts = c.split("/")
        if c == "time":
            continue
        if parts[0] in ("q", "dq", "tau") and len(parts) == 2 and parts[1]:
            if parts[0] == "q":
                joints.append(parts[1])
        elif parts[0] == "ft" and len(parts) == 3 and parts[1]:
            if parts[1] not in ft:
                ft.append(parts[1])
        elif parts[0] == "imu" and len(parts) == 3 and parts[1]:
            if parts[1] not in imu:
                imu.append(parts[1])
        elif parts[0] == "base" and len(parts) == 2:
            pass
        else:
            raise ContactResidualsError(
                f"CSV {p}: unknown column {c!r} (expected time, q/<joint>, dq/<joint>, "
                "tau/<joint>, ft/<frame>/force_x..., imu/<frame>/..., base/...)"
            )
    if robot is not None:
        lacking = [j for j in joints if j not in set(robot.joint_names)]
        if lacking:
            warnings.warn(
                f"CSV {p}: ignoring joint(s) that robot {robot.name!r} lacks: {', '.join(lacking)}",
                stacklevel=2,
            )
            joints = [j for j in joints if j not in lacking]
        missing = [j for j in robot.joint_names if j not in joints]
        if missing:
            raise ContactResidualsError(
                f"CSV {p}: {len(missing)} joint(s) of robot {robot.name!r} missing: "
                f"{', '.join(missing)}"
            )
    if len(imu) > 1:
        raise ContactResidualsError(f"CSV {p}: columns for several IMU frames: {', '.join(imu)}")

    known = {f"{pre}/{j}" for pre in ("q", "dq", "tau") for j in joints} | {"time"}
    known |= {f"ft/{f}/{w}_{c}" for f in ft for w in ("force", "moment") for c in _XYZ}
    imu_keys = ("angular_velocity", "linear_acceleration")
    known |= {f"imu/{f}/{w}_{c}" for f in imu for w in imu_keys for c in _XYZ}
    known |= {f"base/{n}_{c}" for n, comps in _BASE.values() for c in comps}
    skipped = {f"{pre}/{j}" for pre in ("q", "dq", "tau") for j in _lacking(joints, names)}
    for c in names:
        if c not in known and c not in skipped:
            raise ContactResidualsError(f"CSV {p}: unknown column {c!r}")

    def cols(wanted: list[str]) -> NDArray[np.float64]:
        for w in wanted:
            if w not in index:
                raise ContactResidualsError(f"CSV {p}: missing column {w!r}")
        return table[:, [index[w] for w in wanted]]

    data: dict[str, Any] = {"time": time, "joint_names": np.array(joints, dtype=str)}
    if not joints:
        data["joint_names"] = np.zeros(0, dtype="<U1")
    data["q"] = cols([f"q/{j}" for j in joints])
    data["dq"] = cols([f"dq/{j}" for j in joints])
    if torques or any(f"tau/{j}" in index for j in joints):
        data["tau_motor"] = cols([f"tau/{j}" for j in joints])
    T = time.shape[0]
    data["ft_frames"] = np.array(ft, dtype=str) if ft else np.zeros(0, dtype="<U1")
    data["ft_force"] = cols([f"ft/{f}/force_{c}" for f in ft for c in _XYZ]).reshape(T, -1, 3)
    data["ft_moment"] = cols([f"ft/{f}/moment_{c}" for f in ft for c in _XYZ]).reshape(T, -1, 3)
    for key, (name, comps) in _BASE.items():
        wanted = [f"base/{name}_{c}" for c in comps]
        if any(w in index for w in wanted):
            data[key] = cols(wanted)
    if imu:
        frame = imu[0]
        data["imu_frame"] = np.array(frame)
        for key in ("angular_velocity", "linear_acceleration"):
            data[f"imu_{key}"] = cols([f"imu/{frame}/{key}_{c}" for c in _XYZ])
        if robot is not None and frame not in robot.frames:
            raise ContactResidualsError(
                f"CSV {p}: IMU frame {frame!r} is not a frame of robot {robot.name!r}"
            )
    if meta is not None:
        data["metadata"] = json.dumps(meta)
    try:
        return log_from_dict(data, robot, torques)
    except ContactResidualsError as exc:
        raise ContactResidualsError(f"CSV {p}: {exc}") from None


def _lacking(joints: list[str], names: list[str]) -> list[str]:
    """Joint names of q/dq/tau columns not in ``joints`` (ignored extra joints)."""
    out = []
    for c in names:
        parts = c.split("/")
        if parts[0] in ("q", "dq", "tau") and len(parts) == 2 and parts[1] not in joints:
            out.append(parts[1])
    return out
