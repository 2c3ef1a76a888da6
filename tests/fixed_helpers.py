"""Fixed-base arms for tests: the bundled UR10 URDF (example-robot-data) and synthetic logs
whose torques come from Pinocchio's RNEA (independent of the project's dynamics), plus a
drive train (rotor inertia, viscous + Coulomb friction, a torque bias) and an optional
payload welded to a frame."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pinocchio as pin

import contact_residuals as cr
from contact_residuals.dynamics.robot_files import example_robot_data_dir

VSCALE = 0.01


def ur10_urdf() -> Path:
    return example_robot_data_dir() / "ur_description" / "urdf" / "ur10_robot.urdf"


def ur10() -> cr.RobotModel:
    return cr.RobotModel.from_urdf(ur10_urdf(), floating=False)


def trajectory(n: int, duration: float, dt: float, seed: int) -> tuple[np.ndarray, ...]:
    """Sums of sines: time (T,), q, q̇, q̈ (T, n), analytic derivatives."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration + 0.5 * dt, dt)
    amp = rng.uniform(0.2, 0.8, (n, 3))
    w = 2 * np.pi * rng.uniform(0.1, 0.6, (n, 3))
    ph = rng.uniform(0, 2 * np.pi, (n, 3))
    q0 = rng.uniform(-1.0, 1.0, n)
    arg = w[None] * t[:, None, None] + ph[None]
    q = q0 + (amp * np.sin(arg)).sum(2)
    dq = (amp * w * np.cos(arg)).sum(2)
    ddq = -(amp * w**2 * np.sin(arg)).sum(2)
    return t, q, dq, ddq


def pinocchio_model(robot: cr.RobotModel, payload: tuple[str, float, np.ndarray] | None = None):  # type: ignore[no-untyped-def]
    """Pinocchio's model of ``robot`` (same URDF), with ``payload`` = (frame, mass, com in
    the frame) appended to the frame's parent joint as a point-like body."""
    pm = pin.buildModelFromUrdf(str(robot.urdf_path))
    if payload is not None:
        frame, m, c = payload
        fid = pm.getFrameId(frame)
        f = pm.frames[fid]
        pm.appendBodyToJoint(
            f.parentJoint, pin.Inertia(m, np.asarray(c, float), np.zeros((3, 3))), f.placement
        )
    return pm


def synthetic_log(
    robot: cr.RobotModel,
    duration: float = 8.0,
    dt: float = 1e-3,
    seed: int = 0,
    armature: np.ndarray | None = None,
    viscous: np.ndarray | None = None,
    coulomb: np.ndarray | None = None,
    bias: np.ndarray | None = None,
    payload: tuple[str, float, np.ndarray] | None = None,
) -> SimpleNamespace:
    """A contact-free fixed-base log: τ = RNEA(q, q̇, q̈) (Pinocchio, payload included) +
    I_a q̈ + viscous q̇ + coulomb tanh(q̇ / VSCALE) + bias."""
    n = robot.n
    t, q, dq, ddq = trajectory(n, duration, dt, seed)
    pm = pinocchio_model(robot, payload)
    data = pm.createData()
    tau = np.array([pin.rnea(pm, data, q[k], dq[k], ddq[k]) for k in range(t.size)])
    z = np.zeros(n)
    tau += (z if armature is None else armature) * ddq
    tau += (z if viscous is None else viscous) * dq
    tau += (z if coulomb is None else coulomb) * np.tanh(dq / VSCALE)
    tau += z if bias is None else bias
    T = t.size
    return SimpleNamespace(
        time=t,
        q=q,
        dq=dq,
        ddq=ddq,
        tau_motor=tau,
        joint_names=robot.joint_names,
        base_quaternion=np.tile([0.0, 0.0, 0.0, 1.0], (T, 1)),
        base_angular_velocity=np.zeros((T, 3)),
        base_linear_velocity=np.zeros((T, 3)),
        ft_frames=(),
        ft_force=np.zeros((T, 0, 3)),
        ft_moment=np.zeros((T, 0, 3)),
        base_position=None,
    )


def as_log(lg: SimpleNamespace):  # type: ignore[no-untyped-def]
    """The synthetic log as a validated :class:`RobotLog`."""
    from contact_residuals.io.log import log_from_dict

    d = {
        k: getattr(lg, k)
        for k in ("time", "q", "dq", "tau_motor", "base_quaternion", "base_angular_velocity")
    }
    d.update(
        joint_names=np.array(lg.joint_names),
        base_linear_velocity=lg.base_linear_velocity,
        ft_frames=np.zeros(0, dtype="<U1"),
        ft_force=lg.ft_force,
        ft_moment=lg.ft_moment,
    )
    return log_from_dict(d)
