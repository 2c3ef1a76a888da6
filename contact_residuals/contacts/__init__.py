"""What the residuals say about the contacts: forces at known points (eq. 15, 19, 20),
detection, the collision geometry and ray casting, single-contact localization (§VI,
eq. 21-22) and two simultaneous contacts.

Uses :mod:`contact_residuals.observers` and :mod:`contact_residuals.dynamics`.
"""

from contact_residuals.contacts.detection import ContactDetector, DetectorConfig
from contact_residuals.contacts.forces import (
    classical_contact_forces,
    contact_forces,
    single_contact_force,
)
from contact_residuals.contacts.localizer import (
    ContactLocalizer,
    contact_localizer,
    localize_contact,
)
from contact_residuals.contacts.log_localization import localize_log
from contact_residuals.contacts.raycast import line_of_action
from contact_residuals.contacts.results import Localization, PairLocalization

__all__ = [
    "ContactDetector",
    "ContactLocalizer",
    "DetectorConfig",
    "Localization",
    "PairLocalization",
    "classical_contact_forces",
    "contact_forces",
    "contact_localizer",
    "line_of_action",
    "localize_contact",
    "localize_log",
    "single_contact_force",
]
