"""Robot logs and estimates as ``.npz`` files (DESIGN.md "Files").

Reading validates everything a user can get wrong (missing keys, shapes, dtypes, NaN/Inf,
non-monotonic time, non-unit quaternions, joint and frame names) and reports it as a one-line
:class:`ContactResidualsError`. Writing is atomic: a temporary file in the destination folder
is written, flushed to disk and renamed over the destination, so a failed write never leaves a
partial output behind. Strings are stored as numpy unicode arrays (never object arrays, which
``allow_pickle=False`` refuses).
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .errors import ContactResidualsError
from .state import QUATERNION_TOLERANCE, RobotState

if TYPE_CHECKING:
    from .model import RobotModel

__all__ = [
    "RobotLog",
    "read_log",
    "write_log",
    "log_from_dict",
    "read_estimate",
    "write_estimate",
    "validate_estimate",
    "read_npz",
    "write_npz",
    "atomic_output",
    "check_output_path",
    "prepare_output",
    "LOG_KEYS",
    "ESTIMATE_KEYS",
]

Array = NDArray[np.float64]
StrArray = NDArray[np.str_]
PathLike = str | os.PathLike[str]

#: Required keys of a robot log.
LOG_KEYS: tuple[str, ...] = (
    "time",
    "joint_names",
    "q",
    "dq",
    "tau_motor",
    "base_quaternion",
    "base_angular_velocity",
    "base_linear_velocity",
    "ft_frames",
    "ft_force",
    "ft_moment",
)
#: The base state keys: optional when the IMU keys are present (the base is then estimated).
BASE_KEYS: tuple[str, ...] = ("base_quaternion", "base_angular_velocity", "base_linear_velocity")
#: Optional IMU keys (all or none).
IMU_KEYS: tuple[str, ...] = ("imu_frame", "imu_angular_velocity", "imu_linear_acceleration")
#: Required keys of an estimate (``r_classical`` and the localization keys are optional).
ESTIMATE_KEYS: tuple[str, ...] = ("time", "joint_names", "r_int", "r_ext_force", "r_ext_moment")
#: Optional estimate keys of an estimated base state, and their widths.
ESTIMATE_BASE_KEYS: dict[str, int] = {
    "base_quaternion": 4,
    "base_angular_velocity": 3,
    "base_linear_velocity": 3,
    "base_position": 3,
}
LOCALIZATION_KEYS: tuple[str, ...] = (
    "contact_detected",
    "contact_link",
    "contact_point_world",
    "contact_force_world",
)
# Ground-truth keys with a known shape (other ``truth_*`` keys are kept unchecked).
_TRUTH_NUMERIC: dict[str, tuple[str | int, ...]] = {
    "truth_tau_int": ("T", "n"),
    "truth_ext_force_base": ("T", 3),
    "truth_ext_moment_base": ("T", 3),
    "truth_contact_points_local": ("m", 3),
    "truth_contact_forces_world": ("T", "m", 3),
    "truth_base_position": ("T", 3),
    "truth_base_quaternion": ("T", 4),
    "truth_base_angular_velocity": ("T", 3),
    "truth_base_linear_velocity": ("T", 3),
}


# ---------------------------------------------------------------------------- helpers
def _one_line(text: object) -> str:
    """Collapse a message to a single line."""
    s = " ".join(str(text).split())
    return s if s else "unknown error"


def _exc_text(exc: BaseException) -> str:
    msg = _one_line(exc)
    return type(exc).__name__ if msg == "unknown error" else msg


def _as_float(name: str, a: NDArray[Any]) -> Array:
    """A real numeric array as float64, or an error naming the key."""
    if a.dtype.kind not in "iuf":
        raise ContactResidualsError(f"{name} must be a real numeric array, got dtype {a.dtype}")
    return np.asarray(a, dtype=np.float64)


def _as_str(name: str, a: NDArray[Any], ndim: int = 1) -> StrArray:
    """A unicode string array of ``ndim`` dimensions (bytes are decoded as UTF-8)."""
    if a.size == 0 and a.ndim == ndim and a.dtype.kind in "biufSUO":
        return np.zeros(a.shape, dtype="<U1")
    if a.dtype.kind == "S":
        try:
            a = np.char.decode(a, "utf-8")
        except UnicodeDecodeError:
            raise ContactResidualsError(f"{name} contains bytes that are not UTF-8") from None
    if a.dtype.kind != "U":
        raise ContactResidualsError(f"{name} must be an array of strings, got dtype {a.dtype}")
    if a.ndim != ndim:
        shape = "a scalar string" if ndim == 0 else f"{ndim}-d"
        raise ContactResidualsError(f"{name} must be {shape}, got shape {a.shape}")
    return np.asarray(a)


def _check_shape(name: str, a: NDArray[Any], expected: tuple[int, ...], symbolic: str) -> None:
    if a.shape != expected:
        raise ContactResidualsError(f"{name} has shape {a.shape}, expected {symbolic} = {expected}")


def _check_finite(
    name: str,
    a: Array,
    labels: tuple[str, ...] | None = None,
    allow_nan: bool = False,
) -> None:
    """Raise naming the first non-finite sample (and column label when given)."""
    bad = np.isinf(a) if allow_nan else ~np.isfinite(a)
    if not bad.any():
        return
    idx = tuple(int(i) for i in np.argwhere(bad)[0])
    value = a[idx]
    what = "NaN" if np.isnan(value) else "Inf"
    where = f"sample {idx[0]}"
    if labels is not None and len(idx) > 1 and idx[1] < len(labels):
        where += f" ({labels[idx[1]]!r})"
    raise ContactResidualsError(f"{name} contains {what} at {where}")


def _check_time(time: Array) -> None:
    if time.ndim != 1:
        raise ContactResidualsError(f"time must be 1-d (T,), got shape {time.shape}")
    if time.shape[0] < 2:
        raise ContactResidualsError(f"a log needs at least 2 samples, got {time.shape[0]}")
    _check_finite("time", time)
    d = np.diff(time)
    if np.any(d <= 0):
        i = int(np.argmax(d <= 0)) + 1
        how = "repeated" if d[i - 1] == 0 else "decreasing"
        raise ContactResidualsError(
            f"time is not strictly increasing at sample {i} ({how}: "
            f"t[{i}] = {time[i]:.9g} s after t[{i - 1}] = {time[i - 1]:.9g} s)"
        )


def _check_names(name: str, names: StrArray, what: str) -> tuple[str, ...]:
    out = tuple(str(s) for s in names)
    for i, s in enumerate(out):
        if not s:
            raise ContactResidualsError(f"{name}[{i}] is an empty {what} name")
    seen: set[str] = set()
    for s in out:
        if s in seen:
            raise ContactResidualsError(f"{name} lists {what} {s!r} twice")
        seen.add(s)
    return out


def _check_metadata(value: NDArray[Any]) -> None:
    text = str(_as_str("metadata", value, ndim=0)[()])
    try:
        json.loads(text)
    except json.JSONDecodeError as exc:
        raise ContactResidualsError(f"metadata is not valid JSON: {_exc_text(exc)}") from None


def _joint_permutation(names: tuple[str, ...], robot: RobotModel, source: str) -> NDArray[Any]:
    """Column indices that put ``names`` into ``robot.joint_names`` order."""
    index = {s: i for i, s in enumerate(names)}
    robot_set = set(robot.joint_names)
    for s in names:
        if s not in robot_set:
            raise ContactResidualsError(
                f"{source} joint {s!r} is not a joint of robot {robot.name!r}"
            )
    for s in robot.joint_names:
        if s not in index:
            raise ContactResidualsError(
                f"joint {s!r} of robot {robot.name!r} is missing from the {source}"
            )
    return np.array([index[s] for s in robot.joint_names], dtype=np.intp)


def _check_frame(robot: RobotModel, name: str, what: str) -> None:
    if name not in robot.frames:
        raise ContactResidualsError(f"{what} {name!r} is not a frame of robot {robot.name!r}")


# ---------------------------------------------------------------------------- npz files
def read_npz(path: PathLike, what: str = "file") -> dict[str, NDArray[Any]]:
    """Load every array of an ``.npz`` file eagerly, with ``allow_pickle=False``.

    Args:
        path: the file.
        what: what the file is, for messages ("log", "estimate").

    Returns:
        Key → array.

    Raises:
        ContactResidualsError: missing/unreadable file, not an npz archive, truncated or corrupt
            archive, or object (pickled) arrays.
    """
    p = Path(path)
    if not p.exists():
        raise ContactResidualsError(f"{what} file not found: {p}")
    if p.is_dir():
        raise ContactResidualsError(f"{what} path {p} is a directory, not an .npz file")
    try:
        loaded = np.load(p, allow_pickle=False)
    except PermissionError:
        raise ContactResidualsError(
            f"{what} file {p} is not readable (permission denied)"
        ) from None
    except ValueError as exc:
        if "pickle" in str(exc).lower():
            raise ContactResidualsError(
                f"{what} file {p} contains pickled (object) data, which is refused; "
                "store strings as numpy unicode arrays"
            ) from None
        raise ContactResidualsError(
            f"{what} file {p} is not an .npz archive ({_exc_text(exc)})"
        ) from None
    except Exception as exc:  # truncated header, bad zip, ...
        raise ContactResidualsError(
            f"{what} file {p} is not a readable .npz archive ({_exc_text(exc)})"
        ) from None
    if not isinstance(loaded, np.lib.npyio.NpzFile):
        raise ContactResidualsError(f"{what} file {p} is a single .npy array, not an .npz archive")
    out: dict[str, NDArray[Any]] = {}
    with loaded:
        for key in loaded.files:
            try:
                out[key] = np.asarray(loaded[key])
            except ValueError as exc:
                if "pickle" in str(exc).lower():
                    raise ContactResidualsError(
                        f"{what} file {p}: key {key!r} is an object (pickled) array, which is "
                        "refused; store strings as numpy unicode arrays"
                    ) from None
                raise ContactResidualsError(
                    f"{what} file {p}: key {key!r} is corrupt ({_exc_text(exc)})"
                ) from None
            except Exception as exc:  # BadZipFile, EOFError, zlib.error, OSError, ...
                raise ContactResidualsError(
                    f"{what} file {p} is truncated or corrupt at key {key!r} ({_exc_text(exc)})"
                ) from None
    return out


def _to_saveable(key: str, value: Any) -> NDArray[Any]:
    """An array that ``np.savez`` stores without pickling (strings → unicode)."""
    if isinstance(value, Mapping):
        value = json.dumps(value)
    a = np.asarray(value)
    if a.dtype.kind == "O":
        try:
            if all(isinstance(v, str) for v in a.flat):
                return a.astype(str) if a.size else np.zeros(a.shape, dtype="<U1")
        except TypeError:
            pass
        raise ContactResidualsError(
            f"cannot save {key!r}: object arrays are not allowed (got {type(value).__name__})"
        )
    if a.dtype.kind not in "biufcUS":
        raise ContactResidualsError(f"cannot save {key!r}: unsupported dtype {a.dtype}")
    return a


def _arrays(data: Mapping[str, Any]) -> dict[str, NDArray[Any]]:
    """Key → saveable array (see :func:`_to_saveable`), with one-line errors."""
    out: dict[str, NDArray[Any]] = {}
    for key, value in data.items():
        try:
            out[str(key)] = _to_saveable(str(key), value)
        except ContactResidualsError:
            raise
        except Exception as exc:  # ragged sequences, ...
            raise ContactResidualsError(f"{key} is not an array ({_exc_text(exc)})") from None
    return out


@contextlib.contextmanager
def atomic_output(path: PathLike) -> Iterator[Path]:
    """A temporary file beside ``path`` (its folder created if needed), fsync'ed and renamed
    over ``path`` when the block succeeds; on any failure it is removed and ``path`` is
    untouched. The caller writes the temporary path.
    """
    dest = Path(path)
    if dest.is_dir():
        raise ContactResidualsError(f"output {dest} is a directory")
    dest.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(dir=dest.parent, prefix=f".{dest.name}.", suffix=".tmp")
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, dest)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    with contextlib.suppress(OSError):  # make the rename durable; not fatal if unsupported
        dfd = os.open(dest.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)


def write_npz(path: PathLike, arrays: Mapping[str, Any]) -> Path:
    """Atomically write arrays to an ``.npz`` file (uncompressed, :func:`atomic_output`).

    Args:
        path: destination (written exactly as given, no ``.npz`` is appended).
        arrays: key → array-like; strings become numpy unicode arrays, a dict becomes a 0-d
            JSON string.

    Returns:
        The destination path.

    Raises:
        ContactResidualsError: a value that cannot be stored without pickling.
        OSError: the destination cannot be written.
    """
    data = _arrays(arrays)
    with atomic_output(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, **data)  # type: ignore[arg-type]
    return Path(path)


def check_output_path(out: PathLike, inputs: Iterable[PathLike] = ()) -> Path:
    """Refuse an output path that is an input file or a directory (nothing is created).

    Args:
        out: the output file.
        inputs: input files that must not be overwritten.

    Raises:
        ContactResidualsError: ``out`` is one of ``inputs``, an existing directory, or its parent
            is an existing non-directory.
    """
    o = Path(out)
    if o.is_dir():
        raise ContactResidualsError(f"output {o} is a directory, expected a file path")
    for parent in o.absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                raise ContactResidualsError(f"output folder {parent} is not a directory")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise ContactResidualsError(f"output folder {parent} is not writable")
            break
    for inp in inputs:
        i = Path(inp)
        same = False
        if o.exists() and i.exists():
            with contextlib.suppress(OSError):
                same = os.path.samefile(o, i)
        same = same or o.resolve() == i.resolve()
        if same:
            raise ContactResidualsError(
                f"output {o} is the input file {i}; choose another output path"
            )
    return o


def prepare_output(out: PathLike, inputs: Iterable[PathLike] = ()) -> Path:
    """:func:`check_output_path`, then create the output's parent folder."""
    o = check_output_path(out, inputs)
    try:
        o.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ContactResidualsError(
            f"cannot create output folder {o.parent}: {_exc_text(exc)}"
        ) from None
    return o


