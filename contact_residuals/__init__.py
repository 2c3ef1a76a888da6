"""contact_residuals: residual-based contact estimation for floating-base robots.

The flat public API (``import contact_residuals as cr``); the subpackages are layers,
bottom up: ``dynamics`` → ``observers`` → ``contacts`` → ``control`` → ``pipeline`` →
``experiments`` → ``cli`` (``sim`` and ``io`` beside them; see README "Layout").

Implements Flacco, Paolillo & Kheddar, *Residual-based contacts estimation for humanoid
robots* (2016): the floating-base dynamics terms (Alg. 1-2, eq. 9, 13), the classical,
internal and external residuals (eq. 7, 11, 16), contact forces and localization.
"""

from pathlib import Path

from contact_residuals.numba_cache import configure_numba_cache

__version__ = "0.1.0"

# before any module that imports numba or decorates a kernel: numba's cache directory is
# named by the hash of the kernels' whole source set, so an edited kernel is never stale
configure_numba_cache(Path(__file__).parent, "contact_residuals", __version__)

from contact_residuals.base_state.estimator import BaseStateEstimator, estimate_base_state
from contact_residuals.contacts.forces import (
    classical_contact_forces,
    contact_forces,
    single_contact_force,
)
from contact_residuals.contacts.localizer import ContactLocalizer, localize_contact
from contact_residuals.contacts.results import Localization
from contact_residuals.dynamics.floating_base import (
    FloatingBaseTerms,
    floating_base_terms,
    floating_jacobian_transpose,
)
from contact_residuals.dynamics.model import CollisionGeometry, Frame, RobotModel, load_robot
from contact_residuals.dynamics.robot_files import list_robots
from contact_residuals.dynamics.state import RobotState
from contact_residuals.dynamics.virtual_model import fixed_base_terms, virtual_joint_model
from contact_residuals.errors import ContactResidualsError
from contact_residuals.observers.batch import run_observers
from contact_residuals.observers.classical import ClassicalResidualObserver
from contact_residuals.observers.friction import JointFriction
from contact_residuals.observers.kalman import KalmanResidualObserver
from contact_residuals.observers.noise import SensorNoise, estimate_noise, standard_noise
from contact_residuals.observers.residual import ResidualObserver, ResidualOutput

__all__ = [
    "BaseStateEstimator",
    "ClassicalResidualObserver",
    "CollisionGeometry",
    "ContactLocalizer",
    "ContactResidualsError",
    "FloatingBaseTerms",
    "Frame",
    "JointFriction",
    "KalmanResidualObserver",
    "Localization",
    "ResidualObserver",
    "ResidualOutput",
    "RobotModel",
    "RobotState",
    "SensorNoise",
    "classical_contact_forces",
    "contact_forces",
    "estimate_noise",
    "estimate_base_state",
    "fixed_base_terms",
    "floating_base_terms",
    "floating_jacobian_transpose",
    "list_robots",
    "load_robot",
    "localize_contact",
    "run_observers",
    "single_contact_force",
    "standard_noise",
    "virtual_joint_model",
]
