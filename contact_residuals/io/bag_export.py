"""Estimates out: an MCAP bag for Foxglove / RViz, and ``.npz`` written chunk by chunk.

Topics of an exported estimate (prefix ``/contact_residuals``; stamps = estimate time +
``metadata.time_origin_ns`` when the log came from a bag, so they line up with the robot's
own topics):

- ``/r_int`` (sensor_msgs/JointState): ``effort`` = r_int (N·m), ``name`` = joint names;
- ``/r_ext`` (geometry_msgs/WrenchStamped): r_ext force and moment, frame = base link (F0);
- ``/r_classical`` (sensor_msgs/JointState): classical residual, virtual_0..5 then the joints;
- ``/contact/detected`` (std_msgs/Bool): the detection flag;
- ``/contact/wrench`` (geometry_msgs/WrenchStamped): detected force in the world frame, moment
  p × f about the world origin (zeros when none);
- ``/contact/point`` (geometry_msgs/PointStamped): contact point, world (only while detected);
- ``/contact/marker`` (visualization_msgs/MarkerArray): an arrow ending at the contact point,
  1 cm per N (action DELETE when none).

Every output is written to a temporary file and renamed into place only when complete
(:func:`~contact_residuals.io.atomic_output`): a failure leaves no partial file.
"""

from __future__ import annotations

import contextlib
import json
import shutil
import tempfile
import zipfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.estimate import validate_estimate
from contact_residuals.io.files import atomic_output
from contact_residuals.io.log import PathLike

__all__ = [
    "McapEstimateWriter",
    "NpzEstimateWriter",
    "estimate_writer",
    "export_estimate",
    "TOPIC_PREFIX",
    "ARROW_M_PER_N",
]

TOPIC_PREFIX = "/contact_residuals"
#: Length of the contact arrow per newton of force (m/N).
ARROW_M_PER_N = 0.01
_PER_SAMPLE = (
    "time",
    "r_int",
    "r_ext_force",
    "r_ext_moment",
    "r_classical",
    "contact_detected",
    "contact_link",
    "contact_point_world",
    "contact_force_world",
    "base_position",
    "base_quaternion",
    "base_angular_velocity",
    "base_linear_velocity",
)


def _origin_ns(metadata: Any) -> int:
    if metadata is None:
        return 0
    try:
        meta = json.loads(str(np.asarray(metadata)[()]))
    except (TypeError, ValueError):
        return 0
    value = meta.get("time_origin_ns", 0) if isinstance(meta, dict) else 0
    return int(value) if isinstance(value, int) else 0


class NpzEstimateWriter:
    """An estimate ``.npz`` written chunk by chunk, in memory of one chunk.

    Per-sample arrays go to raw files beside the destination; on a clean exit they are
    stored into one uncompressed ``.npz`` (zip of ``.npy`` files, readable with ``np.load``)
    and renamed over the destination. Constant keys (``joint_names``, ``metadata``) are given
    to the constructor.
    """

    def __init__(self, path: PathLike, constants: Mapping[str, Any]) -> None:
        self.path = Path(path)
        self.constants = {k: np.asarray(v) for k, v in constants.items()}
        self._dir: Path | None = None
        self._files: dict[str, Any] = {}
        self._meta: dict[str, tuple[np.dtype[Any], tuple[int, ...]]] = {}
        self._rows = 0
        self._last_time = -np.inf

    def __enter__(self) -> NpzEstimateWriter:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._dir = Path(tempfile.mkdtemp(dir=self.path.parent, prefix=f".{self.path.name}."))
        return self

    def write(self, chunk: Mapping[str, Any]) -> None:
        """Append the rows of one chunk (same keys, dtypes and trailing shapes every time)."""
        assert self._dir is not None, "use NpzEstimateWriter as a context manager"
        T = int(np.shape(chunk["time"])[0])
        if T and float(chunk["time"][0]) <= self._last_time:
            raise ContactResidualsError("estimate chunks must follow each other in time")
        for key, value in chunk.items():
            a = np.ascontiguousarray(value)
            if a.dtype.kind == "U":
                a = a.astype("<U64")
            if key not in self._meta:
                if self._rows:
                    raise ContactResidualsError(f"key {key!r} appears after the first chunk")
                self._meta[key] = (a.dtype, a.shape[1:])
                self._files[key] = open(self._dir / f"{key}.raw", "wb")  # noqa: SIM115
            dtype, tail = self._meta[key]
            if a.shape != (T, *tail):
                raise ContactResidualsError(f"chunk key {key!r} has shape {a.shape}")
            self._files[key].write(a.astype(dtype, copy=False).tobytes())
        if T:
            self._last_time = float(chunk["time"][-1])
        self._rows += T

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        assert self._dir is not None
        try:
            for f in self._files.values():
                f.close()
            if exc_type is None:
                self._finish()
        finally:
            shutil.rmtree(self._dir, ignore_errors=True)

    def _finish(self) -> None:
        assert self._dir is not None
        if self._rows < 2:
            raise ContactResidualsError(f"estimate for {self.path} has fewer than 2 samples")
        # validate a 2-row sample of the keys and shapes before writing anything
        head = {k: np.zeros((2, *t), dtype=d) for k, (d, t) in self._meta.items()}
        head["time"] = np.array([0.0, 1.0])
        validate_estimate({**head, **self.constants})
        with atomic_output(self.path) as tmp, zipfile.ZipFile(tmp, "w", allowZip64=True) as z:
            for key, value in self.constants.items():
                with z.open(f"{key}.npy", "w", force_zip64=True) as f:
                    np.lib.format.write_array(f, value, allow_pickle=False)
            for key, (dtype, tail) in self._meta.items():
                header: dict[str, Any] = {
                    "descr": np.lib.format.dtype_to_descr(dtype),
                    "fortran_order": False,
                    "shape": (self._rows, *tail),
                }
                with z.open(f"{key}.npy", "w", force_zip64=True) as f:
                    np.lib.format.write_array_header_2_0(f, header)
                    with open(self._dir / f"{key}.raw", "rb") as src:
                        shutil.copyfileobj(src, f, 1 << 22)


