"""Rigid-body layer: spatial algebra (eq. 1-3), the robot model (URDF → kinematic tree),
its state, compiled kernels, the floating-base terms (Alg. 1-2, eq. 9, 13), the O(n)
momentum products (eq. 11, 16) and the virtual-joint model (8).

The bottom layer: it imports nothing else of the package but :mod:`contact_residuals.errors`.
"""

from contact_residuals.dynamics.floating_base import (
    GRAVITY,
    FloatingBaseTerms,
    base_wrench_of_point_force,
    floating_base_terms,
    floating_jacobian_transpose,
    gravity_in_base,
)
from contact_residuals.dynamics.model import CollisionGeometry, Frame, RobotModel, load_robot
from contact_residuals.dynamics.robot_files import list_robots
from contact_residuals.dynamics.state import RobotState
from contact_residuals.dynamics.virtual_model import (
    FixedBaseTerms,
    VirtualJointModel,
    fixed_base_terms,
    virtual_joint_model,
)

__all__ = [
    "GRAVITY",
    "CollisionGeometry",
    "FixedBaseTerms",
    "FloatingBaseTerms",
    "Frame",
    "RobotModel",
    "RobotState",
    "VirtualJointModel",
    "base_wrench_of_point_force",
    "fixed_base_terms",
    "floating_base_terms",
    "floating_jacobian_transpose",
    "gravity_in_base",
    "list_robots",
    "load_robot",
    "virtual_joint_model",
]