# ---------------------------------------------------------------------------- robot log
@dataclass(frozen=True, eq=False)
class RobotLog:
    """A validated robot log (DESIGN.md "Robot log"); T samples, n joints, k F/T sensors.

    Attributes:
        time: (T,) s, strictly increasing.
        joint_names: (n,) URDF joint names, the column order of the joint arrays.
        q, dq, tau_motor: (T, n) joint positions, velocities, actuator torques.
        base_quaternion: (T, 4) world_R_base as (x, y, z, w).
        base_angular_velocity, base_linear_velocity: (T, 3) in the base frame.
        ft_frames: (k,) URDF frame of each F/T sensor.
        ft_force, ft_moment: (T, k, 3) wrench of the environment on the robot, sensor frame.
        base_position: (T, 3) world position of the base, or None.
        imu_frame: URDF frame of the IMU, or None; imu_angular_velocity (gyro),
            imu_linear_acceleration (specific force): (T, 3) in the IMU frame, or None.
        base_given: False when the log has no base state (the base arrays are then NaN
            until an estimate replaces them, see ``estimation.with_base_state``).
        truth: ``truth_*`` ground-truth arrays by full key name (DESIGN.md "Ground truth").
        extra: other keys kept as-is, e.g. ``metadata`` (0-d JSON string).
    """

    time: Array
    joint_names: tuple[str, ...]
    q: Array
    dq: Array
    tau_motor: Array
    base_quaternion: Array
    base_angular_velocity: Array
    base_linear_velocity: Array
    ft_frames: tuple[str, ...]
    ft_force: Array
    ft_moment: Array
    base_position: Array | None = None
    truth: dict[str, NDArray[Any]] = field(default_factory=dict)
    extra: dict[str, NDArray[Any]] = field(default_factory=dict)
    imu_frame: str | None = None
    imu_angular_velocity: Array | None = None
    imu_linear_acceleration: Array | None = None
    base_given: bool = True

    def __len__(self) -> int:
        return int(self.time.shape[0])

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.joint_names)

    @property
    def k(self) -> int:
        """Number of F/T sensors."""
        return len(self.ft_frames)

    @property
    def dt(self) -> float:
        """Median sampling period, s."""
        return float(np.median(np.diff(self.time)))

    @property
    def metadata(self) -> dict[str, Any]:
        """The ``metadata`` JSON as a dict ({} when absent or not a JSON object)."""
        if "metadata" not in self.extra:
            return {}
        value = json.loads(str(self.extra["metadata"][()]))
        return value if isinstance(value, dict) else {"value": value}

    def state(self, k: int) -> RobotState:
        """The :class:`RobotState` of sample ``k``."""
        if not -len(self) <= k < len(self):
            raise IndexError(f"sample {k} out of range for a log of {len(self)} samples")
        if not self.base_given:
            raise ContactResidualsError("the log has no base state (estimate it from the IMU)")
        return RobotState(
            self.q[k],
            self.dq[k],
            self.base_quaternion[k],
            self.base_angular_velocity[k],
            self.base_linear_velocity[k],
            None if self.base_position is None else self.base_position[k],
        )

    def to_dict(self) -> dict[str, NDArray[Any]]:
        """All keys as arrays, as written by :func:`write_log`."""
        d: dict[str, NDArray[Any]] = {
            "time": self.time,
            "joint_names": np.array(self.joint_names, dtype=str).reshape(-1),
            "q": self.q,
            "dq": self.dq,
            "tau_motor": self.tau_motor,
            "base_quaternion": self.base_quaternion,
            "base_angular_velocity": self.base_angular_velocity,
            "base_linear_velocity": self.base_linear_velocity,
            "ft_frames": np.array(self.ft_frames, dtype=str).reshape(-1),
            "ft_force": self.ft_force,
            "ft_moment": self.ft_moment,
        }
        if not self.ft_frames:
            d["ft_frames"] = np.zeros(0, dtype="<U1")
        if self.base_position is not None:
            d["base_position"] = self.base_position
        if not self.base_given:
            for key in (*BASE_KEYS, "base_position"):
                d.pop(key, None)
        if self.imu_angular_velocity is not None and self.imu_linear_acceleration is not None:
            d["imu_frame"] = np.array(self.imu_frame, dtype=str)
            d["imu_angular_velocity"] = self.imu_angular_velocity
            d["imu_linear_acceleration"] = self.imu_linear_acceleration
        d.update(self.truth)
        d.update(self.extra)
        return d


