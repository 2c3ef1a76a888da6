"""Estimate files (DESIGN.md "Files"): validation, reading, atomic writing."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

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

__all__ = ["read_estimate", "write_estimate", "validate_estimate", "ESTIMATE_KEYS"]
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
    out = saveable_arrays(data)
    time = as_float("time", out["time"])
    check_time(time)
    T = time.shape[0]
    names = check_names("joint_names", as_str("joint_names", out["joint_names"]), "joint")
    n = len(names)
    out["time"] = time
    out["joint_names"] = np.array(names, dtype=str) if n else np.zeros(0, dtype="<U1")
    shapes: dict[str, tuple[tuple[int, ...], str]] = {
        "r_int": ((T, n), "(T, n)"),
        "r_ext_force": ((T, 3), "(T, 3)"),
        "r_ext_moment": ((T, 3), "(T, 3)"),
    }
    meta_text = str(np.asarray(out["metadata"])[()]) if "metadata" in out else ""
    fixed = '"base": "fixed"' in meta_text  # DESIGN.md: r_ext not observable (NaN)
    if "r_classical" in out:
        shapes["r_classical"] = ((T, n), "(T, n)") if fixed else ((T, n + 6), "(T, n+6)")
    # the causal residuals of a smoothed (two-sided) estimate, shaped as the smoothed ones
    causal: dict[str, tuple[tuple[int, ...], str]] = {
        "r_int_causal": ((T, n), "(T, n)"),
        "r_ext_force_causal": ((T, 3), "(T, 3)"),
        "r_ext_moment_causal": ((T, 3), "(T, 3)"),
    }
    shapes.update({key: v for key, v in causal.items() if key in out})
    for key, width in ESTIMATE_BASE_KEYS.items():
        if key in out:
            shapes[key] = ((T, width), f"(T, {width})")
    for key, (shape, sym) in shapes.items():
        a = as_float(key, out[key])
        check_shape(key, a, shape, sym)
        nan_ok = key in ESTIMATE_BASE_KEYS or (fixed and key.startswith("r_ext_"))
        check_finite(key, a, names if key == "r_int" else None, allow_nan=nan_ok)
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
        check_shape("contact_detected", det, (T,), "(T,)")
        out["contact_detected"] = det
        link = as_str("contact_link", out["contact_link"])
        check_shape("contact_link", link, (T,), "(T,)")
        out["contact_link"] = link
        for key in ("contact_point_world", "contact_force_world"):
            a = as_float(key, out[key])
            check_shape(key, a, (T, 3), "(T, 3)")
            check_finite(key, a, allow_nan=True)
            out[key] = a
        if robot is not None:
            for lname in sorted(set(str(s) for s in link) - {""}):
                check_frame(robot, lname, "contact_link")
    if "metadata" in out:
        check_metadata(out["metadata"])
    if robot is not None:
        perm = joint_permutation(names, robot, "estimate")
        out["r_int"] = np.ascontiguousarray(out["r_int"][:, perm])
        if "r_int_causal" in out:
            out["r_int_causal"] = np.ascontiguousarray(out["r_int_causal"][:, perm])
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
        raise ContactResidualsError(f"estimate {path}: {one_line(exc)}") from None


def write_estimate(path: PathLike, estimate: Mapping[str, Any]) -> Path:
    """Validate and atomically write an estimate (see :func:`validate_estimate`).

    Raises:
        ContactResidualsError: the estimate is invalid or holds unsaveable values (nothing is
            written).
    """
    try:
        data = validate_estimate(estimate)
    except ContactResidualsError as exc:
        raise ContactResidualsError(f"invalid estimate for {path}: {one_line(exc)}") from None
    return write_npz(path, data)
