"""URDF rpy → rotation matrix against Pinocchio's rpyToMatrix (an independent implementation)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from contact_residuals.dynamics.rotations import rpy_to_matrix


def test_rpy_to_matrix_matches_pinocchio() -> None:
    rng = np.random.default_rng(0)
    for rpy in rng.uniform(-np.pi, np.pi, size=(50, 3)):
        np.testing.assert_allclose(rpy_to_matrix(rpy), pin.rpy.rpyToMatrix(rpy), atol=1e-12)