def log_from_dict(data: Mapping[str, Any], robot: RobotModel | None = None) -> RobotLog:
    """Validate a log given as key → array and build a :class:`RobotLog`.

    Args:
        data: the arrays (e.g. the output of ``sim.simulate`` or a loaded npz).
        robot: if given, joints are matched by name and reordered into ``robot.joint_names``
            order, and F/T frames (and truth contact links) must be frames of the robot.

    Raises:
        ContactResidualsError: one line naming the first problem found.
    """
    imu_present = [key for key in IMU_KEYS if key in data]
    if imu_present and len(imu_present) != len(IMU_KEYS):
        missing = next(key for key in IMU_KEYS if key not in data)
        raise ContactResidualsError(f"missing key {missing!r} (the IMU keys come together)")
    base_given = any(key in data for key in BASE_KEYS) or not imu_present
    for key in LOG_KEYS:
        if key not in data and (base_given or key not in BASE_KEYS):
            raise ContactResidualsError(f"missing key {key!r}")
    arr = _arrays(data)

    time = _as_float("time", arr["time"])
    _check_time(time)
    T = time.shape[0]
    joint_names = _check_names("joint_names", _as_str("joint_names", arr["joint_names"]), "joint")
    ft_frames = _check_names("ft_frames", _as_str("ft_frames", arr["ft_frames"]), "frame")
    n, k = len(joint_names), len(ft_frames)

    shapes: dict[str, tuple[tuple[int, ...], str]] = {
        "q": ((T, n), "(T, n)"),
        "dq": ((T, n), "(T, n)"),
        "tau_motor": ((T, n), "(T, n)"),
        "base_quaternion": ((T, 4), "(T, 4)"),
        "base_angular_velocity": ((T, 3), "(T, 3)"),
        "base_linear_velocity": ((T, 3), "(T, 3)"),
        "ft_force": ((T, k, 3), "(T, k, 3)"),
        "ft_moment": ((T, k, 3), "(T, k, 3)"),
    }
    if "base_position" in arr and base_given:
        shapes["base_position"] = ((T, 3), "(T, 3)")
    if imu_present:
        shapes["imu_angular_velocity"] = ((T, 3), "(T, 3)")
        shapes["imu_linear_acceleration"] = ((T, 3), "(T, 3)")
    if not base_given:
        for key in BASE_KEYS:
            del shapes[key]
    num: dict[str, Array] = {}
    for key, (shape, sym) in shapes.items():
        a = _as_float(key, arr[key])
        _check_shape(key, a, shape, sym)
        num[key] = a
    for key in ("q", "dq", "tau_motor"):
        _check_finite(key, num[key], joint_names)
    for key in ("ft_force", "ft_moment"):
        _check_finite(key, num[key], ft_frames)
    imu_frame = None
    if imu_present:
        for key in IMU_KEYS[1:]:
            _check_finite(key, num[key])
        frame = _as_str("imu_frame", arr["imu_frame"], ndim=0)
        imu_frame = str(frame[()])
    if not base_given:
        num["base_quaternion"] = np.full((T, 4), np.nan)
        num["base_angular_velocity"] = np.full((T, 3), np.nan)
        num["base_linear_velocity"] = np.full((T, 3), np.nan)
    for key in ("base_quaternion", "base_angular_velocity", "base_linear_velocity"):
        if base_given:
            _check_finite(key, num[key])
    if "base_position" in num:
        _check_finite("base_position", num["base_position"])
    norms = np.linalg.norm(num["base_quaternion"], axis=1)
    bad = (np.abs(norms - 1.0) > QUATERNION_TOLERANCE) & base_given
    if bad.any():
        i = int(np.argmax(bad))
        raise ContactResidualsError(
            f"base_quaternion at sample {i} has norm {norms[i]:.6g}, expected a unit "
            f"quaternion (x, y, z, w) within {QUATERNION_TOLERANCE:g}"
        )

    truth, extra = _split_truth_extra(arr, T, n)
    truth_links = truth.get("truth_contact_links")

    if robot is not None:
        perm = _joint_permutation(joint_names, robot, "log")
        for key in ("q", "dq", "tau_motor"):
            num[key] = np.ascontiguousarray(num[key][:, perm])
        if "truth_tau_int" in truth:
            truth["truth_tau_int"] = np.ascontiguousarray(truth["truth_tau_int"][:, perm])
        joint_names = tuple(robot.joint_names)
        for i, fname in enumerate(ft_frames):
            _check_frame(robot, fname, f"F/T frame ft_frames[{i}]")
        if truth_links is not None:
            for i, lname in enumerate(truth_links):
                _check_frame(robot, str(lname), f"truth_contact_links[{i}]")
        if imu_frame is not None:
            _check_frame(robot, imu_frame, "IMU frame imu_frame")

    return RobotLog(
        time=time,
        joint_names=joint_names,
        q=num["q"],
        dq=num["dq"],
        tau_motor=num["tau_motor"],
        base_quaternion=num["base_quaternion"],
        base_angular_velocity=num["base_angular_velocity"],
        base_linear_velocity=num["base_linear_velocity"],
        ft_frames=ft_frames,
        ft_force=num["ft_force"],
        ft_moment=num["ft_moment"],
        base_position=num.get("base_position"),
        truth=truth,
        extra=extra,
        imu_frame=imu_frame,
        imu_angular_velocity=num.get("imu_angular_velocity"),
        imu_linear_acceleration=num.get("imu_linear_acceleration"),
        base_given=base_given,
    )


