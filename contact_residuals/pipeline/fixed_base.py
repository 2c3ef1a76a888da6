"""The estimate of a fixed-base robot (an arm on its mount): the residual of eq. 7 on the
fixed base, and the known payload (``payload_frame``) fitted to it.

On a fixed base the mount takes the base wrench (``/work/shared`` known-contacts design):
``r_int`` = ``r_classical`` = r (T, n), ``r_ext_force`` / ``r_ext_moment`` are not
observable (NaN), metadata ``"base": "fixed"``. The residual is the first-order momentum
observer of :class:`~contact_residuals.observers.classical.ClassicalResidualObserver` with
the robot's drive train (rotor inertia, torque bias of a calibrated robot).
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.calibration.payload import fit_payload
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.log import RobotLog
from contact_residuals.observers.batch import run_observers
from contact_residuals.observers.classical import ClassicalResidualObserver
from contact_residuals.observers.friction import JointFriction
from contact_residuals.pipeline.options import EstimateOptions

__all__ = ["estimate_fixed_base", "payload_metadata"]


def payload_metadata(
    robot: RobotModel, log: RobotLog, r: NDArray[np.float64], gain: Any, frame: str
) -> dict[str, Any]:
    """``metadata["payload"]`` of an estimate: the payload at ``frame`` fitted to the
    fixed-base residual ``r`` (T, n) of a first-order observer of gain ``gain``."""
    if robot.floating:
        raise ContactResidualsError("--payload-frame needs a fixed-base robot (--fixed-base)")
    est = fit_payload(robot, frame, log.time, log.q, log.dq, r, gain)
    return est.to_metadata()


def estimate_fixed_base(
    robot: RobotModel,
    log: RobotLog,
    opts: EstimateOptions,
    friction: JointFriction | None = None,
    hold: str = "trapezoid",
) -> dict[str, NDArray[Any]]:
    """The estimate dictionary of a fixed-base robot's log (module docstring).

    Raises:
        ContactResidualsError: options that need a floating base (Kalman observers,
            localization, smoothing) or a bad payload frame.
    """
    if opts.observer_kind != "first-order" or opts.localize or opts.two_sided:
        raise ContactResidualsError(
            "on a fixed base this version runs the first-order residual of eq. 7 only "
            "(no --observer kalman, --noise, --smooth or --localize)"
        )
    gain = opts.classical_gain
    obs = ClassicalResidualObserver(
        robot, log.dt, gain, friction=friction, torque_hold=hold,
        wrench_hold=opts.wrench_hold or hold,
    )  # fmt: skip
    r = run_observers(
        obs, log.time, log.q, log.dq, log.base_quaternion, log.base_angular_velocity,
        log.base_linear_velocity, log.tau_motor, log.ft_force, log.ft_moment,
    )  # fmt: skip
    T = len(log)
    # residual noise: the sample-to-sample scatter (a white part), per joint
    noise = np.std(np.diff(r, axis=0), axis=0) / np.sqrt(2.0) if T > 2 else np.zeros(robot.n)
    meta: dict[str, Any] = {
        "observer": "first-order",
        "base": "fixed",
        "gain": np.asarray(gain, dtype=float).tolist(),
        "detection_settle_s": 0.0,
        "options": opts.to_dict(),
        "smoothed": False,
    }
    if opts.payload_frame is not None:
        meta["payload"] = payload_metadata(robot, log, r, gain, opts.payload_frame)
    nan3 = np.full((T, 3), np.nan)
    return {
        "time": log.time.copy(),
        "joint_names": np.array(robot.joint_names),
        "r_int": r.copy(),
        "r_ext_force": nan3,
        "r_ext_moment": nan3.copy(),
        "r_classical": r,
        "residual_noise_std": noise,
        "metadata": np.array(json.dumps(meta)),
    }
