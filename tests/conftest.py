"""Shared fixtures: bundled robots are loaded once per session."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

import contact_residuals as cr  # noqa: E402

_ROBOTS: dict[str, cr.RobotModel] = {}


def robot_named(name: str) -> cr.RobotModel:
    if name not in _ROBOTS:
        _ROBOTS[name] = cr.load_robot(name)
    return _ROBOTS[name]


@pytest.fixture(scope="session")
def talos() -> cr.RobotModel:
    return robot_named("talos")


def standing_state(robot: cr.RobotModel) -> cr.RobotState:
    """The robot at rest in its reference posture, base at the world origin, level."""
    return cr.RobotState(
        robot.reference_posture(),
        np.zeros(robot.n),
        np.array([0, 0, 0, 1.0]),
        np.zeros(3),
        np.zeros(3),
    )
