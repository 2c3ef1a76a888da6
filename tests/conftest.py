"""Shared fixtures: bundled robots are loaded once per session."""

from __future__ import annotations

import sys
from pathlib import Path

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
