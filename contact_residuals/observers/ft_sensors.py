"""Force/torque sensors at URDF frames (eq. 10, 16): their bodies and the force transforms
body_X*_sensor packed for the observer kernels, and the check of a sample's F/T wrenches.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from contact_residuals.dynamics.model import RobotModel
from contact_residuals.dynamics.spatial import force_transform
from contact_residuals.errors import ContactResidualsError

Array = NDArray[np.float64]

__all__ = ["FTSensors"]


@dataclass(frozen=True)
class FTSensors:
    """Force/torque sensors at URDF frames, as packed arrays for the kernels.

    Attributes:
        frames: URDF frame of each sensor (k,).
        bodies: moving body of each sensor (k,).
        body_X_sensor: force transforms body_X*_sensor, row-major (k, 36).
        force_offset, moment_offset: (k, 3) offsets of a calibrated robot
            (``robot.calibration``), subtracted from the measured wrenches (zeros otherwise).
    """

    frames: tuple[str, ...]
    bodies: NDArray[np.int64]
    body_X_sensor: Array
    force_offset: Array | None = None
    moment_offset: Array | None = None

    @property
    def has_offsets(self) -> bool:
        return self.force_offset is not None and self.moment_offset is not None

    def corrected(self, forces: Array, moments: Array) -> tuple[Array, Array]:
        """Measured wrenches (..., k, 3) minus the sensor offsets (new arrays when offset)."""
        if self.force_offset is None or self.moment_offset is None:
            return forces, moments
        return forces - self.force_offset, moments - self.moment_offset

    @classmethod
    def at(cls, robot: RobotModel, frames: Sequence[str] | str) -> FTSensors:
        if isinstance(frames, str):  # one frame name, not its characters
            frames = [frames]
        frames = list(frames)
        bodies = np.zeros(len(frames), dtype=np.int64)
        X = np.zeros((len(frames), 36))
        for s, name in enumerate(frames):
            fr = robot.frame(name)
            bodies[s] = fr.body
            # body_X*_sensor: E = sensor→body rotation = body_R_sensor, r = body origin in sensor
            E = fr.body_R_frame
            r_sensor_to_body = -fr.body_R_frame.T @ fr.body_p_frame
            X[s] = force_transform(E, r_sensor_to_body).reshape(36)
        cal = robot.calibration
        if cal is not None and any(f in cal.ft_offsets for f in frames):
            zero = (np.zeros(3), np.zeros(3))
            off = [cal.ft_offsets.get(f, zero) for f in frames]
            return cls(
                tuple(frames),
                bodies,
                X,
                np.array([o[0] for o in off], dtype=float).reshape(-1, 3),
                np.array([o[1] for o in off], dtype=float).reshape(-1, 3),
            )
        return cls(tuple(frames), bodies, X)

    @property
    def k(self) -> int:
        return len(self.frames)


def check_ft_wrenches(
    sensors: FTSensors, ft_wrenches: tuple[Array, Array] | None, empty: Array
) -> tuple[Array, Array]:
    if ft_wrenches is None:
        if sensors.k:
            raise ContactResidualsError(f"ft_wrenches required for the {sensors.k} F/T frames")
        return empty, empty
    ftf, ftm = ft_wrenches
    if np.shape(ftf) != (sensors.k, 3) or np.shape(ftm) != (sensors.k, 3):
        raise ContactResidualsError(
            f"ft_wrenches must be two ({sensors.k}, 3) arrays (forces, moments), "
            f"got {np.shape(ftf)} and {np.shape(ftm)}"
        )
    return np.asarray(ftf, dtype=float), np.asarray(ftm, dtype=float)
