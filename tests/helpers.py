"""Small shared test helpers: synthetic logs and estimates (no simulator needed)."""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from contact_residuals.dynamics.model import RobotModel


def make_log(
    robot: RobotModel,
    T: int = 6,
    dt: float = 1e-3,
    ft_frames: tuple[str, ...] | None = None,
    truth: bool = True,
    seed: int = 0,
) -> dict[str, Any]:
    """A valid robot-log dict for ``robot``: zero motion, identity quaternion, F/T at the feet.

    Args:
        robot: the robot (joint names in its order).
        T: number of samples.
        dt: sampling period.
        ft_frames: sensor frames (default: ``robot.feet``).
        truth: include the ``truth_*`` keys (one unknown contact) and a ``metadata`` string.
        seed: for the (arbitrary but finite) torque and wrench values.
    """
    rng = np.random.default_rng(seed)
    n = robot.n
    frames = tuple(robot.feet) if ft_frames is None else ft_frames
    k = len(frames)
    quat = np.zeros((T, 4))
    quat[:, 3] = 1.0
    log: dict[str, Any] = {
        "time": np.arange(T) * dt,
        "joint_names": np.array(robot.joint_names),
        "q": np.zeros((T, n)),
        "dq": np.zeros((T, n)),
        "tau_motor": rng.normal(size=(T, n)),
        "base_position": np.tile([0.0, 0.0, 1.0], (T, 1)),
        "base_quaternion": quat,
        "base_angular_velocity": np.zeros((T, 3)),
        "base_linear_velocity": np.zeros((T, 3)),
        "ft_frames": np.array(frames, dtype=str) if k else np.zeros(0, dtype="<U1"),
        "ft_force": rng.normal(size=(T, k, 3)),
        "ft_moment": rng.normal(size=(T, k, 3)),
    }
    if truth:
        link = robot.link_names[-1]
        log.update(
            {
                "truth_tau_int": rng.normal(size=(T, n)),
                "truth_ext_force_base": rng.normal(size=(T, 3)),
                "truth_ext_moment_base": rng.normal(size=(T, 3)),
                "truth_contact_links": np.array([link]),
                "truth_contact_points_local": np.zeros((1, 3)),
                "truth_contact_forces_world": rng.normal(size=(T, 1, 3)),
                "metadata": np.array(json.dumps({"robot": robot.name, "scenario": "test"})),
            }
        )
    return log


def make_estimate(
    robot: RobotModel, T: int = 6, dt: float = 1e-3, localize: bool = True
) -> dict[str, Any]:
    """A valid estimate dict for ``robot`` (optionally with the localization keys)."""
    rng = np.random.default_rng(1)
    n = robot.n
    est: dict[str, Any] = {
        "time": np.arange(T) * dt,
        "joint_names": np.array(robot.joint_names),
        "r_int": rng.normal(size=(T, n)),
        "r_ext_force": rng.normal(size=(T, 3)),
        "r_ext_moment": rng.normal(size=(T, 3)),
        "r_classical": rng.normal(size=(T, n + 6)),
    }
    if localize:
        detected = np.arange(T) % 2 == 1
        point = np.where(detected[:, None], 0.5, np.nan) * np.ones((T, 3))
        est.update(
            {
                "contact_detected": detected,
                "contact_link": np.where(detected, robot.link_names[-1], ""),
                "contact_point_world": point,
                "contact_force_world": point * 10.0,
            }
        )
    return est
