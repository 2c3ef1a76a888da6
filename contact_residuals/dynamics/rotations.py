"""URDF rotations: the ``rpy`` attribute of an ``<origin>`` as a rotation matrix (used by the
model parser and the inertia check; the simulator keeps its own, so that its truth stays
independent of the estimator's code)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["rpy_to_matrix"]


def rpy_to_matrix(rpy: NDArray[np.float64]) -> NDArray[np.float64]:
    """URDF roll-pitch-yaw (3,) → parent_R_child = Rz(yaw) · Ry(pitch) · Rx(roll) (3, 3)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return np.asarray(Rz @ Ry @ Rx, dtype=np.float64)