def _split_truth_extra(
    arr: Mapping[str, NDArray[Any]], T: int, n: int
) -> tuple[dict[str, NDArray[Any]], dict[str, NDArray[Any]]]:
    """Validate the optional ``truth_*`` keys and keep the other unknown keys as-is."""
    known = set(LOG_KEYS) | {"base_position"} | set(IMU_KEYS)
    truth: dict[str, NDArray[Any]] = {}
    extra: dict[str, NDArray[Any]] = {}
    m: int | None = None
    if "truth_contact_links" in arr:
        links = _as_str("truth_contact_links", arr["truth_contact_links"])
        truth["truth_contact_links"] = links
        m = links.shape[0]
    for key in sorted(arr):
        if key in known or key == "truth_contact_links":
            continue
        a = arr[key]
        if key in _TRUTH_NUMERIC:
            spec = _TRUTH_NUMERIC[key]
            f = _as_float(key, a)
            if "m" in spec and m is None:
                m = f.shape[spec.index("m")] if f.ndim == len(spec) else 0
            sizes = {"T": T, "n": n, "m": m if m is not None else 0}
            shape = tuple(sizes[s] if isinstance(s, str) else s for s in spec)
            _check_shape(key, f, shape, "(" + ", ".join(str(s) for s in spec) + ")")
            _check_finite(key, f)
            truth[key] = f
        elif key.startswith("truth_"):
            truth[key] = a
        else:
            if key == "metadata":
                _check_metadata(a)
            extra[key] = a
    return truth, extra


