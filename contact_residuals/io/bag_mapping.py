"""The mapping file of a ROS bag (DESIGN.md "Files"): which topic is which sensor, the
URDF frames of the F/T sensors and the IMU, header or receive time, gap limits.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.clock import CLOCK_MODES

if TYPE_CHECKING:
    pass

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

Array = NDArray[np.float64]

__all__ = [
    "BagMapping",
    "read_mapping",
    "parse_mapping",
    "is_bag",
    "JOINT_STATE",
    "IMU",
    "ODOMETRY",
    "WRENCH",
    "DEFAULT_MAX_GAP",
]

JOINT_STATE = "sensor_msgs/msg/JointState"
IMU = "sensor_msgs/msg/Imu"
ODOMETRY = "nav_msgs/msg/Odometry"
WRENCH = "geometry_msgs/msg/WrenchStamped"
#: Default longest hole (s) bridged by interpolation, and longest joint-state interval.
DEFAULT_MAX_GAP = 0.05
#: Joint-state samples per chunk of :func:`iter_bag` (10 s at 1 kHz).
DEFAULT_CHUNK = 10_000


def is_bag(path: str | Path) -> bool:
    """True for an ``.mcap`` / ``.db3`` / ``.bag`` file or a rosbag2 directory."""
    p = Path(path)
    return p.suffix in (".mcap", ".db3", ".bag") or (p.is_dir() and (p / "metadata.yaml").exists())


# ---------------------------------------------------------------------------- mapping file
@dataclass(frozen=True)
class BagMapping:
    """Which topic holds which signal (the TOML mapping file of DESIGN.md).

    Attributes:
        joint_states: sensor_msgs/JointState topic (position, velocity, effort = motor torque).
        ft: (topic, URDF frame or None for header.frame_id) of each geometry_msgs/WrenchStamped.
        imu: optional sensor_msgs/Imu topic; imu_frame its URDF frame (None: header.frame_id).
        odometry: optional nav_msgs/Odometry topic: base pose in world, twist in the base frame.
        stamp: "header" (message stamps) or "receive" (the bag's log time).
        max_gap: longest hole (s) bridged by interpolation and longest joint-state interval.
        on_gap: "error" or "split".
        clock: the joint states' sampling instants: "auto" (the stamps, unless they scatter
            around a fixed rate: then a regular clock fitted to them, see
            :mod:`~contact_residuals.io.clock`), "regular" or "stamps".
        extra_joints: "ignore" (with a warning) or "error" for joints the robot lacks.
    """

    joint_states: str
    ft: tuple[tuple[str, str | None], ...] = ()
    imu: str | None = None
    imu_frame: str | None = None
    odometry: str | None = None
    stamp: str = "header"
    max_gap: float = DEFAULT_MAX_GAP
    on_gap: str = "error"
    extra_joints: str = "ignore"
    clock: str = "auto"

    def topics(self) -> dict[str, str]:
        """Topic → expected message type."""
        out = {self.joint_states: JOINT_STATE}
        if self.imu:
            out[self.imu] = IMU
        if self.odometry:
            out[self.odometry] = ODOMETRY
        for topic, _ in self.ft:
            out[topic] = WRENCH
        return out


def _keys(table: Mapping[str, Any], allowed: set[str], where: str) -> None:
    for key in table:
        if key not in allowed:
            raise ContactResidualsError(
                f"{where}: unknown key {key!r} (allowed: {', '.join(sorted(allowed))})"
            )


def _str(table: Mapping[str, Any], key: str, where: str) -> str | None:
    value = table.get(key)
    if value is None:
        return None
    if not isinstance(value, str) or not value:
        raise ContactResidualsError(f"{where}.{key} must be a non-empty string, got {value!r}")
    return value


def parse_mapping(data: Mapping[str, Any], source: str = "mapping") -> BagMapping:
    """Validate a mapping given as a dict (the parsed TOML).

    Raises:
        ContactResidualsError: unknown keys, missing joint-state topic, bad values.
    """
    _keys(data, {"topics", "imu", "ft", "time", "joints"}, source)
    topics = data.get("topics", {})
    if not isinstance(topics, Mapping):
        raise ContactResidualsError(f"{source}: [topics] must be a table")
    _keys(topics, {"joint_states", "imu", "odometry"}, f"{source} [topics]")
    joint = _str(topics, "joint_states", f"{source} topics")
    if joint is None:
        raise ContactResidualsError(f"{source}: [topics] joint_states is required")
    imu_t = data.get("imu", {})
    if not isinstance(imu_t, Mapping):
        raise ContactResidualsError(f"{source}: [imu] must be a table")
    _keys(imu_t, {"frame"}, f"{source} [imu]")
    ft_list = data.get("ft", [])
    if not isinstance(ft_list, list):
        raise ContactResidualsError(f"{source}: ft must be an array of tables ([[ft]])")
    ft: list[tuple[str, str | None]] = []
    for i, t in enumerate(ft_list):
        if not isinstance(t, Mapping):
            raise ContactResidualsError(f"{source}: ft[{i}] must be a table")
        _keys(t, {"topic", "frame"}, f"{source} ft[{i}]")
        topic = _str(t, "topic", f"{source} ft[{i}]")
        if topic is None:
            raise ContactResidualsError(f"{source}: ft[{i}] needs a topic")
        ft.append((topic, _str(t, "frame", f"{source} ft[{i}]")))
    time_t = data.get("time", {})
    if not isinstance(time_t, Mapping):
        raise ContactResidualsError(f"{source}: [time] must be a table")
    _keys(time_t, {"stamp", "max_gap", "on_gap", "clock"}, f"{source} [time]")
    stamp = time_t.get("stamp", "header")
    if stamp not in ("header", "receive"):
        raise ContactResidualsError(
            f"{source}: time.stamp must be 'header' or 'receive', got {stamp!r}"
        )
    max_gap = time_t.get("max_gap", DEFAULT_MAX_GAP)
    if (
        isinstance(max_gap, bool)
        or not isinstance(max_gap, (int, float))
        or not math.isfinite(max_gap)
        or max_gap <= 0
    ):
        raise ContactResidualsError(f"{source}: time.max_gap must be > 0 s, got {max_gap!r}")
    on_gap = time_t.get("on_gap", "error")
    if on_gap not in ("error", "split"):
        raise ContactResidualsError(
            f"{source}: time.on_gap must be 'error' or 'split', got {on_gap!r}"
        )
    clock = time_t.get("clock", "auto")
    if clock not in CLOCK_MODES:
        raise ContactResidualsError(
            f"{source}: time.clock must be one of {', '.join(CLOCK_MODES)}, got {clock!r}"
        )
    joints_t = data.get("joints", {})
    if not isinstance(joints_t, Mapping):
        raise ContactResidualsError(f"{source}: [joints] must be a table")
    _keys(joints_t, {"extra"}, f"{source} [joints]")
    extra = joints_t.get("extra", "ignore")
    if extra not in ("ignore", "error"):
        raise ContactResidualsError(
            f"{source}: joints.extra must be 'ignore' or 'error', got {extra!r}"
        )
    m = BagMapping(
        joint_states=joint,
        ft=tuple(ft),
        imu=_str(topics, "imu", f"{source} topics"),
        imu_frame=_str(imu_t, "frame", f"{source} imu"),
        odometry=_str(topics, "odometry", f"{source} topics"),
        stamp=str(stamp),
        max_gap=float(max_gap),
        on_gap=str(on_gap),
        extra_joints=str(extra),
        clock=str(clock),
    )
    all_topics = [m.joint_states, *(t for t, _ in m.ft)]
    all_topics += [t for t in (m.imu, m.odometry) if t]
    for t in all_topics:
        if all_topics.count(t) > 1:
            raise ContactResidualsError(f"{source}: topic {t!r} is mapped twice")
    return m


def read_mapping_toml(path: str | Path) -> dict[str, Any]:
    """The tables of a mapping file (a bag's topics or a CSV's columns), unvalidated.

    Raises:
        ContactResidualsError: missing file, unreadable file or TOML syntax error.
    """
    p = Path(path)
    if not p.is_file():
        raise ContactResidualsError(f"mapping file not found: {p}")
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ContactResidualsError(f"mapping {p}: invalid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ContactResidualsError(f"mapping {p}: cannot read: {exc}") from None


def read_mapping(path: str | Path) -> BagMapping:
    """Read and validate a TOML mapping file.

    Raises:
        ContactResidualsError: missing file, TOML syntax error or invalid content.
    """
    return parse_mapping(read_mapping_toml(path), f"mapping {Path(path).name}")
