"""A short text report of a loaded robot model, run first on a new robot
(``contact-residuals inspect``): joints and limits, total mass, root link, F/T and IMU
candidate frames, collision meshes found and missing, and the validation warnings kept.
"""

from __future__ import annotations

import math
import re

from contact_residuals.dynamics.model import RobotModel

__all__ = ["model_report"]

# ---------------------------------------------------------------------------- report
FT_NAME = re.compile(
    r"(^|[^a-z])(ft|fts|f_t|force|wrench|forcetorque|force_torque)([^a-z]|$)", re.I
)
IMU_NAME = re.compile(r"imu|inertial_sensor|accelerometer|gyro", re.I)


def _limit(v: float) -> str:
    return "-" if not math.isfinite(v) else f"{v:.4g}"


def model_report(robot: RobotModel) -> str:
    """A short text report of a loaded model (``contact-residuals inspect``).

    Joints and limits, total mass, root link, F/T and IMU candidate frames (by name, and the
    registry's sole frames), collision meshes found and missing, kept validation warnings.

    Args:
        robot: a model built by ``RobotModel.from_urdf`` (validated).
    """
    kinds = {1: "revolute", 2: "prismatic"}
    lines = [
        f"robot {robot.name}: {robot.urdf_path}",
        f"root link (F0): {robot.root_link} ({'floating' if robot.floating else 'fixed'} base); "
        f"{robot.n} moving joints, {len(robot.link_names)} links; "
        f"total mass {robot.total_mass:.4g} kg",
        f"joints ({robot.n}): name, type, lower, upper (rad or m), effort (N m or N), "
        "velocity (rad/s or m/s):",
    ]
    width = max((len(n) for n in robot.joint_names), default=0)
    for i, name in enumerate(robot.joint_names):
        kind = "continuous" if robot.continuous[i + 1] else kinds.get(int(robot.joint_type[i + 1]))
        lines.append(
            f"  {name:{width}s}  {kind:10s} {_limit(robot.lower_limit[i]):>9s} "
            f"{_limit(robot.upper_limit[i]):>9s} {_limit(robot.effort_limit[i]):>9s} "
            f"{_limit(robot.velocity_limit[i]):>9s}"
        )
    frames = [f for f in robot.frames.values() if f.kind in ("link", "fixed_joint")]
    ft = [f.name for f in frames if FT_NAME.search(f.name)]
    soles = [f for f in robot.feet if f]
    lines.append(
        "F/T sensor candidates: "
        + (", ".join(ft) if ft else "none by name")
        + (f"; sole frames (F/T default): {', '.join(soles)}" if soles else "")
    )
    lines.append(
        f"feet: {', '.join(soles) if soles else 'none named'} ({robot.foot_kind}"
        f"{', 3 unknowns each' if robot.foot_kind == 'point' else ', 6 unknowns each'}); "
        + (
            "foot F/T sensors"
            if robot.foot_ft
            else "no foot F/T sensors (ground reactions estimated)"
        )
    )
    imu = [f.name for f in frames if IMU_NAME.search(f.name)]
    lines.append(
        "IMU candidates: "
        + (", ".join(imu) if imu else f"none by name (root link {robot.root_link})")
    )
    meshes = [c for c in robot.collision if c.kind == "mesh"]
    missing = [c for c in meshes if c.mesh_error]
    lines.append(
        f"collision geometry: {len(robot.collision)} elements on "
        f"{len({c.link for c in robot.collision})} links; {len(meshes) - len(missing)} meshes "
        f"found, {len(missing)} missing, {len(robot.collision) - len(meshes)} primitives"
    )
    lines += [f"  missing: {c.mesh_error}" for c in missing]
    if robot.validation_warnings:
        lines.append(f"validation: {len(robot.validation_warnings)} warnings")
        lines += [f"  warning: {w}" for w in robot.validation_warnings]
    else:
        lines.append("validation: no problems")
    return "\n".join(lines)
