"""ROS 1 / ROS 2 bags (MCAP, sqlite3) as robot logs, through a mapping file (DESIGN.md "Files").

A bag holds one topic per sensor, each at its own rate and with its own jitter. This module
reads it with ``rosbags`` (no ROS install), resamples every topic onto the joint-state clock
and produces :class:`~contact_residuals.io.RobotLog` objects, in memory (:func:`read_bag`) or
as consecutive chunks of bounded size (:func:`iter_bag`), which give the same samples.

Resampling of a topic with stamps s_i at a joint-state time t, s_i <= t < s_{i+1}:

- linear interpolation between the two messages (slerp for the odometry quaternion) when
  s_{i+1} - s_i <= ``max_gap``;
- otherwise, and before the first / after the last message, the nearest message is held for at
  most one period of the topic (its median stamp interval);
- a longer hole, or joint states more than ``max_gap`` apart, is a gap: a one-line error
  (``on_gap = "error"``, the default) or the log is split there (``on_gap = "split"``: the
  uncovered joint samples are dropped and the next samples start a new segment);
- joint states before every topic has started, or after one has ended, are dropped with a
  warning (a hole inside the log is a gap, its ends are not).

Time is relative to the first joint-state stamp (``metadata.time_origin_ns`` keeps it), so
float64 keeps sub-nanosecond resolution for hours. Joints are matched by name: joints the robot
lacks are ignored with a warning (``[joints] extra = "error"`` refuses them), joints of the robot
missing from the messages are an error naming them. Every problem of a message (NaN, stamps going
backwards or repeated, wrong type, a truncated file) is a one-line
:class:`~contact_residuals.errors.ContactResidualsError` naming the topic and the time.

Speed: rosbags decodes the first message of each connection (and every message whose strings
or sizes differ from it): names and frames are checked there. The float fields of the
following messages with the same byte layout are read at the offsets that rosbags' own
serializer gives for a probe message, a layout being used only after it reproduced rosbags'
decoding of its first message exactly (a JointState of 34 joints: ~60 µs → ~10 µs a message).
"""

from __future__ import annotations

import copy
import json
import math
import struct
import sys
import warnings
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .errors import ContactResidualsError
from .io import LOG_KEYS, RobotLog, log_from_dict

if TYPE_CHECKING:
    from .model import RobotModel

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "BagMapping",
    "read_mapping",
    "parse_mapping",
    "read_bag",
    "read_bag_segments",
    "iter_bag",
    "bag_message_count",
    "is_bag",
    "JOINT_STATE",
    "IMU",
    "ODOMETRY",
    "WRENCH",
    "DEFAULT_MAX_GAP",
]

Array = NDArray[np.float64]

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
    _keys(time_t, {"stamp", "max_gap", "on_gap"}, f"{source} [time]")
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
    )
    all_topics = [m.joint_states, *(t for t, _ in m.ft)]
    all_topics += [t for t in (m.imu, m.odometry) if t]
    for t in all_topics:
        if all_topics.count(t) > 1:
            raise ContactResidualsError(f"{source}: topic {t!r} is mapped twice")
    return m


