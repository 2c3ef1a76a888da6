"""contact_residuals: residual-based contact estimation for floating-base robots.

Implements Flacco, Paolillo & Kheddar, *Residual-based contacts estimation for humanoid
robots* (2016): the floating-base dynamics terms (Alg. 1-2, eq. 9, 13), the classical,
internal and external residuals (eq. 7, 11, 16), contact forces and localization.
"""

from .errors import ContactResidualsError
from .model import CollisionGeometry, Frame, RobotModel, list_robots, load_robot
from .state import RobotState

__all__ = [
    "ContactResidualsError",
    "CollisionGeometry",
    "Frame",
    "RobotModel",
    "RobotState",
    "list_robots",
    "load_robot",
]

__version__ = "0.1.0"
