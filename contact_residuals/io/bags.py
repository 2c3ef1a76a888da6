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

import json
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.bag_decode import (
    FieldLayout,
    TopicDecoder,
    TopicStream,
    format_stamp,
    learn_layout,
    message_stamp,
)
from contact_residuals.io.bag_mapping import (
    DEFAULT_CHUNK,
    IMU,
    JOINT_STATE,
    ODOMETRY,
    WRENCH,
    BagMapping,
)
from contact_residuals.io.clock import StreamClock
from contact_residuals.io.log import RobotLog, log_from_dict
from contact_residuals.io.resample import resample_topic

if TYPE_CHECKING:
    from contact_residuals.dynamics.model import RobotModel

Array = NDArray[np.float64]

__all__ = [
    "read_bag",
    "read_bag_segments",
    "iter_bag",
    "bag_message_count",
]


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
    clock: StreamClock | None = None  # the joint states' sampling clock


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
    if mapping.odometry is None and mapping.imu is None:
        raise ContactResidualsError(
            "the mapping has neither [topics] odometry nor imu: the base state needs "
            "nav_msgs/Odometry, or a sensor_msgs/Imu to estimate it from"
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
    dec = TopicDecoder(robot, mapping)
    n = robot.n
    js = TopicStream(mapping.joint_states, 3 * n, JOINT_STATE, n)
    others: dict[str, TopicStream] = {}
    if mapping.imu:
        others[mapping.imu] = TopicStream(mapping.imu, 6, IMU, n)
    if mapping.odometry:
        others[mapping.odometry] = TopicStream(mapping.odometry, 13, ODOMETRY, n)
    for topic, _ in mapping.ft:
        others[topic] = TopicStream(topic, 6, WRENCH, n)
    st = _State()
    ts = reader.typestore
    all_conns = [c for cs in conns.values() for c in cs]
    receive_mode = mapping.stamp == "receive"
    ident = {w: np.arange(w, dtype=np.intp) for w in (6, 13)}
    layouts: dict[int, FieldLayout | None] = {}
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
            where = f"after topic {topic} at {format_stamp(receive, None)}" if topic else "at start"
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
                new = learn_layout(ts, msg, raw, conn.msgtype)
                layouts[conn.id] = new
                if new is not None:  # struct fields in byte order → the slow path's columns
                    layouts_cols[conn.id] = new.position_of[cols]
        if progress is not None and done >= 5000:
            progress(done)
            done = 0
        if target is js and len(js.stamps) >= chunk + 1:
            yield from _emit(st, js, others, dec, mapping, robot, chunk, final=False)
    if progress is not None and done:
        progress(done)
    if js.count == 0:
        raise ContactResidualsError(f"topic {mapping.joint_states}: no message in bag {path}")
    for t, topic_obj in others.items():
        if topic_obj.count == 0:
            raise ContactResidualsError(f"topic {t}: no message in bag {path}")
    yield from _emit(st, js, others, dec, mapping, robot, chunk, final=True)


def _slow(
    reader: Any,
    conn: Any,
    raw: bytes,
    receive: int,
    receive_mode: bool,
    st: _State,
    dec: TopicDecoder,
    mapping: BagMapping,
    target: TopicStream,
    ident: dict[int, NDArray[np.intp]],
) -> tuple[Array, NDArray[np.intp], int, Any]:
    """Decode one message with rosbags and check its names and frames."""
    topic = conn.topic
    try:
        msg = reader.deserialize(raw, conn.msgtype)
    except Exception as exc:
        raise ContactResidualsError(
            f"topic {topic}: message at {format_stamp(receive, None)} (log time) cannot be "
            f"decoded as {conn.msgtype}: {_line(exc)}"
        ) from None
    stamp = message_stamp(msg, receive, "receive" if receive_mode else "header")
    if st.t0 is None and topic == mapping.joint_states:
        st.t0 = stamp
    when = format_stamp(stamp, st.t0)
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
    js: TopicStream,
    others: dict[str, TopicStream],
    dec: TopicDecoder,
    mapping: BagMapping,
    robot: RobotModel,
    chunk: int,
    final: bool,
) -> Iterator[tuple[int, RobotLog]]:
    """Resample the buffered joint samples that every topic already covers and whose
    sampling instants the clock model has fixed, yield them (chunks of at most ``chunk``)."""
    assert st.t0 is not None
    t_js, v_js = js.arrays()
    if t_js.shape[0] == 0:
        return
    if st.clock is None:
        st.clock = StreamClock(js.topic, mapping.clock)
    t_model = st.clock.times(t_js, final)
    if t_model.shape[0] == 0:
        return
    max_gap_ns = int(round(mapping.max_gap * 1e9))
    limit = int(t_model[-1])
    if not final:
        # a sample is resolved once every topic has a message at or after it, or once it is
        # more than max_gap older than the newest joint state (then it is held or a gap)
        limit = int(t_js[-2])
        for topic_obj in others.values():
            limit = min(limit, max(int(topic_obj.last), int(t_js[-1]) - max_gap_ns - 1))
    N = int(np.searchsorted(t_model, limit, side="right"))
    if N == 0:
        return
    t, v = t_model[:N], v_js[:N]
    ok = np.ones(N, dtype=bool)
    cols: dict[str, Array] = {}
    covs: dict[str, NDArray[np.bool_]] = {}
    for topic, topic_obj in others.items():
        msgtype = topic_obj.msgtype
        s, vals = topic_obj.arrays()
        hold = min(topic_obj.period_ns or max_gap_ns, max_gap_ns)
        quat = slice(3, 7) if msgtype == ODOMETRY else None
        cols[topic], covs[topic] = resample_topic(t, s, vals, max_gap_ns, hold, quat)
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
                    f"joint state at {format_stamp(int(t[k]), st.t0)}",
                )
            )
        if jgap.any():
            k = int(np.flatnonzero(jgap)[0])
            cand.append(
                (
                    k,
                    f"topic {js.topic}: gap of {(t[k] - prev[k]) * 1e-9:.6f} s before "
                    f"{format_stamp(int(t[k]), st.t0)} (max_gap = {mapping.max_gap:g} s)",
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
    st.clock.consume(N)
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
        for c0 in range(lo, hi, max(chunk, 1)):
            sub = idx[c0 : min(hi, c0 + max(chunk, 1))]
            yield st.segment, _chunk(st, robot, dec, mapping, t[sub], v[sub], cols, sub)
    st.any_emitted = True


def _warn_trim(
    st: _State, count: int, t: NDArray[np.int64], k0: int, topics: list[str], where: str
) -> None:
    span = (int(t[k0 + count - 1]) - int(t[k0])) * 1e-9
    warnings.warn(
        f"dropping {count} joint-state sample(s) ({span:.3f} s from "
        f"{format_stamp(int(t[k0]), st.t0)}) {where} the messages of topic(s) {', '.join(topics)}",
        stacklevel=3,
    )


def _chunk(
    st: _State,
    robot: RobotModel,
    dec: TopicDecoder,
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
                    "clock": st.clock.report.as_dict()
                    if st.clock is not None and st.clock.report is not None
                    else None,
                }
            )
        )
    }
    imu_frame = imu_w = imu_a = None
    if mapping.imu:
        c = cols[mapping.imu][sub]
        imu_frame = str(dec.frames[mapping.imu])
        imu_w, imu_a = np.ascontiguousarray(c[:, :3]), np.ascontiguousarray(c[:, 3:])
    if mapping.odometry:
        c = cols[mapping.odometry][sub]
        pos, quat, w0, v0 = c[:, :3], c[:, 3:7], c[:, 7:10], c[:, 10:13]
    else:  # no base state: estimated from the IMU (estimate --base-state auto|imu)
        quat, w0, v0 = np.full((T, 4), np.nan), np.full((T, 3), np.nan), np.full((T, 3), np.nan)
        pos = None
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
        base_position=None if pos is None else np.ascontiguousarray(pos),
        extra=extra,
        imu_frame=imu_frame,
        imu_angular_velocity=imu_w,
        imu_linear_acceleration=imu_a,
        base_given=mapping.odometry is not None,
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
