"""A calibrated robot directory (DESIGN.md "Files"): ``robot.urdf`` with the identified
inertial parameters and ``calibration.toml`` with the joint friction, the F/T sensor offsets
and the fit report (written by :mod:`contact_residuals.calibration`).

This module reads what the estimator needs of ``calibration.toml``: friction, offsets and the
``[robot]`` table (name, SRDF, feet); the fit report is for people.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.errors import ContactResidualsError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "CALIBRATED_URDF",
    "CALIBRATION_FILE",
    "CalibrationHeader",
    "RobotCalibration",
    "read_calibration",
    "read_calibration_header",
]

Array = NDArray[np.float64]


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        msg = " ".join(str(exc).split())
        raise ContactResidualsError(f"calibration file {path} cannot be read: {msg}") from None


CALIBRATION_FILE = "calibration.toml"
CALIBRATED_URDF = "robot.urdf"


@dataclass(frozen=True)
class RobotCalibration:
    """Joint friction and F/T offsets of a calibrated robot directory (``calibration.toml``).

    Attributes:
        viscous, coulomb: (n,) friction τ_μ = viscous q̇ + coulomb tanh(q̇ / velocity_scale).
        velocity_scale: rad/s.
        ft_offsets: F/T frame → (force (3,), moment (3,)) offsets in the sensor frame, to be
            subtracted from the measured wrenches.
        path: the file read ('' when built in memory).
        armature: (n,) rotor inertia I_a (kg·m², reflected through the gear), or None: the
            mass matrix is M + diag(I_a), the momentum (M + diag(I_a)) q̇ (fixed base).
        torque_bias: (n,) constant bias of the measured torque (N·m, subtracted), or None.
        drive_gains: (n,) current → torque gains (N·m/A) the calibration logs were read
            with (a record: the log's mapping applies them), or None.
        residual_floor: (n + 6,) what the calibrated model still leaves in contact-free
            residuals, per channel in the estimator's order [r_int (n), r_ext moment (3),
            force (3)] (N·m or N; the fit report's RMS window-mean residual, zero for a
            channel it does not list), or None: detection adds it to the noise.
    """

    viscous: Array
    coulomb: Array
    velocity_scale: float
    ft_offsets: dict[str, tuple[Array, Array]]
    path: str = ""
    armature: Array | None = None
    torque_bias: Array | None = None
    drive_gains: Array | None = None
    residual_floor: Array | None = None


#: the fit report's names of the base channels, in the estimator's r_ext order
BASE_CHANNELS = (
    "base_moment_x", "base_moment_y", "base_moment_z", "base_force_x", "base_force_y",
    "base_force_z",
)  # fmt: skip


def _residual_floor(doc: dict[str, Any], joint_names: tuple[str, ...], path: Path) -> Array | None:
    """``[fit.residual_floor]`` ``after`` in the estimator's channel order (see
    :class:`RobotCalibration`), or None when the file has none."""
    fit = doc.get("fit", {})
    table = fit.get("residual_floor") if isinstance(fit, dict) else None
    if not isinstance(table, dict) or "after" not in table:
        return None
    names, after = table.get("channels", []), table["after"]
    if not (isinstance(names, list) and isinstance(after, list) and len(names) == len(after)):
        raise ContactResidualsError(f"{path}: fit.residual_floor needs as many channels as after")
    n = len(joint_names)
    floor = np.zeros(n + 6)
    for name, v in zip(names, after, strict=True):
        if name in joint_names:
            i = joint_names.index(name)
        elif name in BASE_CHANNELS:
            i = n + BASE_CHANNELS.index(name)
        else:
            raise ContactResidualsError(f"{path}: fit.residual_floor has unknown channel {name!r}")
        x = float(v)
        if not (np.isfinite(x) and x >= 0):
            raise ContactResidualsError(f"{path}: fit.residual_floor must be non-negative")
        floor[i] = x
    return floor


def read_calibration(path: Path, joint_names: tuple[str, ...]) -> RobotCalibration:
    """Parse the friction, F/T offsets and drive train of ``calibration.toml`` and, from the
    fit report, the residual floor the calibrated model leaves."""
    doc = _read_toml(path)

    def vec(x: Any, size: int, where: str) -> Array:
        a = np.asarray(x, dtype=float) if isinstance(x, list) else np.zeros(0)
        if a.shape != (size,) or not np.all(np.isfinite(a)):
            raise ContactResidualsError(f"{path}: {where} must be a list of {size} numbers")
        return a

    n = len(joint_names)
    visc, coul = np.zeros(n), np.zeros(n)
    fr = doc.get("friction", {})
    scale = float(fr.get("velocity_scale", 1e-3)) if isinstance(fr, dict) else 1e-3
    joints = fr.get("joints", {}) if isinstance(fr, dict) else {}
    for jn, v in joints.items() if isinstance(joints, dict) else []:
        if jn not in joint_names:
            raise ContactResidualsError(f"{path}: friction of unknown joint {jn!r}")
        if not isinstance(v, dict):
            raise ContactResidualsError(f"{path}: friction.joints.{jn} must be a table")
        j = joint_names.index(jn)
        visc[j] = float(v.get("viscous", 0.0))
        coul[j] = float(v.get("coulomb", 0.0))
    if np.any(visc < 0) or np.any(coul < 0) or not scale > 0:
        raise ContactResidualsError(f"{path}: friction must be non-negative, velocity_scale > 0")
    offsets: dict[str, tuple[Array, Array]] = {}
    for i, ft in enumerate(doc.get("ft_sensor", [])):
        if not isinstance(ft, dict) or not isinstance(ft.get("frame"), str):
            raise ContactResidualsError(f"{path}: ft_sensor[{i}] needs a 'frame'")
        offsets[ft["frame"]] = (
            vec(ft.get("force_offset"), 3, f"ft_sensor[{i}].force_offset"),
            vec(ft.get("moment_offset"), 3, f"ft_sensor[{i}].moment_offset"),
        )
    drive = doc.get("drive", {})
    drive = drive if isinstance(drive, dict) else {}
    order = drive.get("joints", list(joint_names))
    if list(order) != list(joint_names):
        raise ContactResidualsError(f"{path}: drive.joints must be the robot's joints in order")
    extra: dict[str, Array | None] = {}
    for key in ("armature", "torque_bias", "drive_gains"):
        extra[key] = vec(drive[key], n, f"drive.{key}") if key in drive else None
    arm = extra["armature"]
    if arm is not None and np.any(arm < 0):
        raise ContactResidualsError(f"{path}: drive.armature must be non-negative")
    floor = _residual_floor(doc, tuple(joint_names), path)
    return RobotCalibration(visc, coul, scale, offsets, str(path), **extra, residual_floor=floor)


@dataclass(frozen=True)
class CalibrationHeader:
    """The ``[robot]`` table of ``calibration.toml``: what the calibrated URDF does not say.

    Attributes:
        name: robot name (None: the URDF's).
        srdf: SRDF with named postures, when the file exists.
        feet: the foot frames (any number; empty when unknown).
        foot_kind: ``"sole"`` or ``"point"`` (see :attr:`RobotModel.foot_kind`).
        foot_ft: whether the feet carry F/T sensors.
        base: ``"floating"`` or ``"fixed"`` (a fixed-base arm whose URDF root is a link).
    """

    name: str | None
    srdf: str | None
    feet: tuple[str, ...]
    foot_kind: str = "sole"
    foot_ft: bool = True
    base: str = "floating"


def read_calibration_header(path: Path) -> CalibrationHeader:
    """The ``[robot]`` table of a ``calibration.toml`` (missing entries: defaults)."""
    head = _read_toml(path).get("robot", {})
    head = head if isinstance(head, dict) else {}
    feet = head.get("feet", [])
    srdf = head.get("srdf") or None
    foot_kind = str(head.get("foot_kind", "sole"))
    base = str(head.get("base", "floating"))
    if foot_kind not in ("sole", "point"):
        raise ContactResidualsError(
            f"{path}: [robot] foot_kind must be 'sole' or 'point', got {foot_kind!r}"
        )
    if base not in ("floating", "fixed"):
        raise ContactResidualsError(
            f"{path}: [robot] base must be 'floating' or 'fixed', got {base!r}"
        )
    return CalibrationHeader(
        str(head.get("name", "")) or None,
        str(srdf) if srdf and Path(str(srdf)).is_file() else None,
        tuple(str(f) for f in feet if str(f)) if isinstance(feet, list) else (),
        foot_kind,
        bool(head.get("foot_ft", True)),
        base,
    )
