"""The known payload of a fixed-base robot's log (``payload_frame``): the constant wrench at a
frame fitted to the eq. 7 residual (:mod:`~contact_residuals.calibration.payload`), as the
estimate's ``metadata["payload"]``. The fixed-base estimate itself is
:func:`~contact_residuals.pipeline.estimation.estimate_log`'s (r_ext NaN, metadata
``"base": "fixed"``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.calibration.payload import fit_payload
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.log import RobotLog

__all__ = ["payload_metadata"]


def payload_metadata(
    robot: RobotModel, log: RobotLog, r: NDArray[np.float64], gain: Any, frame: str
) -> dict[str, Any]:
    """``metadata["payload"]`` of an estimate: the payload at ``frame`` fitted to the
    fixed-base residual ``r`` (T, n) of a first-order observer of gain ``gain``."""
    if robot.floating:
        raise ContactResidualsError("--payload-frame needs a fixed-base robot (--fixed-base)")
    est = fit_payload(robot, frame, log.time, log.q, log.dq, r, gain)
    return est.to_metadata()
