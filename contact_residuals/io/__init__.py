"""Files: robot logs and estimates as ``.npz`` (DESIGN.md "Files"), with validation of
everything a user can get wrong and atomic writes.

Uses :mod:`contact_residuals.dynamics` (model, state) for names and checks; the core never
imports this package.
"""

from contact_residuals.io.estimate import read_estimate, validate_estimate, write_estimate
from contact_residuals.io.files import atomic_output, check_output_path, read_npz, write_npz
from contact_residuals.io.log import RobotLog, log_from_dict, read_log, write_log

__all__ = [
    "RobotLog",
    "atomic_output",
    "check_output_path",
    "log_from_dict",
    "read_estimate",
    "read_log",
    "read_npz",
    "validate_estimate",
    "write_estimate",
    "write_log",
    "write_npz",
]
