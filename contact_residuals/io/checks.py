"""Checks of file contents shared by logs and estimates: dtypes, shapes, finite values,
strictly increasing time, names, metadata, joint order by name and URDF frames.
"""

from __future__ import annotations

import json
import os
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.files import exception_text

__all__ = [
    "as_float",
    "as_str",
    "check_shape",
    "check_finite",
    "check_time",
    "check_names",
    "check_metadata",
    "joint_permutation",
    "check_frame",
]

if TYPE_CHECKING:
    from contact_residuals.dynamics.model import RobotModel

Array = NDArray[np.float64]
StrArray = NDArray[np.str_]
PathLike = str | os.PathLike[str]


def as_float(name: str, a: NDArray[Any]) -> Array:
    """A real numeric array as float64, or an error naming the key."""
    if a.dtype.kind not in "iuf":
        raise ContactResidualsError(f"{name} must be a real numeric array, got dtype {a.dtype}")
    return np.asarray(a, dtype=np.float64)


def as_str(name: str, a: NDArray[Any], ndim: int = 1) -> StrArray:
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


def check_shape(name: str, a: NDArray[Any], expected: tuple[int, ...], symbolic: str) -> None:
    if a.shape != expected:
        raise ContactResidualsError(f"{name} has shape {a.shape}, expected {symbolic} = {expected}")


def check_finite(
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


def check_time(time: Array) -> None:
    if time.ndim != 1:
        raise ContactResidualsError(f"time must be 1-d (T,), got shape {time.shape}")
    if time.shape[0] < 2:
        raise ContactResidualsError(f"a log needs at least 2 samples, got {time.shape[0]}")
    check_finite("time", time)
    d = np.diff(time)
    if np.any(d <= 0):
        i = int(np.argmax(d <= 0)) + 1
        how = "repeated" if d[i - 1] == 0 else "decreasing"
        raise ContactResidualsError(
            f"time is not strictly increasing at sample {i} ({how}: "
            f"t[{i}] = {time[i]:.9g} s after t[{i - 1}] = {time[i - 1]:.9g} s)"
        )


def check_names(name: str, names: StrArray, what: str) -> tuple[str, ...]:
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


def check_metadata(value: NDArray[Any]) -> None:
    text = str(as_str("metadata", value, ndim=0)[()])
    try:
        json.loads(text)
    except json.JSONDecodeError as exc:
        raise ContactResidualsError(f"metadata is not valid JSON: {exception_text(exc)}") from None


def joint_permutation(names: tuple[str, ...], robot: RobotModel, source: str) -> NDArray[Any]:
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


def check_frame(robot: RobotModel, name: str, what: str) -> None:
    if name not in robot.frames:
        raise ContactResidualsError(f"{what} {name!r} is not a frame of robot {robot.name!r}")
