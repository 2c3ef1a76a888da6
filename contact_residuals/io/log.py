"""Robot logs and estimates as ``.npz`` files (DESIGN.md "Files").

Reading validates everything a user can get wrong (missing keys, shapes, dtypes, NaN/Inf,
non-monotonic time, non-unit quaternions, joint and frame names) and reports it as a one-line
:class:`ContactResidualsError`. Writing is atomic: a temporary file in the destination folder
is written, flushed to disk and renamed over the destination, so a failed write never leaves a
partial output behind. Strings are stored as numpy unicode arrays (never object arrays, which
``allow_pickle=False`` refuses).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.dynamics.state import QUATERNION_TOLERANCE, RobotState
from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.checks import (
    as_float,
    as_str,
    check_finite,
    check_frame,
    check_metadata,
    check_names,
    check_shape,
    check_time,
    joint_permutation,
)
from contact_residuals.io.files import one_line, read_npz, saveable_arrays, write_npz

if TYPE_CHECKING:
    from contact_residuals.dynamics.model import RobotModel

Array = NDArray[np.float64]
StrArray = NDArray[np.str_]
PathLike = str | os.PathLike[str]

__all__ = ["RobotLog", "read_log", "write_log", "log_from_dict", "LOG_KEYS", "DRIVE_TARGET_KEYS"]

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
#: The F/T keys: all or none (none: a robot without foot F/T, its feet's wrenches estimated).
FT_KEYS: tuple[str, ...] = ("ft_frames", "ft_force", "ft_moment")
#: Optional (T, n) joint arrays of the drive's controller (an arm's logger): the current it
#: commanded and the torque it commanded it for; the drive gains are identified from them
#: (``calibration.drive_gains``). Kept in ``RobotLog.extra``, in the robot's joint order.
DRIVE_TARGET_KEYS: tuple[str, ...] = ("drive_target_current", "drive_target_torque")
#: Optional IMU keys (all or none).
IMU_KEYS: tuple[str, ...] = ("imu_frame", "imu_angular_velocity", "imu_linear_acceleration")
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
            until an estimate replaces them, see ``pipeline.estimated_base.with_base_state``).
        base_fixed: True for a fixed-base log: no base keys and no IMU keys (an arm on its
            mount); the base arrays are then the mount at rest, world_R_base = 1, v0 = 0.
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
    base_fixed: bool = False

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
        if not self.ft_frames:  # no F/T sensors: no ft_* keys (DESIGN.md, issue 22)
            for key in FT_KEYS:
                del d[key]
        if self.base_position is not None:
            d["base_position"] = self.base_position
        if not self.base_given or self.base_fixed:
            for key in (*BASE_KEYS, "base_position"):
                d.pop(key, None)
        if self.imu_angular_velocity is not None and self.imu_linear_acceleration is not None:
            d["imu_frame"] = np.array(self.imu_frame, dtype=str)
            d["imu_angular_velocity"] = self.imu_angular_velocity
            d["imu_linear_acceleration"] = self.imu_linear_acceleration
        d.update(self.truth)
        d.update(self.extra)
        return d


def log_from_dict(
    data: Mapping[str, Any], robot: RobotModel | None = None, torques: bool = True
) -> RobotLog:
    """Validate a log given as key → array and build a :class:`RobotLog`.

    Args:
        data: the arrays (e.g. the output of ``sim.simulate`` or a loaded npz).
        robot: if given, joints are matched by name and reordered into ``robot.joint_names``
            order, and F/T frames (and truth contact links) must be frames of the robot.
        torques: False: ``tau_motor`` may be missing (a log for the base state alone,
            ``contact-residuals base-state``); it is then NaN.

    Raises:
        ContactResidualsError: one line naming the first problem found.
    """
    imu_present = [key for key in IMU_KEYS if key in data]
    if imu_present and len(imu_present) != len(IMU_KEYS):
        missing = next(key for key in IMU_KEYS if key not in data)
        raise ContactResidualsError(f"missing key {missing!r} (the IMU keys come together)")
    ft_present = [key for key in FT_KEYS if key in data]
    if ft_present and len(ft_present) != len(FT_KEYS):
        missing = next(key for key in FT_KEYS if key not in data)
        raise ContactResidualsError(f"missing key {missing!r} (the F/T keys come together)")
    if not ft_present and "q" in data:  # no F/T sensors: k = 0
        T0 = int(np.shape(data["q"])[0])
        data = {
            **data,
            "ft_frames": np.zeros(0, dtype="<U1"),
            "ft_force": np.zeros((T0, 0, 3)),
            "ft_moment": np.zeros((T0, 0, 3)),
        }
    base_given = any(key in data for key in BASE_KEYS) or not imu_present
    # no base state and no IMU: the log of a fixed-base robot (its mount at rest)
    base_fixed = not imu_present and not any(key in data for key in BASE_KEYS)
    if base_fixed and robot is not None and robot.floating:
        raise ContactResidualsError(
            "missing key 'base_quaternion': the log has no base state and no IMU (a fixed-base "
            f"log?) but robot {robot.name!r} is floating-base (--fixed-base mounts its root link)"
        )
    if base_fixed:
        T0 = int(np.shape(data["time"])[0]) if "time" in data else 0
        data = {
            **data,
            "base_quaternion": np.tile([0.0, 0.0, 0.0, 1.0], (T0, 1)),
            "base_angular_velocity": np.zeros((T0, 3)),
            "base_linear_velocity": np.zeros((T0, 3)),
        }
    no_torques = not torques and "tau_motor" not in data
    if no_torques and "q" in data:
        data = {**data, "tau_motor": np.full(np.shape(data["q"]), np.nan)}
    ft_present = [key for key in FT_KEYS if key in data]
    if ft_present and len(ft_present) != len(FT_KEYS):
        missing = next(key for key in FT_KEYS if key not in data)
        raise ContactResidualsError(f"missing key {missing!r} (the ft_* keys come together)")
    if not ft_present and "q" in data:  # no foot F/T: the feet's wrenches are estimated
        T0 = np.shape(data["q"])[0]
        data = {**data, "ft_frames": np.zeros(0, dtype="<U1"), "ft_force": np.zeros((T0, 0, 3)),
                "ft_moment": np.zeros((T0, 0, 3))}  # fmt: skip
    for key in LOG_KEYS:
        if key not in data and (base_given or key not in BASE_KEYS):
            raise ContactResidualsError(f"missing key {key!r}")
    arr = saveable_arrays(data)

    time = as_float("time", arr["time"])
    check_time(time)
    T = time.shape[0]
    joint_names = check_names("joint_names", as_str("joint_names", arr["joint_names"]), "joint")
    ft_frames = check_names("ft_frames", as_str("ft_frames", arr["ft_frames"]), "frame")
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
    for key in DRIVE_TARGET_KEYS:
        if key in arr:
            shapes[key] = ((T, n), "(T, n)")
    if imu_present:
        shapes["imu_angular_velocity"] = ((T, 3), "(T, 3)")
        shapes["imu_linear_acceleration"] = ((T, 3), "(T, 3)")
    if not base_given:
        for key in BASE_KEYS:
            del shapes[key]
    num: dict[str, Array] = {}
    for key, (shape, sym) in shapes.items():
        a = as_float(key, arr[key])
        check_shape(key, a, shape, sym)
        num[key] = a
    for key in ("q", "dq") if no_torques else ("q", "dq", "tau_motor"):
        check_finite(key, num[key], joint_names)
    for key in ("ft_force", "ft_moment"):
        check_finite(key, num[key], ft_frames)
    for key in DRIVE_TARGET_KEYS:
        if key in num:
            check_finite(key, num[key], joint_names)
    imu_frame = None
    if imu_present:
        for key in IMU_KEYS[1:]:
            check_finite(key, num[key])
        frame = as_str("imu_frame", arr["imu_frame"], ndim=0)
        imu_frame = str(frame[()])
    if not base_given:
        num["base_quaternion"] = np.full((T, 4), np.nan)
        num["base_angular_velocity"] = np.full((T, 3), np.nan)
        num["base_linear_velocity"] = np.full((T, 3), np.nan)
    for key in ("base_quaternion", "base_angular_velocity", "base_linear_velocity"):
        if base_given:
            check_finite(key, num[key])
    if "base_position" in num:
        check_finite("base_position", num["base_position"])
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
    for key in DRIVE_TARGET_KEYS:
        if key in num:
            extra[key] = num[key]

    if robot is not None:
        perm = joint_permutation(joint_names, robot, "log")
        for key in ("q", "dq", "tau_motor"):
            num[key] = np.ascontiguousarray(num[key][:, perm])
        for key in DRIVE_TARGET_KEYS:
            if key in extra:
                extra[key] = np.ascontiguousarray(extra[key][:, perm])
        if "truth_tau_int" in truth:
            truth["truth_tau_int"] = np.ascontiguousarray(truth["truth_tau_int"][:, perm])
        joint_names = tuple(robot.joint_names)
        for i, fname in enumerate(ft_frames):
            check_frame(robot, fname, f"F/T frame ft_frames[{i}]")
        if truth_links is not None:
            for i, lname in enumerate(truth_links):
                check_frame(robot, str(lname), f"truth_contact_links[{i}]")
        if imu_frame is not None:
            check_frame(robot, imu_frame, "IMU frame imu_frame")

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
        base_fixed=base_fixed,
    )


def _split_truth_extra(
    arr: Mapping[str, NDArray[Any]], T: int, n: int
) -> tuple[dict[str, NDArray[Any]], dict[str, NDArray[Any]]]:
    """Validate the optional ``truth_*`` keys and keep the other unknown keys as-is."""
    known = set(LOG_KEYS) | {"base_position"} | set(IMU_KEYS) | set(DRIVE_TARGET_KEYS)
    truth: dict[str, NDArray[Any]] = {}
    extra: dict[str, NDArray[Any]] = {}
    m: int | None = None
    if "truth_contact_links" in arr:
        links = as_str("truth_contact_links", arr["truth_contact_links"])
        truth["truth_contact_links"] = links
        m = links.shape[0]
    for key in sorted(arr):
        if key in known or key == "truth_contact_links":
            continue
        a = arr[key]
        if key in _TRUTH_NUMERIC:
            spec = _TRUTH_NUMERIC[key]
            f = as_float(key, a)
            if "m" in spec and m is None:
                m = f.shape[spec.index("m")] if f.ndim == len(spec) else 0
            sizes = {"T": T, "n": n, "m": m if m is not None else 0}
            shape = tuple(sizes[s] if isinstance(s, str) else s for s in spec)
            check_shape(key, f, shape, "(" + ", ".join(str(s) for s in spec) + ")")
            check_finite(key, f)
            truth[key] = f
        elif key.startswith("truth_"):
            truth[key] = a
        else:
            if key == "metadata":
                check_metadata(a)
            extra[key] = a
    return truth, extra


def read_log(path: PathLike, robot: RobotModel | None = None, torques: bool = True) -> RobotLog:
    """Read and validate a robot log ``.npz`` (DESIGN.md "Robot log").

    Args:
        path: the log file.
        robot: if given, joint columns are reordered into ``robot.joint_names`` order (matched
            by name) and F/T frames must be frames of the robot.
        torques: False: ``tau_motor`` may be missing (then NaN), see :func:`log_from_dict`.

    Returns:
        The validated log.

    Raises:
        ContactResidualsError: a one-line message naming the file and the problem.
    """
    data = read_npz(path, "log")
    try:
        return log_from_dict(data, robot, torques)
    except ContactResidualsError as exc:
        raise ContactResidualsError(f"log {path}: {one_line(exc)}") from None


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
            raise ContactResidualsError(f"invalid log for {path}: {one_line(exc)}") from None
    return write_npz(path, data)
