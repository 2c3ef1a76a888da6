"""Decoding of the mapped topics' messages into sample rows, with rosbags.

Each connection's first message is deserialized by rosbags; when the byte positions of its
number fields (found with rosbags' own serializer) reproduce rosbags' values exactly, later
messages of the same layout are read at those positions (≈ 5-10 µs instead of ≈ 60 µs per
JointState); any message whose size or layout differs goes through rosbags again.
"""

from __future__ import annotations

import copy
import math
import struct
import warnings
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.bag_mapping import IMU, JOINT_STATE, ODOMETRY, WRENCH, BagMapping

if TYPE_CHECKING:
    from contact_residuals.dynamics.model import RobotModel

Array = NDArray[np.float64]


# ---------------------------------------------------------------------------- topic decoding
class TopicStream:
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
                f"topic {self.topic}: stamp {format_stamp(stamp, t0)} {how} "
                f"(previous message at {format_stamp(self.last, t0)})"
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
                f"{format_stamp(self.stamps[k], self.t0)}"
            )
        if self.msgtype == ODOMETRY:
            off = np.abs(np.linalg.norm(v[:, 3:7], axis=1) - 1.0) > 1e-3
            if off.any():
                r = int(np.argmax(off))
                k = len(self.stamps) - v.shape[0] + r
                raise ContactResidualsError(
                    f"topic {self.topic}: pose.orientation at "
                    f"{format_stamp(self.stamps[k], self.t0)}"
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


class FieldLayout:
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


def learn_layout(ts: Any, msg: Any, raw: bytes, msgtype: str) -> FieldLayout | None:
    """A verified :class:`FieldLayout` for messages like ``msg`` (``raw``), or None."""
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
    layout = FieldLayout(raw, key_end, fmt, gaps, position_of)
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


def format_stamp(stamp: int, t0: int | None) -> str:
    if t0 is None:
        return f"{stamp * 1e-9:.9f} s"
    return f"t = {(stamp - t0) * 1e-9:.6f} s ({stamp * 1e-9:.9f} s)"


def message_stamp(msg: Any, receive: int, mode: str) -> int:
    if mode == "receive":
        return int(receive)
    st = msg.header.stamp
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


class TopicDecoder:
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