class McapEstimateWriter:
    """An estimate written chunk by chunk as an MCAP bag (topics in the module docstring).

    Args:
        path: destination ``.mcap`` file.
        joint_names: names of the r_int columns.
        base_frame: frame of r_ext (the robot's base link, F0).
        world_frame: frame of the contact point, force and marker.
        time_origin_ns: added to the estimate times (ns) for the message stamps.
    """

    def __init__(
        self,
        path: PathLike,
        joint_names: Iterable[str],
        base_frame: str,
        world_frame: str = "world",
        time_origin_ns: int = 0,
    ) -> None:
        self.path = Path(path)
        if self.path.suffix != ".mcap":
            raise ContactResidualsError(f"export output {self.path} must end in .mcap")
        self.joint_names = [str(s) for s in joint_names]
        self.base_frame = base_frame
        self.world_frame = world_frame
        self.origin = int(time_origin_ns)
        self._tmp: Path | None = None
        self._writer: Any = None
        self._conns: dict[str, Any] = {}
        from rosbags.typesys import Stores, get_typestore

        self._ts = get_typestore(Stores.ROS2_HUMBLE)

    def __enter__(self) -> McapEstimateWriter:
        from rosbags.rosbag2 import StoragePlugin, Writer

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = Path(tempfile.mkdtemp(dir=self.path.parent, prefix=f".{self.path.name}."))
        self._writer = Writer(self._tmp / "bag", version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        return self

    def _conn(self, topic: str, msgtype: str) -> Any:
        c = self._conns.get(topic)
        if c is None:
            c = self._writer.add_connection(TOPIC_PREFIX + topic, msgtype, typestore=self._ts)
            self._conns[topic] = c
        return c

    def _put(self, topic: str, msg: Any, stamp: int) -> None:
        msgtype = msg.__msgtype__
        self._writer.write(self._conn(topic, msgtype), stamp, self._ts.serialize_cdr(msg, msgtype))

    def write(self, chunk: Mapping[str, Any]) -> None:
        """Write the messages of the rows of one chunk."""
        T_ = self._ts.types
        Header = T_["std_msgs/msg/Header"]
        Time = T_["builtin_interfaces/msg/Time"]
        Vec = T_["geometry_msgs/msg/Vector3"]
        Point = T_["geometry_msgs/msg/Point"]
        JS = T_["sensor_msgs/msg/JointState"]
        WS = T_["geometry_msgs/msg/WrenchStamped"]
        W = T_["geometry_msgs/msg/Wrench"]
        empty = np.zeros(0)
        virtual = [f"virtual_{i}" for i in range(6)]
        time = np.asarray(chunk["time"], dtype=float)
        r_int = np.asarray(chunk["r_int"], dtype=float)
        f_ext = np.asarray(chunk["r_ext_force"], dtype=float)
        m_ext = np.asarray(chunk["r_ext_moment"], dtype=float)
        r_cl = chunk.get("r_classical")
        loc = "contact_detected" in chunk
        for k in range(time.shape[0]):
            stamp = self.origin + int(round(time[k] * 1e9))
            st = Time(sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000)
            self._put(
                "/r_int",
                JS(
                    header=Header(stamp=st, frame_id=""),
                    name=self.joint_names,
                    position=empty,
                    velocity=empty,
                    effort=r_int[k],
                ),
                stamp,
            )
            self._put(
                "/r_ext",
                WS(
                    header=Header(stamp=st, frame_id=self.base_frame),
                    wrench=W(force=Vec(*f_ext[k]), torque=Vec(*m_ext[k])),
                ),
                stamp,
            )
            if r_cl is not None:
                self._put(
                    "/r_classical",
                    JS(
                        header=Header(stamp=st, frame_id=""),
                        name=virtual + self.joint_names,
                        position=empty,
                        velocity=empty,
                        effort=np.asarray(r_cl[k], dtype=float),
                    ),
                    stamp,
                )
            if loc:
                self._contact(chunk, k, st, stamp, Header, Vec, Point)

    def _contact(
        self,
        chunk: Mapping[str, Any],
        k: int,
        st: Any,
        stamp: int,
        Header: Any,
        Vec: Any,
        Point: Any,
    ) -> None:
        T_ = self._ts.types
        detected = bool(chunk["contact_detected"][k])
        p = np.asarray(chunk["contact_point_world"][k], dtype=float)
        f = np.asarray(chunk["contact_force_world"][k], dtype=float)
        ok = detected and bool(np.isfinite(p).all() and np.isfinite(f).all())
        if not ok:
            p = np.zeros(3)
            f = np.zeros(3)
        hdr = Header(stamp=st, frame_id=self.world_frame)
        self._put("/contact/detected", T_["std_msgs/msg/Bool"](data=ok), stamp)
        self._put(
            "/contact/wrench",
            T_["geometry_msgs/msg/WrenchStamped"](
                header=hdr,
                wrench=T_["geometry_msgs/msg/Wrench"](force=Vec(*f), torque=Vec(*np.cross(p, f))),
            ),
            stamp,
        )
        if ok:
            self._put(
                "/contact/point",
                T_["geometry_msgs/msg/PointStamped"](header=hdr, point=Point(*p)),
                stamp,
            )
        Marker = T_["visualization_msgs/msg/Marker"]
        quat = T_["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
        marker = Marker(
            header=hdr,
            ns="contact",
            id=0,
            type=0,  # ARROW
            action=0 if ok else 2,  # ADD / DELETE
            pose=T_["geometry_msgs/msg/Pose"](position=Point(0.0, 0.0, 0.0), orientation=quat),
            scale=Vec(0.01, 0.02, 0.0),  # shaft diameter, head diameter, (head length: auto)
            color=T_["std_msgs/msg/ColorRGBA"](r=1.0, g=0.2, b=0.1, a=1.0),
            lifetime=T_["builtin_interfaces/msg/Duration"](sec=0, nanosec=0),
            frame_locked=False,
            points=[Point(*(p - ARROW_M_PER_N * f)), Point(*p)] if ok else [],
            colors=[],
            texture_resource="",
            texture=T_["sensor_msgs/msg/CompressedImage"](
                header=hdr, format="", data=np.zeros(0, dtype=np.uint8)
            ),
            uv_coordinates=[],
            text="",
            mesh_resource="",
            mesh_file=T_["visualization_msgs/msg/MeshFile"](
                filename="", data=np.zeros(0, dtype=np.uint8)
            ),
            mesh_use_embedded_materials=False,
        )
        self._put(
            "/contact/marker", T_["visualization_msgs/msg/MarkerArray"](markers=[marker]), stamp
        )

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        assert self._tmp is not None
        try:
            with contextlib.suppress(Exception):
                self._writer.close()
            if exc_type is None:
                files = list((self._tmp / "bag").glob("*.mcap"))
                if len(files) != 1:
                    raise ContactResidualsError(f"export to {self.path} produced no .mcap file")
                with atomic_output(self.path) as tmp:
                    shutil.move(str(files[0]), tmp)
        finally:
            shutil.rmtree(self._tmp, ignore_errors=True)


def estimate_writer(
    path: PathLike,
    joint_names: Iterable[str],
    base_frame: str,
    metadata: Any = None,
    world_frame: str = "world",
) -> NpzEstimateWriter | McapEstimateWriter:
    """A chunk writer for ``path``: MCAP for ``.mcap``, else an estimate ``.npz``."""
    names = [str(s) for s in joint_names]
    if Path(path).suffix == ".mcap":
        return McapEstimateWriter(
            path, names, base_frame, world_frame, time_origin_ns=_origin_ns(metadata)
        )
    constants: dict[str, Any] = {"joint_names": np.array(names, dtype=str)}
    if metadata is not None:
        constants["metadata"] = np.asarray(metadata)
    return NpzEstimateWriter(path, constants)


def export_estimate(
    estimate: Mapping[str, Any],
    path: PathLike,
    base_frame: str,
    world_frame: str = "world",
    chunk: int = 10_000,
) -> Path:
    """Write a whole estimate (DESIGN.md keys) as an MCAP bag (topics in the module docstring).

    Args:
        estimate: the estimate (validated here).
        path: destination ``.mcap``.
        base_frame: the robot's base link (frame of r_ext).
        world_frame: frame name of the world-frame contact topics.
        chunk: samples serialized per batch.

    Raises:
        ContactResidualsError: invalid estimate or output path (nothing is written).
    """
    est = validate_estimate(estimate)
    T = est["time"].shape[0]
    keys = [k for k in _PER_SAMPLE if k in est]
    with McapEstimateWriter(
        path,
        [str(s) for s in est["joint_names"]],
        base_frame,
        world_frame,
        time_origin_ns=_origin_ns(est.get("metadata")),
    ) as w:
        for k0 in range(0, T, chunk):
            w.write({k: est[k][k0 : k0 + chunk] for k in keys})
    return Path(path)