def read_log(path: PathLike, robot: RobotModel | None = None) -> RobotLog:
    """Read and validate a robot log ``.npz`` (DESIGN.md "Robot log").

    Args:
        path: the log file.
        robot: if given, joint columns are reordered into ``robot.joint_names`` order (matched
            by name) and F/T frames must be frames of the robot.

    Returns:
        The validated log.

    Raises:
        ContactResidualsError: a one-line message naming the file and the problem.
    """
    data = read_npz(path, "log")
    try:
        return log_from_dict(data, robot)
    except ContactResidualsError as exc:
        raise ContactResidualsError(f"log {path}: {_one_line(exc)}") from None


def write_log(path: PathLike, log: RobotLog | Mapping[str, Any]) -> Path:
    """Validate and atomically write a robot log.

    Args:
        path: destination ``.npz``.
        log: a :class:`RobotLog` or key → array (validated with :func:`log_from_dict`; extra
            keys such as ``truth_*`` and ``metadata`` are written too; a dict ``metadata`` is
            stored as a JSON string).

    Raises:
        ContactResidualsError: the log is invalid (nothing is written).
    """
    if isinstance(log, RobotLog):
        data = log.to_dict()
    else:
        try:
            data = log_from_dict(log).to_dict()
        except ContactResidualsError as exc:
            raise ContactResidualsError(f"invalid log for {path}: {_one_line(exc)}") from None
    return write_npz(path, data)


