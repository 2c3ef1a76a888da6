"""Batch estimation over a robot log: the residuals of every sample (``estimate`` command).

Produces the DESIGN.md estimate keys: ``time``, ``joint_names``, ``r_int`` (T, n),
``r_ext_force``, ``r_ext_moment`` (T, 3, in F0), ``r_classical`` (T, n + 6) and, with
localization, ``contact_detected``, ``contact_link``, ``contact_point_world``,
``contact_force_world``; with an estimated base state (``base_state="imu"``, or ``"auto"`` on
a log without one) ``base_quaternion``, ``base_angular_velocity``, ``base_linear_velocity``,
``base_position``.
"""

from __future__ import annotations

import dataclasses
import sys
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .base_state import estimate_base_state
from .errors import ContactResidualsError
from .io import RobotLog
from .model import RobotModel
from .observers import ClassicalResidualObserver, JointFriction, ResidualObserver, run_observers

__all__ = ["estimate_log", "run_on_log", "torque_hold_of", "with_base_state", "BASE_STATE_MODES"]

BASE_STATE_MODES = ("auto", "given", "imu")

CHUNK = 2000


def torque_hold_of(log: RobotLog) -> str:
    """How a log's ``tau_motor`` acts between samples, from its metadata.

    A simulator applies each torque over [t_k, t_k+1) and computes the contact forces at
    the start of the step ("previous"); a measured signal is best interpolated ("trapezoid",
    the default when the log says nothing).
    """
    meta = log.metadata
    hold = meta.get("tau_motor_hold")
    if isinstance(hold, str) and hold in ("previous", "trapezoid"):
        return hold
    conv = meta.get("conventions", {})
    text = conv.get("tau_motor", "") if isinstance(conv, dict) else ""
    return "previous" if "zero-order hold" in str(text) else "trapezoid"


def run_on_log(
    observer: ResidualObserver | ClassicalResidualObserver,
    log: RobotLog,
    chunk: int = 0,
    progress: Any = None,
) -> NDArray[np.float64]:
    """:func:`~contact_residuals.observers.run_observers` on the arrays of a robot log."""
    return run_observers(
        observer,
        log.time,
        log.q,
        log.dq,
        log.base_quaternion,
        log.base_angular_velocity,
        log.base_linear_velocity,
        log.tau_motor,
        log.ft_force,
        log.ft_moment,
        base_position=log.base_position,
        chunk=chunk,
        progress=progress,
    )


def with_base_state(
    robot: RobotModel, log: RobotLog, mode: str = "auto"
) -> tuple[RobotLog, dict[str, NDArray[Any]]]:
    """The log with the base state the residuals should use, and the estimated one.

    Args:
        robot: the robot of the log.
        log: the validated log.
        mode: ``"given"`` (the log's base state), ``"imu"`` (estimated by
            :class:`~contact_residuals.base_state.BaseStateEstimator` from the IMU, encoders
            and feet) or ``"auto"`` (estimated when the log has none).

    Returns:
        (log, estimated base keys; empty when the given base state is used).

    Raises:
        ContactResidualsError: unknown mode, no base state and no IMU, or ``given`` without one.
    """
    if mode not in BASE_STATE_MODES:
        raise ContactResidualsError(f"base state must be one of {', '.join(BASE_STATE_MODES)}")
    if mode == "given" or (mode == "auto" and log.base_given):
        if not log.base_given:
            raise ContactResidualsError("the log has no base state (use --base-state imu)")
        return log, {}
    if log.imu_frame is None or log.imu_angular_velocity is None:
        raise ContactResidualsError("the log has no IMU keys: cannot estimate the base state")
    if log.imu_linear_acceleration is None:  # pragma: no cover (io checks them together)
        raise ContactResidualsError("missing key 'imu_linear_acceleration'")
    init_q = log.base_quaternion[0] if log.base_given else None
    init_p = log.base_position[0] if log.base_given and log.base_position is not None else None
    est = estimate_base_state(
        robot, log.time, log.q, log.dq, log.imu_frame, log.imu_angular_velocity,
        log.imu_linear_acceleration, log.ft_frames, log.ft_force,
        initial_quaternion=init_q, initial_position=init_p,
    )  # fmt: skip
    est.pop("stance")
    new = dataclasses.replace(
        log,
        base_quaternion=est["base_quaternion"],
        base_angular_velocity=est["base_angular_velocity"],
        base_linear_velocity=est["base_linear_velocity"],
        base_position=est["base_position"],
        base_given=True,
    )
    return new, est


def _progress_bar(total: int, enabled: bool, desc: str) -> Any:
    from tqdm import tqdm

    return tqdm(
        total=total, desc=desc, unit="sample", file=sys.stderr, disable=not enabled, leave=False
    )


def estimate_log(
    robot: RobotModel,
    log: RobotLog,
    gain_internal: float | ArrayLike = 50.0,
    gain_external: float | ArrayLike = 50.0,
    classical: bool = True,
    localize: bool = False,
    progress: bool = False,
    friction: JointFriction | None = None,
    torque_hold: str | None = None,
    wrench_hold: str | None = None,
    gain_classical: float | ArrayLike | None = None,
    base_state: str = "auto",
) -> dict[str, NDArray[Any]]:
    """Internal, external (and classical) residuals of every sample of a log.

    Args:
        robot: the robot of the log (joints already in robot order, see ``io.read_log``).
        log: the validated log.
        gain_internal: K_int, scalar or (n,).
        gain_external: K_ext, scalar or (6,) ([moment; force] channels).
        classical: also compute the classical residual on the virtual-joint model (8)
            (O(n²) per sample).
        localize: detect and localize a single unknown contact (§VI).
        progress: show a progress bar on stderr.
        friction: optional joint friction model.
        torque_hold: "previous" or "trapezoid"; default from the log's metadata.
        wrench_hold: the same for the F/T wrenches (default: as torque_hold).
        gain_classical: gain of the classical residual (default: gain_internal when it is a
            scalar, else 50).
        base_state: ``"auto"``, ``"given"`` or ``"imu"`` (see :func:`with_base_state`).

    Returns:
        The estimate dictionary (DESIGN.md keys).
    """
    log, base_est = with_base_state(robot, log, base_state)
    hold = torque_hold or torque_hold_of(log)
    dt = log.dt
    T, n = len(log), robot.n
    obs = ResidualObserver(
        robot,
        dt,
        gain_internal,
        gain_external,
        ft_frames=log.ft_frames,
        friction=friction,
        torque_hold=hold,
        wrench_hold=wrench_hold or hold,
    )
    work = T * (2 if classical else 1)
    with _progress_bar(work, progress, "residuals") as bar:
        R = run_on_log(obs, log, chunk=CHUNK, progress=bar.update)
        out: dict[str, NDArray[Any]] = {
            "time": log.time.copy(),
            "joint_names": np.array(robot.joint_names),
            "r_int": R[:, :n],
            "r_ext_moment": R[:, n : n + 3],
            "r_ext_force": R[:, n + 3 :],
        }
        if classical:
            if gain_classical is None:
                g = np.asarray(gain_internal, dtype=float)
                gain_classical = float(g) if g.ndim == 0 else 50.0
            obs_c = ClassicalResidualObserver(
                robot,
                dt,
                gain_classical,
                ft_frames=log.ft_frames,
                friction=friction,
                torque_hold=hold,
                wrench_hold=wrench_hold or hold,
            )
            out["r_classical"] = run_on_log(obs_c, log, chunk=CHUNK // 10, progress=bar.update)
    if localize:
        from . import localization

        out.update(localization.localize_log(robot, log, out, progress=progress))
    out.update(base_est)
    return out
