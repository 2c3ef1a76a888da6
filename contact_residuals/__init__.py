"""contact_residuals: residual-based contact estimation for floating-base robots.

Implements Flacco, Paolillo & Kheddar, *Residual-based contacts estimation for humanoid
robots* (2016): the floating-base dynamics terms (Alg. 1-2, eq. 9, 13), the classical,
internal and external residuals (eq. 7, 11, 16), contact forces and localization.
"""

from .base_state import BaseStateEstimator, estimate_base_state
from .dynamics import FloatingBaseTerms, floating_base_terms, floating_jacobian_transpose
from .errors import ContactResidualsError
from .forces import classical_contact_forces, contact_forces, single_contact_force
from .localization import ContactLocalizer, Localization, localize_contact
from .model import CollisionGeometry, Frame, RobotModel, list_robots, load_robot
from .observers import (
    ClassicalResidualObserver,
    JointFriction,
    ResidualObserver,
    ResidualOutput,
    run_observers,
)
from .state import RobotState
from .virtual_model import fixed_base_terms, virtual_joint_model

__all__ = [
    "BaseStateEstimator",
    "ClassicalResidualObserver",
    "CollisionGeometry",
    "ContactLocalizer",
    "ContactResidualsError",
    "FloatingBaseTerms",
    "Frame",
    "JointFriction",
    "Localization",
    "ResidualObserver",
    "ResidualOutput",
    "RobotModel",
    "RobotState",
    "classical_contact_forces",
    "contact_forces",
    "estimate_base_state",
    "fixed_base_terms",
    "floating_base_terms",
    "floating_jacobian_transpose",
    "list_robots",
    "load_robot",
    "localize_contact",
    "run_observers",
    "single_contact_force",
    "virtual_joint_model",
]

__version__ = "0.1.0"
