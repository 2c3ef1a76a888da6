"""contact_residuals: residual-based contact estimation for floating-base robots.

Implements Flacco, Paolillo & Kheddar, *Residual-based contacts estimation for humanoid
robots* (2016): the floating-base dynamics terms (Alg. 1-2, eq. 9, 13), the classical,
internal and external residuals (eq. 7, 11, 16), contact forces and localization.
"""

from contact_residuals.dynamics import (
    FloatingBaseTerms,
    floating_base_terms,
    floating_jacobian_transpose,
)
from contact_residuals.errors import ContactResidualsError
from contact_residuals.forces import (
    classical_contact_forces,
    contact_forces,
    single_contact_force,
)
from contact_residuals.localization import ContactLocalizer, Localization, localize_contact
from contact_residuals.model import (
    CollisionGeometry,
    Frame,
    RobotModel,
    list_robots,
    load_robot,
)
from contact_residuals.observers import (
    ClassicalResidualObserver,
    JointFriction,
    ResidualObserver,
    ResidualOutput,
    run_observers,
)
from contact_residuals.state import RobotState
from contact_residuals.virtual_model import fixed_base_terms, virtual_joint_model

__all__ = [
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
