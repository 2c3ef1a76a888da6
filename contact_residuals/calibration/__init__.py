"""Calibration: refine the robot model from its own contact-free logs (the paper's future work).

Inertial parameters (only the identifiable combinations, physically consistent), joint
viscous + Coulomb friction and F/T sensor offsets are identified jointly from the integrated
momentum equations of the residual observers (no joint accelerations), outlier stretches
(unexpected contacts) are detected and dropped, and the result is written as a calibrated
robot directory that ``load_robot`` / ``--robot CAL_DIR`` accept::

    from contact_residuals.calibration import calibrate, write_calibration
    result = calibrate(robot, [log1, log2], torque_hold="previous")
    write_calibration(result, "cal_dir")
    robot_cal = cr.load_robot("cal_dir")     # observers use its friction and F/T offsets
"""

from contact_residuals.calibration.consistency import (
    inertia_from_params,
    is_physically_consistent,
    log_cholesky_to_params,
    params_from_inertia,
    params_to_log_cholesky,
    pseudo_inertia,
)
from contact_residuals.calibration.identification import (
    CalibrationLog,
    CalibrationResult,
    DroppedInterval,
    calibrate,
)
from contact_residuals.calibration.regressor import (
    PARAM_NAMES,
    WindowSystem,
    generalized_ft_force,
    momentum_regressor,
    window_system,
)
from contact_residuals.calibration.writer import (
    calibrated_urdf,
    calibration_toml,
    write_calibration,
)

__all__ = [
    "PARAM_NAMES",
    "CalibrationLog",
    "CalibrationResult",
    "DroppedInterval",
    "WindowSystem",
    "calibrate",
    "calibrated_urdf",
    "calibration_toml",
    "generalized_ft_force",
    "inertia_from_params",
    "is_physically_consistent",
    "log_cholesky_to_params",
    "momentum_regressor",
    "params_from_inertia",
    "params_to_log_cholesky",
    "pseudo_inertia",
    "window_system",
    "write_calibration",
]