# ---------------------------------------------------------------------------- estimates
def validate_estimate(
    data: Mapping[str, Any], robot: RobotModel | None = None
) -> dict[str, NDArray[Any]]:
    """Validate an estimate (DESIGN.md "Files", Estimate) and return it as arrays.

    Args:
        data: key → array: ``time``, ``joint_names``, ``r_int`` (T, n), ``r_ext_force``,
            ``r_ext_moment`` (T, 3), optional ``r_classical`` (T, n+6), and optionally all four
            localization keys ``contact_detected`` (T,) bool, ``contact_link`` (T,) str,
            ``contact_point_world``, ``contact_force_world`` (T, 3, NaN when none). Other keys
            are kept as-is.
        robot: if given, joint columns are reordered into ``robot.joint_names`` order.

    Raises:
        ContactResidualsError: one line naming the first problem.
    """
    for key in ESTIMATE_KEYS:
        if key not in data:
            raise ContactResidualsError(f"missing key {key!r}")
    out = _arrays(data)
    time = _as_float("time", out["time"])
    _check_time(time)
    T = time.shape[0]
    names = _check_names("joint_names", _as_str("joint_names", out["joint_names"]), "joint")
    n = len(names)
    out["time"] = time
    out["joint_names"] = np.array(names, dtype=str) if n else np.zeros(0, dtype="<U1")
    shapes: dict[str, tuple[tuple[int, ...], str]] = {
        "r_int": ((T, n), "(T, n)"),
        "r_ext_force": ((T, 3), "(T, 3)"),
        "r_ext_moment": ((T, 3), "(T, 3)"),
    }
    if "r_classical" in out:
        shapes["r_classical"] = ((T, n + 6), "(T, n+6)")
    for key, width in ESTIMATE_BASE_KEYS.items():
        if key in out:
            shapes[key] = ((T, width), f"(T, {width})")
    for key, (shape, sym) in shapes.items():
        a = _as_float(key, out[key])
        _check_shape(key, a, shape, sym)
        _check_finite(
            key, a, names if key == "r_int" else None, allow_nan=key in ESTIMATE_BASE_KEYS
        )
        out[key] = a
    present = [key for key in LOCALIZATION_KEYS if key in out]
    if present:
        missing = [key for key in LOCALIZATION_KEYS if key not in out]
        if missing:
            raise ContactResidualsError(
                f"missing key {missing[0]!r} (localization keys come together: "
                f"{', '.join(LOCALIZATION_KEYS)})"
            )
        det = out["contact_detected"]
        if det.dtype.kind != "b":
            if det.dtype.kind in "iu" and np.all((det == 0) | (det == 1)):
                det = det.astype(bool)
            else:
                raise ContactResidualsError(
                    f"contact_detected must be boolean, got dtype {det.dtype}"
                )
        _check_shape("contact_detected", det, (T,), "(T,)")
        out["contact_detected"] = det
        link = _as_str("contact_link", out["contact_link"])
        _check_shape("contact_link", link, (T,), "(T,)")
        out["contact_link"] = link
        for key in ("contact_point_world", "contact_force_world"):
            a = _as_float(key, out[key])
            _check_shape(key, a, (T, 3), "(T, 3)")
            _check_finite(key, a, allow_nan=True)
            out[key] = a
        if robot is not None:
            for lname in sorted(set(str(s) for s in link) - {""}):
                _check_frame(robot, lname, "contact_link")
    if "metadata" in out:
        _check_metadata(out["metadata"])
    if robot is not None:
        perm = _joint_permutation(names, robot, "estimate")
        out["r_int"] = np.ascontiguousarray(out["r_int"][:, perm])
        if "r_classical" in out:
            rc = out["r_classical"]
            out["r_classical"] = np.ascontiguousarray(
                np.concatenate([rc[:, :6], rc[:, 6:][:, perm]], axis=1)
            )
        out["joint_names"] = np.array(robot.joint_names, dtype=str).reshape(-1)
    return out


def read_estimate(path: PathLike, robot: RobotModel | None = None) -> dict[str, NDArray[Any]]:
    """Read and validate an estimate ``.npz`` (see :func:`validate_estimate`).

    Raises:
        ContactResidualsError: a one-line message naming the file and the problem.
    """
    data = read_npz(path, "estimate")
    try:
        return validate_estimate(data, robot)
    except ContactResidualsError as exc:
        raise ContactResidualsError(f"estimate {path}: {_one_line(exc)}") from None


def write_estimate(path: PathLike, estimate: Mapping[str, Any]) -> Path:
    """Validate and atomically write an estimate (see :func:`validate_estimate`).

    Raises:
        ContactResidualsError: the estimate is invalid or holds unsaveable values (nothing is
            written).
    """
    try:
        data = validate_estimate(estimate)
    except ContactResidualsError as exc:
        raise ContactResidualsError(f"invalid estimate for {path}: {_one_line(exc)}") from None
    return write_npz(path, data)
