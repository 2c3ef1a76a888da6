"""World poses of every moving body along a trajectory (forward kinematics, §II-A eq. 1).

Vectorized over samples: one pass down the tree (bodies are numbered so that
``parent[i] < i``) with all T samples at once, for visualization and post-processing of
logs. Hot paths use the compiled kernels instead (:mod:`contact_residuals.dynamics.kernels`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_residuals.dynamics.model import JOINT_PRISMATIC, RobotModel
from contact_residuals.errors import ContactResidualsError

Array = NDArray[np.float64]

__all__ = ["quaternions_to_rotations", "body_poses_world"]


def quaternions_to_rotations(quat_xyzw: ArrayLike) -> Array:
    """world_R_base matrices (T, 3, 3) of unit quaternions (T, 4) given as (x, y, z, w)."""
    q = np.asarray(quat_xyzw, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty((*q.shape[:-1], 3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def _axis_rotations(axis: Array, angle: Array) -> Array:
    """Rodrigues: rotations (T, 3, 3) of ``angle`` (T,) about the unit ``axis`` (3,)."""
    a = axis / np.linalg.norm(axis)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3)[None] + s * K[None] + (1.0 - c) * (K @ K)[None]


def body_poses_world(
    robot: RobotModel,
    q: ArrayLike,
    base_quaternion: ArrayLike,
    base_position: ArrayLike | None = None,
) -> tuple[Array, Array]:
    """Poses in the world of every moving body at every sample (eq. 1, composed down the tree).

    Body i's pose in its parent λ(i) is the tree transform ``X_T(i)`` (``λ_R_i0 = X_T_Eᵀ``,
    ``λ_p_i0 = X_T_r``) followed by the joint motion: a rotation of ``q_i`` about the axis
    ``S_i[:3]`` (revolute) or a translation ``q_i S_i[3:]`` (prismatic), in the joint frame.

    Args:
        robot: the model (floating base: body 0 is F0).
        q: (T, n) joint positions, ``robot.joint_names`` order.
        base_quaternion: (T, 4) world_R_base as (x, y, z, w).
        base_position: (T, 3) world position of F0's origin (zeros when None).

    Returns:
        ``world_R_body`` (T, n+1, 3, 3) and ``world_p_body`` (T, n+1, 3).

    Raises:
        ContactResidualsError: shapes that do not match the robot or each other.
    """
    Q = np.asarray(q, dtype=float)
    if Q.ndim != 2 or Q.shape[1] != robot.n:
        raise ContactResidualsError(f"q has shape {Q.shape}, expected (T, {robot.n})")
    T = Q.shape[0]
    quat = np.asarray(base_quaternion, dtype=float)
    if quat.shape != (T, 4):
        raise ContactResidualsError(f"base_quaternion has shape {quat.shape}, expected ({T}, 4)")
    pos = np.zeros((T, 3)) if base_position is None else np.asarray(base_position, dtype=float)
    if pos.shape != (T, 3):
        raise ContactResidualsError(f"base_position has shape {pos.shape}, expected ({T}, 3)")
    nb = robot.n + 1
    world_R_body = np.empty((T, nb, 3, 3))
    world_p_body = np.empty((T, nb, 3))
    world_R_body[:, 0] = quaternions_to_rotations(quat)
    world_p_body[:, 0] = pos
    for i in range(1, nb):
        lam = int(robot.parent[i])
        parent_R_joint = robot.X_T_E[i].T  # λ_R_i0
        if robot.joint_type[i] == JOINT_PRISMATIC:
            joint_R_body = np.broadcast_to(np.eye(3), (T, 3, 3))
            joint_p_body = Q[:, i - 1, None] * robot.S[i, 3:][None, :]
        else:
            joint_R_body = _axis_rotations(robot.S[i, :3], Q[:, i - 1])
            joint_p_body = np.zeros((T, 3))
        parent_R_body = parent_R_joint[None] @ joint_R_body
        parent_p_body = robot.X_T_r[i][None] + joint_p_body @ parent_R_joint.T
        world_R_body[:, i] = world_R_body[:, lam] @ parent_R_body
        world_p_body[:, i] = world_p_body[:, lam] + np.einsum(
            "tab,tb->ta", world_R_body[:, lam], parent_p_body
        )
    return world_R_body, world_p_body