def read_mapping(path: str | Path) -> BagMapping:
    """Read and validate a TOML mapping file.

    Raises:
        ContactResidualsError: missing file, TOML syntax error or invalid content.
    """
    p = Path(path)
    if not p.is_file():
        raise ContactResidualsError(f"mapping file not found: {p}")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ContactResidualsError(f"mapping {p}: invalid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ContactResidualsError(f"mapping {p}: cannot read: {exc}") from None
    return parse_mapping(data, f"mapping {p.name}")


# ---------------------------------------------------------------------------- topic decoding
class _Topic:
    """Decoded messages of one topic: int64 stamps (ns) and float rows in robot order.

    Rows arrive as tuples of message values plus a column map (``cols``) that puts them into
    robot order; they are turned into arrays (and checked for NaN) a block at a time.
    """

    def __init__(self, topic: str, width: int, msgtype: str, n: int) -> None:
        self.topic = topic
        self.width = width
        self.msgtype = msgtype
        self.n = n
        self.stamps: list[int] = []
        self.pending: list[Any] = []
        self.cols: NDArray[np.intp] | None = None
        self.blocks: list[Array] = []
        self.last = -(2**62)
        self.count = 0
        self.period_ns = 0
        self.t0: int | None = None

    def push(self, stamp: int, values: Any, cols: NDArray[np.intp], t0: int | None) -> None:
        if stamp <= self.last:
            how = "repeats" if stamp == self.last else "goes backwards"
            raise ContactResidualsError(
                f"topic {self.topic}: stamp {_fmt_time(stamp, t0)} {how} "
                f"(previous message at {_fmt_time(self.last, t0)})"
            )
        if cols is not self.cols:
            self._flush()
            self.cols = cols
        self.last = stamp
        self.count += 1
        self.stamps.append(stamp)
        self.pending.append(values)
        self.t0 = t0

    def _flush(self) -> None:
        if not self.pending:
            return
        assert self.cols is not None
        v = np.array(self.pending, dtype=np.float64)[:, self.cols]
        self.pending = []
        bad = ~np.isfinite(v)
        if bad.any():
            r, c = (int(x) for x in np.argwhere(bad)[0])
            k = len(self.stamps) - v.shape[0] + r
            what = "NaN" if np.isnan(v[r, c]) else "Inf"
            raise ContactResidualsError(
                f"topic {self.topic}: {what} in {_nan_field(self.msgtype, c, self.n)} at "
                f"{_fmt_time(self.stamps[k], self.t0)}"
            )
        if self.msgtype == ODOMETRY:
            off = np.abs(np.linalg.norm(v[:, 3:7], axis=1) - 1.0) > 1e-3
            if off.any():
                r = int(np.argmax(off))
                k = len(self.stamps) - v.shape[0] + r
                raise ContactResidualsError(
                    f"topic {self.topic}: pose.orientation at {_fmt_time(self.stamps[k], self.t0)}"
                    f" has norm {np.linalg.norm(v[r, 3:7]):.6g}, expected a unit quaternion"
                )
        self.blocks.append(v)

    def arrays(self) -> tuple[NDArray[np.int64], Array]:
        self._flush()
        if len(self.blocks) != 1:
            v = np.concatenate(self.blocks) if self.blocks else np.zeros((0, self.width))
            self.blocks = [v]
        s = np.array(self.stamps, dtype=np.int64)
        if s.shape[0] >= 3 and self.period_ns == 0:
            self.period_ns = int(np.median(np.diff(s)))
        return s, self.blocks[0]

    def drop_before(self, keep_from: int) -> None:
        """Forget messages before index ``keep_from`` (after :meth:`arrays`)."""
        if keep_from > 0:
            del self.stamps[:keep_from]
            self.blocks = [self.blocks[0][keep_from:]]


class _Layout:
    """Byte layout of one kind of message, learned from rosbags and verified on a message.

    rosbags decodes the first message of each layout (names, frame ids, string lengths);
    the float fields of the following messages with the same strings and length are read at
    the byte offsets found by serializing a probe with rosbags (``struct``). The layout is
    used only if it reproduces rosbags' decoding of that first message exactly.
    """

    def __init__(
        self,
        raw: bytes,
        key_end: int,
        fmt: str,
        gaps: tuple[tuple[int, int], ...],
        position_of: NDArray[np.intp],
    ) -> None:
        self.position_of = position_of
        self.length = len(raw)
        self.key_end = key_end
        self.key = bytes(raw[12:key_end])
        self.gaps = gaps
        self.gap_bytes = tuple(bytes(raw[a:b]) for a, b in gaps)
        self.struct = struct.Struct(fmt)

    def match(self, raw: bytes) -> bool:
        if len(raw) != self.length or raw[12 : self.key_end] != self.key:
            return False
        return all(raw[a:b] == g for (a, b), g in zip(self.gaps, self.gap_bytes, strict=True))


def _attr(obj: Any, path: str) -> Any:
    for part in path.split("."):
        obj = getattr(obj, part)
    return obj


def _set_attr(obj: Any, path: str, value: Any) -> None:
    *head, last = path.split(".")
    for part in head:
        obj = getattr(obj, part)
    setattr(obj, last, value)


#: Float fields read for each message type, in row order.
_SCALARS = {
    IMU: [f"{f}.{c}" for f in ("angular_velocity", "linear_acceleration") for c in "xyz"],
    ODOMETRY: [f"pose.pose.position.{c}" for c in "xyz"]
    + [f"pose.pose.orientation.{c}" for c in "xyzw"]
    + [f"twist.twist.{f}.{c}" for f in ("angular", "linear") for c in "xyz"],
    WRENCH: [f"wrench.{f}.{c}" for f in ("force", "torque") for c in "xyz"],
}


def _learn_layout(ts: Any, msg: Any, raw: bytes, msgtype: str) -> _Layout | None:
    """A verified :class:`_Layout` for messages like ``msg`` (``raw``), or None."""
    if len(raw) < 16 or raw[1] != 1:  # little-endian CDR only
        return None
    probe = copy.deepcopy(msg)
    sentinel = 1.2345678901234567e7
    if msgtype == JOINT_STATE:
        m = len(msg.name)
        seqs = ("position", "velocity", "effort")
        for i, f in enumerate(seqs):
            setattr(probe, f, sentinel + i * m + np.arange(m, dtype=np.float64))
        paths: list[str] = []
    else:
        paths = _SCALARS[msgtype]
        for i, f in enumerate(paths):
            _set_attr(probe, f, sentinel + i)
        m = len(paths)
    pb = bytes(ts.serialize_cdr(probe, msgtype))
    if len(pb) != len(raw):
        return None
    offsets = []
    total = 3 * m if msgtype == JOINT_STATE else m
    for i in range(total):
        k = pb.find(struct.pack("<d", sentinel + i))
        if k < 0 or pb.find(struct.pack("<d", sentinel + i), k + 1) >= 0:
            return None
        offsets.append(k)
    order = np.argsort(offsets, kind="stable")
    position_of = np.empty(total, dtype=np.intp)
    position_of[order] = np.arange(total)  # value i is field position_of[i] of the struct
    offsets_sorted = [offsets[i] for i in order]
    fmt, pos = "<4xiI", 12
    for k in offsets_sorted:
        if k < pos:
            return None
        fmt += f"{k - pos}xd" if k > pos else "d"
        pos = k + 8
    if msgtype == JOINT_STATE:
        if offsets != offsets_sorted:
            return None
        key_end = offsets[0] if m else len(raw)
        gaps = tuple((offsets[j * m - 1] + 8, offsets[j * m]) for j in (1, 2)) if m else ()
    else:
        key_end = 16 + len(msg.header.frame_id.encode()) + 1
        if msgtype == ODOMETRY:
            d = key_end - 4
            d += -d % 4
            key_end = d + 4 + 4 + len(msg.child_frame_id.encode()) + 1
        gaps = ()
    if key_end > offsets_sorted[0]:
        return None
    layout = _Layout(raw, key_end, fmt, gaps, position_of)
    values = layout.struct.unpack_from(raw)[2:]
    if msgtype == JOINT_STATE:
        expect = np.concatenate([np.asarray(getattr(msg, f), dtype=np.float64) for f in seqs])
    else:
        expect = np.array([float(_attr(msg, f)) for f in paths])
    got = np.array(values, dtype=np.float64)[position_of]
    if got.shape != expect.shape or not np.array_equal(got, expect, equal_nan=True):
        return None
    st = msg.header.stamp
    if layout.struct.unpack_from(raw)[:2] != (st.sec, st.nanosec):
        return None
    return layout


def _fmt_time(stamp: int, t0: int | None) -> str:
    if t0 is None:
        return f"{stamp * 1e-9:.9f} s"
    return f"t = {(stamp - t0) * 1e-9:.6f} s ({stamp * 1e-9:.9f} s)"


def _stamp(msg: Any, receive: int, mode: str) -> int:
    if mode == "receive":
        return int(receive)
    st = msg.header.stamp
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


class _Decoder:
    """Message → (stamp, row) for each mapped topic, with the checks of a message."""

    def __init__(self, robot: RobotModel, mapping: BagMapping) -> None:
        self.robot = robot
        self.mapping = mapping
        self.n = robot.n
        self._names: list[str] | None = None
        self._perm: NDArray[np.intp] | None = None
        self.warned: set[str] = set()
        self.frames: dict[str, str] = {}
        self._cols: NDArray[np.intp] = np.zeros(0, dtype=np.intp)
        self._cols_key: tuple[int, int] = (-1, -1)

    def joint_perm(self, names: list[str], topic: str, when: str) -> NDArray[np.intp]:
        if self._names is not None and names == self._names:
            assert self._perm is not None
            return self._perm
        index: dict[str, int] = {}
        for i, s in enumerate(names):
            if s in index:
                raise ContactResidualsError(f"topic {topic}: joint {s!r} listed twice at {when}")
            index[s] = i
        missing = [s for s in self.robot.joint_names if s not in index]
        if missing:
            raise ContactResidualsError(
                f"topic {topic}: {len(missing)} joint(s) of robot {self.robot.name!r} missing "
                f"at {when}: {', '.join(missing)}"
            )
        robot_set = set(self.robot.joint_names)
        extra = [s for s in names if s not in robot_set]
        if extra:
            if self.mapping.extra_joints == "error":
                raise ContactResidualsError(
                    f"topic {topic}: joint(s) that robot {self.robot.name!r} lacks at {when}: "
                    f"{', '.join(extra)}"
                )
            new = sorted(set(extra) - self.warned)
            if new:
                self.warned.update(new)
                warnings.warn(
                    f"topic {topic}: ignoring joint(s) that robot {self.robot.name!r} lacks: "
                    f"{', '.join(new)}",
                    stacklevel=2,
                )
        self._names = list(names)
        self._perm = np.array([index[s] for s in self.robot.joint_names], dtype=np.intp)
        return self._perm

    def frame(self, topic: str, given: str | None, header_frame: str, what: str, when: str) -> str:
        name = self.frames.get(topic)
        if name is not None and given is None and header_frame != name:
            raise ContactResidualsError(
                f"topic {topic}: header.frame_id changes from {name!r} to {header_frame!r} at "
                f"{when} (give the {what} frame in the mapping if it is a renaming)"
            )
        if name is None:
            name = given or header_frame
            if not name:
                raise ContactResidualsError(
                    f"topic {topic}: no {what} frame in the mapping and an empty header.frame_id"
                )
            if name not in self.robot.frames:
                raise ContactResidualsError(
                    f"topic {topic}: {what} frame {name!r} is not a frame of robot "
                    f"{self.robot.name!r}"
                )
            self.frames[topic] = name
        return name

    def joint(self, msg: Any, topic: str, when: str) -> tuple[Array, NDArray[np.intp]]:
        """Values (position, velocity, effort in message order) and their robot-order map."""
        names = list(msg.name)
        perm = self.joint_perm(names, topic, when)
        m = len(names)
        parts = []
        for field_name in ("position", "velocity", "effort"):
            a = np.asarray(getattr(msg, field_name), dtype=np.float64)
            if a.shape[0] != m:
                raise ContactResidualsError(
                    f"topic {topic}: {field_name} has {a.shape[0]} values for {m} joint names "
                    f"at {when}"
                )
            parts.append(a)
        if self._cols_key != (m, id(perm)):
            self._cols = np.concatenate([perm, perm + m, perm + 2 * m])
            self._cols_key = (m, id(perm))
        return np.concatenate(parts), self._cols

    def imu(self, msg: Any, topic: str, when: str) -> Array:
        self.frame(topic, self.mapping.imu_frame, msg.header.frame_id, "IMU", when)
        w, a = msg.angular_velocity, msg.linear_acceleration
        return np.array([w.x, w.y, w.z, a.x, a.y, a.z])

    def odometry(self, msg: Any, topic: str, when: str) -> Array:
        child = msg.child_frame_id
        if child and child != self.robot.root_link:
            raise ContactResidualsError(
                f"topic {topic}: child_frame_id {child!r} at {when} is not the base link "
                f"{self.robot.root_link!r} of robot {self.robot.name!r} (the twist must be in F0)"
            )
        p, o = msg.pose.pose.position, msg.pose.pose.orientation
        w, v = msg.twist.twist.angular, msg.twist.twist.linear
        row = np.array([p.x, p.y, p.z, o.x, o.y, o.z, o.w, w.x, w.y, w.z, v.x, v.y, v.z])
        norm = math.sqrt(float(row[3:7] @ row[3:7]))
        if math.isfinite(norm) and abs(norm - 1.0) > 1e-3:
            raise ContactResidualsError(
                f"topic {topic}: orientation at {when} has norm {norm:.6g}, expected a unit "
                "quaternion"
            )
        return row

    def wrench(self, msg: Any, topic: str, given: str | None, when: str) -> Array:
        self.frame(topic, given, msg.header.frame_id, "F/T", when)
        f, m = msg.wrench.force, msg.wrench.torque
        return np.array([f.x, f.y, f.z, m.x, m.y, m.z])


_FIELDS = {
    JOINT_STATE: ("position", "velocity", "effort"),
    IMU: ("angular_velocity",) * 3 + ("linear_acceleration",) * 3,
    ODOMETRY: ("pose.position",) * 3
    + ("pose.orientation",) * 4
    + ("twist.angular",) * 3
    + ("twist.linear",) * 3,
    WRENCH: ("wrench.force",) * 3 + ("wrench.torque",) * 3,
}


def _nan_field(msgtype: str, col: int, n: int) -> str:
    if msgtype == JOINT_STATE:
        return _FIELDS[JOINT_STATE][col // n]
    return _FIELDS[msgtype][col]


# ---------------------------------------------------------------------------- resampling
def _slerp(q0: Array, q1: Array, w: Array) -> Array:
    """Row-wise slerp between unit quaternions (x, y, z, w), shortest arc; (N, 4)."""
    dot = np.einsum("ij,ij->i", q0, q1)
    q1 = np.where(dot[:, None] < 0.0, -q1, q1)
    dot = np.abs(dot).clip(-1.0, 1.0)
    theta = np.arccos(dot)
    small = theta < 1e-6
    s = np.sin(theta)
    s_safe = np.where(small, 1.0, s)
    a = np.where(small, 1.0 - w, np.sin((1.0 - w) * theta) / s_safe)
    b = np.where(small, w, np.sin(w * theta) / s_safe)
    out = a[:, None] * q0 + b[:, None] * q1
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    return out


def _resample(
    t: NDArray[np.int64],
    s: NDArray[np.int64],
    v: Array,
    max_gap_ns: int,
    hold_ns: int,
    quat: slice | None = None,
) -> tuple[Array, NDArray[np.bool_]]:
    """Values of a topic (stamps ``s``, rows ``v``) at times ``t``, and which are covered.

    Linear interpolation (slerp on the ``quat`` columns) between bracketing messages at most
    ``max_gap_ns`` apart; otherwise the nearest message held for at most ``hold_ns``.
    """
    N = t.shape[0]
    out = np.zeros((N, v.shape[1]))
    ok = np.zeros(N, dtype=bool)
    if s.shape[0] == 0 or N == 0:
        return out, ok
    i = np.searchsorted(s, t, side="right") - 1
    inner = (i >= 0) & (i < s.shape[0] - 1)
    ii = np.where(inner, i, 0)
    span = s[np.minimum(ii + 1, s.shape[0] - 1)] - s[ii]
    interp = inner & (span <= max_gap_ns) & (span > 0)
    if interp.any():
        a, b = ii[interp], ii[interp] + 1
        w = (t[interp] - s[a]).astype(np.float64) / (s[b] - s[a]).astype(np.float64)
        out[interp] = v[a] + w[:, None] * (v[b] - v[a])
        if quat is not None:
            out[np.flatnonzero(interp)[:, None], np.arange(v.shape[1])[quat]] = _slerp(
                v[a][:, quat], v[b][:, quat], w
            )
        ok[interp] = True
    rest = ~interp
    if rest.any():
        tr = t[rest]
        ir = i[rest]
        before = np.clip(ir, 0, s.shape[0] - 1)
        after = np.clip(ir + 1, 0, s.shape[0] - 1)
        d_before = np.where(ir >= 0, tr - s[before], np.iinfo(np.int64).max)
        d_after = np.where(ir + 1 < s.shape[0], s[after] - tr, np.iinfo(np.int64).max)
        use_after = d_after < d_before
        near = np.where(use_after, after, before)
        dist = np.minimum(d_before, d_after)
        held = dist <= hold_ns
        idx = np.flatnonzero(rest)
        out[idx[held]] = v[near[held]]
        ok[idx[held]] = True
    return out, ok


# ---------------------------------------------------------------------------- reading
def _open_reader(path: Path) -> Any:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    if not path.exists():
        raise ContactResidualsError(f"bag not found: {path}")
    if path.is_file() and path.suffix not in (".mcap", ".db3", ".bag"):
        raise ContactResidualsError(
            f"bag {path}: expected an .mcap, .db3 or .bag file or a rosbag2 directory"
        )
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as exc:
        raise ContactResidualsError(
            f"bag {path} cannot be opened (truncated or corrupt?): {_line(exc)}"
        ) from None
    return reader


def _line(exc: BaseException) -> str:
    s = " ".join(str(exc).split())
    return s or type(exc).__name__


def _connections(reader: Any, path: Path, mapping: BagMapping) -> dict[str, list[Any]]:
    """Topic → connections, checking that every mapped topic exists with the right type."""
    by_topic: dict[str, list[Any]] = {}
    for c in reader.connections:
        by_topic.setdefault(c.topic, []).append(c)
    out: dict[str, list[Any]] = {}
    for topic, msgtype in mapping.topics().items():
        conns = by_topic.get(topic)
        if not conns:
            have = ", ".join(sorted(by_topic)) or "none"
            raise ContactResidualsError(
                f"bag {path}: topic {topic} is missing (topics in the bag: {have})"
            )
        for c in conns:
            if c.msgtype != msgtype:
                raise ContactResidualsError(
                    f"bag {path}: topic {topic} has type {c.msgtype}, expected {msgtype}"
                )
        out[topic] = conns
    return out


def bag_message_count(path: str | Path, mapping: BagMapping) -> int:
    """Number of messages of the mapped topics (from the bag's index)."""
    p = Path(path)
    reader = _open_reader(p)
    try:
        conns = _connections(reader, p, mapping)
        return sum(int(c.msgcount) for cs in conns.values() for c in cs)
    finally:
        reader.close()


@dataclass
class _State:
    t0: int | None = None
    emitted_last: int | None = None  # stamp of the last resolved joint sample
    segment: int = 0
    pending_break: bool = False  # the last resolved sample was dropped (split mode)
    any_emitted: bool = False
    started: bool = False  # a sample was covered by every topic (no more leading trim)


def iter_bag(
    path: str | Path,
    robot: RobotModel,
    mapping: BagMapping,
    chunk: int = DEFAULT_CHUNK,
    progress: Callable[[int], object] | None = None,
) -> Iterator[tuple[int, RobotLog]]:
    """Read a bag as consecutive chunks of resampled samples, in bounded memory.

    Args:
        path: an ``.mcap`` / ``.db3`` file or a rosbag2 directory (or a ROS 1 ``.bag``).
        robot: the robot (joint order, frame names, base link).
        mapping: the topic mapping.
        chunk: joint-state samples per chunk (memory grows with it, not with the bag).
        progress: called with the number of messages read since the last call.

    Yields:
        (segment index, chunk): chunks of one segment are consecutive pieces of one log;
        ``on_gap = "split"`` starts a new segment after each gap. Chunks are not validated
        again (every message was); each has at least one sample. Time is relative to the first
        joint-state stamp, kept as ``metadata`` JSON ``time_origin_ns`` in ``chunk.extra``.

    Raises:
        ContactResidualsError: see the module docstring.
    """
    p = Path(path)
    if mapping.odometry is None and "base_quaternion" in LOG_KEYS:
        raise ContactResidualsError(
            "the mapping has no [topics] odometry: the base state (nav_msgs/Odometry) is "
            "required by this version (no base-state estimation from the IMU)"
        )
    for i, (_, frame) in enumerate(mapping.ft):
        if frame is not None and frame not in robot.frames:
            raise ContactResidualsError(
                f"mapping ft[{i}]: frame {frame!r} is not a frame of robot {robot.name!r}"
            )
    if mapping.imu_frame is not None and mapping.imu_frame not in robot.frames:
        raise ContactResidualsError(
            f"mapping imu.frame {mapping.imu_frame!r} is not a frame of robot {robot.name!r}"
        )
    reader = _open_reader(p)
    try:
        conns = _connections(reader, p, mapping)
        yield from _iterate(reader, p, robot, mapping, conns, chunk, progress)
    finally:
        reader.close()


def _iterate(
    reader: Any,
    path: Path,
    robot: RobotModel,
    mapping: BagMapping,
    conns: dict[str, list[Any]],
    chunk: int,
    progress: Callable[[int], object] | None,
) -> Iterator[tuple[int, RobotLog]]:
    dec = _Decoder(robot, mapping)
    n = robot.n
    js = _Topic(mapping.joint_states, 3 * n, JOINT_STATE, n)
    others: dict[str, _Topic] = {}
    if mapping.imu:
        others[mapping.imu] = _Topic(mapping.imu, 6, IMU, n)
    if mapping.odometry:
        others[mapping.odometry] = _Topic(mapping.odometry, 13, ODOMETRY, n)
    for topic, _ in mapping.ft:
        others[topic] = _Topic(topic, 6, WRENCH, n)
    st = _State()
    ts = reader.typestore
    all_conns = [c for cs in conns.values() for c in cs]
    receive_mode = mapping.stamp == "receive"
    ident = {w: np.arange(w, dtype=np.intp) for w in (6, 13)}
    layouts: dict[int, _Layout | None] = {}
    layouts_cols: dict[int, NDArray[np.intp]] = {}
    done = 0
    topic = ""
    receive = 0
    it = reader.messages(connections=all_conns)
    while True:
        try:
            conn, receive, raw = next(it)
        except StopIteration:
            break
        except Exception as exc:  # truncated file, bad chunk, sqlite error, ...
            where = f"after topic {topic} at {_fmt_time(receive, None)}" if topic else "at start"
            raise ContactResidualsError(
                f"bag {path} is truncated or corrupt {where}: {_line(exc)}"
            ) from None
        topic = conn.topic
        target = js if topic == mapping.joint_states else others[topic]
        done += 1
        layout = layouts.get(conn.id)
        if layout is not None and reader.is2 and layout.match(raw):
            # same strings and sizes as a verified message: read the floats directly
            values = layout.struct.unpack_from(raw)
            stamp = receive if receive_mode else values[0] * 1_000_000_000 + values[1]
            target.push(stamp, values[2:], layouts_cols[conn.id], st.t0)
        else:
            values_arr, cols, stamp, msg = _slow(
                reader, conn, raw, receive, receive_mode, st, dec, mapping, target, ident
            )
            target.push(stamp, values_arr, cols, st.t0)
            if reader.is2:
                new = _learn_layout(ts, msg, raw, conn.msgtype)
                layouts[conn.id] = new
                if new is not None:  # struct fields in byte order → the slow path's columns
                    layouts_cols[conn.id] = new.position_of[cols]
        if progress is not None and done >= 5000:
            progress(done)
            done = 0
        if target is js and len(js.stamps) >= chunk + 1:
            yield from _emit(st, js, others, dec, mapping, robot, final=False)
    if progress is not None and done:
        progress(done)
    if js.count == 0:
        raise ContactResidualsError(f"topic {mapping.joint_states}: no message in bag {path}")
    for t, topic_obj in others.items():
        if topic_obj.count == 0:
            raise ContactResidualsError(f"topic {t}: no message in bag {path}")
    yield from _emit(st, js, others, dec, mapping, robot, final=True)


def _slow(
    reader: Any,
    conn: Any,
    raw: bytes,
    receive: int,
    receive_mode: bool,
    st: _State,
    dec: _Decoder,
    mapping: BagMapping,
    target: _Topic,
    ident: dict[int, NDArray[np.intp]],
) -> tuple[Array, NDArray[np.intp], int, Any]:
    """Decode one message with rosbags and check its names and frames."""
    topic = conn.topic
    try:
        msg = reader.deserialize(raw, conn.msgtype)
    except Exception as exc:
        raise ContactResidualsError(
            f"topic {topic}: message at {_fmt_time(receive, None)} (log time) cannot be "
            f"decoded as {conn.msgtype}: {_line(exc)}"
        ) from None
    stamp = _stamp(msg, receive, "receive" if receive_mode else "header")
    if st.t0 is None and topic == mapping.joint_states:
        st.t0 = stamp
    when = _fmt_time(stamp, st.t0)
    msgtype = target.msgtype
    if msgtype == JOINT_STATE:
        values, cols = dec.joint(msg, topic, when)
        return values, cols, stamp, msg
    if msgtype == IMU:
        row = dec.imu(msg, topic, when)
    elif msgtype == ODOMETRY:
        row = dec.odometry(msg, topic, when)
    else:
        row = dec.wrench(msg, topic, dict(mapping.ft)[topic], when)
    return row, ident[row.shape[0]], stamp, msg


def _emit(
    st: _State,
    js: _Topic,
    others: dict[str, _Topic],
    dec: _Decoder,
    mapping: BagMapping,
    robot: RobotModel,
    final: bool,
) -> Iterator[tuple[int, RobotLog]]:
    """Resample the buffered joint samples that every topic already covers, yield them."""
    assert st.t0 is not None
    t_js, v_js = js.arrays()
    if t_js.shape[0] == 0:
        return
    max_gap_ns = int(round(mapping.max_gap * 1e9))
    limit = int(t_js[-1])
    if not final:
        # a sample is resolved once every topic has a message at or after it, or once it is
        # more than max_gap older than the newest joint state (then it is held or a gap)
        limit = int(t_js[-2])
        for topic_obj in others.values():
            limit = min(limit, max(int(topic_obj.last), int(t_js[-1]) - max_gap_ns - 1))
    N = int(np.searchsorted(t_js, limit, side="right"))
    if N == 0:
        return
    t, v = t_js[:N], v_js[:N]
    ok = np.ones(N, dtype=bool)
    cols: dict[str, Array] = {}
    covs: dict[str, NDArray[np.bool_]] = {}
    for topic, topic_obj in others.items():
        msgtype = topic_obj.msgtype
        s, vals = topic_obj.arrays()
        hold = min(topic_obj.period_ns or max_gap_ns, max_gap_ns)
        quat = slice(3, 7) if msgtype == ODOMETRY else None
        cols[topic], covs[topic] = _resample(t, s, vals, max_gap_ns, hold, quat)
        ok &= covs[topic]
    # joint states before every topic has started, or after one has ended, are trimmed
    lead = 0 if st.started else (int(np.argmax(ok)) if ok.any() else N)
    trail = N - int(np.argmax(ok[::-1])) if final and ok.any() else N
    if lead or trail < N:
        late = [tp for tp, c in covs.items() if not c[: max(lead, 1)].all()]
        early = [tp for tp, c in covs.items() if not c[trail:].all()]
        if lead:
            _warn_trim(st, lead, t, 0, late, "before")
        if trail < N:
            _warn_trim(st, N - trail, t, trail, early, "after")
    bad = ~ok
    bad[:lead] = False
    bad[trail:] = False  # only holes inside the log are gaps
    first_bad = [(int(np.argmax(bad & ~c)), tp) for tp, c in covs.items() if (bad & ~c).any()]
    prev = np.empty(N, dtype=np.int64)
    prev[1:] = t[:-1]
    prev[0] = st.emitted_last if st.emitted_last is not None else t[0]
    jgap = (t - prev) > max_gap_ns
    jgap[:lead] = False
    if mapping.on_gap == "error" and (first_bad or jgap.any()):
        cand = []
        if first_bad:
            k, topic = min(first_bad)
            cand.append(
                (
                    k,
                    f"topic {topic}: no message within {mapping.max_gap:g} s (max_gap) of the "
                    f"joint state at {_fmt_time(int(t[k]), st.t0)}",
                )
            )
        if jgap.any():
            k = int(np.flatnonzero(jgap)[0])
            cand.append(
                (
                    k,
                    f"topic {js.topic}: gap of {(t[k] - prev[k]) * 1e-9:.6f} s before "
                    f"{_fmt_time(int(t[k]), st.t0)} (max_gap = {mapping.max_gap:g} s)",
                )
            )
        raise ContactResidualsError(
            min(cand)[1] + '; [time] on_gap = "split" in the mapping splits the log there'
        )
    # a kept sample starts a new segment after a joint gap or a dropped sample
    prev_dropped = np.empty(N, dtype=bool)
    prev_dropped[1:] = bad[:-1]
    prev_dropped[0] = st.pending_break
    starts = jgap | prev_dropped
    st.emitted_last = int(t[-1])
    st.pending_break = bool(bad[-1])
    st.started = st.started or lead < N
    # forget consumed joint samples and the messages no longer needed for interpolation
    js.drop_before(N)
    for topic_obj in others.values():
        s, _vals = topic_obj.arrays()
        k_keep = int(np.searchsorted(s, int(t[-1]), side="right")) - 1
        topic_obj.drop_before(max(0, k_keep - 1))
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return
    cuts = [j for j in np.flatnonzero(starts[idx]).tolist() if j > 0 or st.any_emitted]
    bounds = sorted(set([0, *cuts, idx.size]))
    for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
        if lo in cuts:
            st.segment += 1
        sub = idx[lo:hi]
        yield st.segment, _chunk(st, robot, dec, mapping, t[sub], v[sub], cols, sub)
    st.any_emitted = True


def _warn_trim(
    st: _State, count: int, t: NDArray[np.int64], k0: int, topics: list[str], where: str
) -> None:
    span = (int(t[k0 + count - 1]) - int(t[k0])) * 1e-9
    warnings.warn(
        f"dropping {count} joint-state sample(s) ({span:.3f} s from "
        f"{_fmt_time(int(t[k0]), st.t0)}) {where} the messages of topic(s) {', '.join(topics)}",
        stacklevel=3,
    )


def _chunk(
    st: _State,
    robot: RobotModel,
    dec: _Decoder,
    mapping: BagMapping,
    t: NDArray[np.int64],
    v: Array,
    cols: dict[str, Array],
    sub: NDArray[np.intp],
) -> RobotLog:
    assert st.t0 is not None
    n = robot.n
    time = (t - st.t0).astype(np.float64) * 1e-9
    T = time.shape[0]
    k = len(mapping.ft)
    ftf = np.zeros((T, k, 3))
    ftm = np.zeros((T, k, 3))
    frames = []
    for i, (topic, _) in enumerate(mapping.ft):
        c = cols[topic][sub]
        ftf[:, i] = c[:, :3]
        ftm[:, i] = c[:, 3:]
        frames.append(dec.frames[topic])
    extra: dict[str, NDArray[Any]] = {
        "metadata": np.array(
            json.dumps(
                {
                    "source": "rosbag",
                    "time_origin_ns": int(st.t0),
                    "stamp": mapping.stamp,
                }
            )
        )
    }
    if mapping.imu:
        c = cols[mapping.imu][sub]
        extra["imu_frame"] = np.array(dec.frames[mapping.imu])
        extra["imu_angular_velocity"] = np.ascontiguousarray(c[:, :3])
        extra["imu_linear_acceleration"] = np.ascontiguousarray(c[:, 3:])
    if mapping.odometry:
        c = cols[mapping.odometry][sub]
        pos, quat, w0, v0 = c[:, :3], c[:, 3:7], c[:, 7:10], c[:, 10:13]
    else:  # pragma: no cover - needs a base-state estimator (DESIGN.md)
        pos = quat = w0 = v0 = np.zeros((T, 0))
    return RobotLog(
        time=time,
        joint_names=tuple(robot.joint_names),
        q=np.ascontiguousarray(v[:, :n]),
        dq=np.ascontiguousarray(v[:, n : 2 * n]),
        tau_motor=np.ascontiguousarray(v[:, 2 * n :]),
        base_quaternion=np.ascontiguousarray(quat),
        base_angular_velocity=np.ascontiguousarray(w0),
        base_linear_velocity=np.ascontiguousarray(v0),
        ft_frames=tuple(frames),
        ft_force=ftf,
        ft_moment=ftm,
        base_position=np.ascontiguousarray(pos),
        extra=extra,
    )


def _concat(chunks: list[RobotLog]) -> RobotLog:
    """Join consecutive chunks of one segment into one validated log."""
    first = chunks[0]
    d: dict[str, Any] = {}
    for key, value in first.to_dict().items():
        if key in ("joint_names", "ft_frames", "imu_frame", "metadata"):
            d[key] = value
        else:
            d[key] = np.concatenate([np.asarray(c.to_dict()[key]) for c in chunks], axis=0)
    return log_from_dict(d)


def read_bag_segments(
    path: str | Path,
    robot: RobotModel,
    mapping: BagMapping,
    progress: Callable[[int], object] | None = None,
) -> list[RobotLog]:
    """Read a whole bag in memory: one validated log per segment (see :func:`iter_bag`)."""
    segments: dict[int, list[RobotLog]] = {}
    for seg, c in iter_bag(path, robot, mapping, progress=progress):
        segments.setdefault(seg, []).append(c)
    out = []
    for seg in sorted(segments):
        pieces = segments[seg]
        if sum(len(c) for c in pieces) < 2:
            continue
        try:
            out.append(_concat(pieces))
        except ContactResidualsError as exc:
            raise ContactResidualsError(f"bag {path}: {_line(exc)}") from None
    if not out:
        raise ContactResidualsError(f"bag {path}: fewer than 2 usable joint-state samples")
    return out


def read_bag(
    path: str | Path,
    robot: RobotModel,
    mapping: BagMapping,
    progress: Callable[[int], object] | None = None,
) -> RobotLog:
    """Read a whole bag in memory as one validated log (a split bag is an error here).

    Raises:
        ContactResidualsError: as :func:`iter_bag`, or the bag splits into several segments.
    """
    segs = read_bag_segments(path, robot, mapping, progress)
    if len(segs) > 1:
        raise ContactResidualsError(
            f"bag {path} splits into {len(segs)} segments at gaps; read them with read_bag_segments"
        )
    return segs[0]
