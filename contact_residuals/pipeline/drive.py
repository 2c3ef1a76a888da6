"""Drive gains on logs: identify them from the logs' controller keys, apply a calibrated
robot's gains to logs whose torques were read from currents.

A log read through a column mapping records the current → torque factors it was read with
(metadata ``csv_columns.tau.scale``). A calibrated robot whose ``[drive]`` table holds
``drive_gains`` other than those gets ``tau_motor`` rescaled by gains / read gains
(:func:`with_drive_gains`); a log that records no factors holds torques and is left as is.
The identification itself is :mod:`contact_residuals.calibration.drive_gains`.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from contact_residuals.calibration.drive_gains import (
    ControllerRecord,
    DriveGainFit,
    identify_drive_gains,
)
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.log import DRIVE_TARGET_KEYS, RobotLog

__all__ = ["log_read_gains", "fit_drive_gains", "rescaled_torques", "with_drive_gains"]

Array = NDArray[np.float64]

#: a calibrated gain more than this factor from the one a log was read with is not a
#: correction of it (identified gains differ from published ones by 10-20 %)
MAX_GAIN_RATIO = 2.0


def _mapping_order(log: RobotLog) -> NDArray[np.int64] | None:
    """Index of each of the log's joints in its column mapping's joint list (metadata
    ``csv_columns.joint_names``; the mapping's order may differ from the robot's), or None."""
    names = log.metadata.get("csv_columns", {}).get("joint_names")
    if not isinstance(names, list) or sorted(names) != sorted(log.joint_names):
        return None
    return np.array([names.index(j) for j in log.joint_names], dtype=np.int64)


def log_read_gains(log: RobotLog) -> Array | None:
    """(n,) in the log's joint order, the current → torque factors its torques were read
    with (its column mapping's ``tau`` scale, metadata ``csv_columns``), or None when the log
    does not say (its torques are torques)."""
    scale = log.metadata.get("csv_columns", {}).get("tau", {}).get("scale")
    order = _mapping_order(log)
    if scale is None or order is None:
        return None
    a = np.asarray(scale, dtype=float)
    ok = a.shape == (log.n,) and np.all(np.isfinite(a)) and np.all(a != 0)
    return a[order] if ok else None


def fit_drive_gains(logs: Sequence[RobotLog], max_spread: float = 0.02) -> DriveGainFit | None:
    """The drive gains of :func:`~contact_residuals.calibration.drive_gains.identify_drive_gains`
    from logs with the controller's keys (``drive_target_current``, ``drive_target_torque``),
    or None when a log lacks them or does not record the gains it was read with.

    Raises:
        ContactResidualsError: logs read with different gains.
    """
    if not logs or not all(all(k in lg.extra for k in DRIVE_TARGET_KEYS) for lg in logs):
        return None
    read = [log_read_gains(lg) for lg in logs]
    if any(g is None for g in read):
        return None
    ref = read[0]
    assert ref is not None
    if not all(g is not None and np.allclose(g, ref, rtol=1e-12) for g in read):
        raise ContactResidualsError(
            "the logs were read with different drive gains (their mappings' tau scale)"
        )
    records = [
        ControllerRecord(
            lg.time,
            lg.dq,
            np.asarray(lg.extra["drive_target_current"], dtype=float),
            np.asarray(lg.extra["drive_target_torque"], dtype=float),
        )
        for lg in logs
    ]
    return identify_drive_gains(logs[0].joint_names, records, ref, max_spread=max_spread)


def rescaled_torques(log: RobotLog, gains: Array) -> RobotLog:
    """The log with ``tau_motor`` read with ``gains`` instead of the gains it records
    (metadata ``csv_columns.tau.scale`` becomes ``gains``, in the mapping's order;
    ``drive_gains`` = {read_with, applied}, in the log's joint order); the log itself when it
    records none or the same.

    Raises:
        ContactResidualsError: gains of the wrong shape or not positive.
    """
    g = np.asarray(gains, dtype=float)
    if g.shape != (log.n,) or not np.all(np.isfinite(g) & (g > 0)):
        raise ContactResidualsError(f"drive gains must be {log.n} positive numbers")
    read = log_read_gains(log)
    if read is None or np.allclose(read, g, rtol=1e-12, atol=0.0):
        return log
    order = _mapping_order(log)
    assert order is not None  # read gains were found through it
    in_mapping_order = np.empty_like(g)
    in_mapping_order[order] = g
    meta = log.metadata
    cols = dict(meta.get("csv_columns", {}))
    cols["tau"] = {**cols.get("tau", {}), "scale": in_mapping_order.tolist()}
    meta = {**meta, "csv_columns": cols, "drive_gains": {"read_with": read.tolist(),
                                                         "applied": g.tolist()}}  # fmt: skip
    extra = {**log.extra, "metadata": np.array(json.dumps(meta))}
    return replace(log, tau_motor=log.tau_motor * (g / read), extra=extra)


def with_drive_gains(robot: RobotModel, log: RobotLog) -> RobotLog:
    """The log with the calibrated robot's drive gains (``[drive] drive_gains``) applied to
    torques read from currents (:func:`rescaled_torques`); other logs and robots unchanged."""
    cal = robot.calibration
    if cal is None or cal.drive_gains is None:
        return log
    read = log_read_gains(log)
    if read is not None:
        ratio = np.asarray(cal.drive_gains, dtype=float) / read
        if not np.all((ratio > 1.0 / MAX_GAIN_RATIO) & (ratio < MAX_GAIN_RATIO)):
            j = int(np.argmax(np.abs(np.log(np.abs(ratio)))))
            raise ContactResidualsError(
                f"the log's torques were read with gain {read[j]:g} on {log.joint_names[j]}, "
                f"the calibrated robot's drive gain is {cal.drive_gains[j]:g}: another "
                "mapping (torques, not currents?) than the calibration's logs"
            )
    return rescaled_torques(log, cal.drive_gains)
