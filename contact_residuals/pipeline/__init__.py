"""A robot log in, an estimate out: runs the observers and the localizer over a
:class:`~contact_residuals.io.log.RobotLog` (the ``estimate`` command).

The one layer of the estimator that knows about logs: it sits above the core
(``dynamics`` … ``control``) and uses :mod:`contact_residuals.io` for the log's type and
metadata; the core never does.
"""

from contact_residuals.pipeline.estimation import estimate_log, run_on_log, torque_hold_of
from contact_residuals.pipeline.options import EstimateOptions

__all__ = ["EstimateOptions", "estimate_log", "run_on_log", "torque_hold_of"]
