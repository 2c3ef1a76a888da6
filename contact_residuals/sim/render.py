"""Offscreen RGB snapshots of a simulated state, with arrows for forces.

Uses ``mujoco.Renderer`` (set ``MUJOCO_GL=egl`` on a headless machine). Visual meshes are those
MuJoCo can read (STL/OBJ: Talos, G1); robots with COLLADA visuals (iCub) show their foot boxes
only.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from contact_residuals.dynamics.model import RobotModel
from contact_residuals.errors import ContactResidualsError
from contact_residuals.sim.mjmodel import MujocoRobot, build_mujoco_model

__all__ = ["render_snapshot", "set_state"]

Array = NDArray[np.float64]


_GL_USED = False


def new_renderer(model: Any, height: int, width: int) -> Any:
    """A ``mujoco.Renderer``, remembering that this process now holds a GL (EGL) context."""
    global _GL_USED
    renderer = mujoco.Renderer(model, height=height, width=width)
    _GL_USED = True
    return renderer


def gl_context_used() -> bool:
    """True once this process has rendered: forking it afterwards can hang the children
    (EGL state is not fork-safe), so parallel work must then run in-process."""
    return _GL_USED


def set_state(
    mj: MujocoRobot,
    data: Any,
    q: Array,
    base_position: Array,
    base_quaternion: Array,
) -> None:
    """Write a configuration (project conventions: quaternion x, y, z, w) and run kinematics."""
    data.qpos[:] = 0.0
    data.qpos[0:3] = base_position
    x, y, z, w = np.asarray(base_quaternion, dtype=float)
    data.qpos[3:7] = [w, x, y, z]
    data.qpos[mj.qpos_adr] = q
    mujoco.mj_kinematics(mj.model, data)


def render_snapshot(
    robot: RobotModel | MujocoRobot,
    q: Array,
    base_position: Array,
    base_quaternion: Array,
    *,
    forces: Sequence[tuple[Array, Array]] = (),
    force_scale: float = 0.01,
    width: int = 640,
    height: int = 480,
    distance: float | None = None,
    azimuth: float = 135.0,
    elevation: float = -15.0,
    colors: Sequence[tuple[float, float, float, float]] | None = None,
) -> NDArray[np.uint8]:
    """Render the robot at a state, with force arrows.

    Args:
        robot: a robot model (a visual MuJoCo model is built) or a MuJoCo model built with
            ``visual=True``.
        q: joint positions (n,), ``robot.joint_names`` order.
        base_position: world position of F0 (3,).
        base_quaternion: world_R_base, (x, y, z, w).
        forces: (world point, world force) pairs drawn as arrows.
        force_scale: arrow length per newton (m/N).
        width, height: image size (pixels).
        distance: camera distance (default: from the robot's size).
        azimuth, elevation: camera angles (degrees).
        colors: RGBA per arrow (default red).

    Returns:
        (height, width, 3) uint8 RGB image.
    """
    mj = robot if isinstance(robot, MujocoRobot) else build_mujoco_model(robot, visual=True)
    model = mj.model
    model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
    model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
    data = mujoco.MjData(model)
    set_state(
        mj,
        data,
        np.asarray(q, dtype=float),
        np.asarray(base_position, dtype=float),
        np.asarray(base_quaternion, dtype=float),
    )
    try:
        renderer = new_renderer(model, height, width)
    except Exception as exc:  # no GL backend
        msg = " ".join(str(exc).split())
        raise ContactResidualsError(f"cannot render offscreen (try MUJOCO_GL=egl): {msg}") from None
    try:
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = data.xpos[mj.root_body] - np.array([0.0, 0.0, 0.2])
        cam.distance = (
            distance if distance is not None else 3.0 * max(0.5, float(data.xpos[mj.root_body][2]))
        )
        cam.azimuth = azimuth
        cam.elevation = elevation
        opt = mujoco.MjvOption()
        opt.geomgroup[:] = 0
        opt.geomgroup[0] = opt.geomgroup[1] = opt.geomgroup[3] = 1
        renderer.update_scene(data, camera=cam, scene_option=opt)
        scene = renderer.scene
        for i, (p, f) in enumerate(forces):
            f = np.asarray(f, dtype=float)
            norm = float(np.linalg.norm(f))
            if norm < 1e-9 or scene.ngeom >= scene.maxgeom:
                continue
            p = np.asarray(p, dtype=float)
            rgba = np.array(colors[i] if colors else (0.9, 0.1, 0.1, 1.0), dtype=np.float32)
            geom = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(
                geom, mujoco.mjtGeom.mjGEOM_ARROW, np.zeros(3), np.zeros(3), np.zeros(9), rgba
            )
            # Arrow ends at the application point: the force pushes on the body there.
            mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_ARROW, 0.015, p - force_scale * f, p)
            scene.ngeom += 1
        return renderer.render().copy()
    finally:
        renderer.close()
