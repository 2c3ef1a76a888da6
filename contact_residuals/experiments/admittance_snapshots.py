"""Offscreen MuJoCo snapshots of the admittance experiment with links coloured by the
residual torque of their joint (the paper's Figs. 5-6 colouring).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.dynamics.model import RobotModel
from contact_residuals.errors import ContactResidualsError

Array = NDArray[np.float64]

__all__ = ["render_effort_snapshots"]


# ---------------------------------------------------------------------------- rendering
_GREY = np.array([0.72, 0.72, 0.76, 1.0], dtype=np.float32)
_RED = np.array([0.95, 0.05, 0.05, 1.0], dtype=np.float32)


def _geom_joint_map(mj: Any) -> NDArray[np.int64]:
    """For each visual geom, the index (robot order) of the joint that moves its body (−1:
    the root)."""
    import mujoco

    model = mj.model
    names = {n: i for i, n in enumerate(mj.robot.joint_names)}
    body_joint = np.full(model.nbody, -1, dtype=np.int64)
    for b in range(1, model.nbody):
        j = -1
        bb = b
        while bb > 0 and j < 0:
            for k in range(model.body_jntnum[bb]):
                jid = model.body_jntadr[bb] + k
                name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, jid)
                if name in names:
                    j = names[name]
            bb = model.body_parentid[bb]
        body_joint[b] = j
    return body_joint[model.geom_bodyid]


def render_effort_snapshots(
    robot: RobotModel,
    log: dict[str, Any],
    residual: Array,
    residual_time: Array,
    times: Sequence[float],
    *,
    effort_max: float | None = None,
    width: int = 300,
    height: int = 400,
    azimuth: float = 120.0,
    elevation: float = -8.0,
    force_scale: float | None = None,
) -> list[NDArray[np.uint8]]:
    """Offscreen snapshots with every link coloured by the effort its joint feels (Figs. 5-6).

    The visual geoms of the bodies a joint moves directly (its child link and the fixed links
    attached to it) go from grey to red in proportion to ``|r_j| / effort_max``; the unknown
    forces are drawn as red arrows ending at their application points. One ``mujoco.Renderer``
    is reused for all frames (``sim.render.render_snapshot`` builds one per image and takes
    no per-geom colours).

    Args:
        robot: the robot.
        log: the simulator log (q, base pose, truth forces).
        residual: (T', n) residual used by the admittance.
        residual_time: (T',) its times.
        times: snapshot instants (s).
        effort_max: |r| mapped to full red (default: the largest |r| of the run).
        width, height: image size per snapshot (pixels).
        azimuth, elevation: camera angles (degrees).
        force_scale: arrow length per newton (m/N); default: 0.3 × the base height for the
            largest force of the run.

    Returns:
        One (height, width, 3) uint8 image per instant.
    """
    # mujoco through the sim package, which sets MUJOCO_GL=egl on a headless machine first
    from contact_residuals.sim import build_mujoco_model
    from contact_residuals.sim.render import mujoco, new_renderer, set_state

    mj = build_mujoco_model(robot, visual=True)
    model = mj.model
    model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
    model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
    data = mujoco.MjData(model)
    gj = _geom_joint_map(mj)
    visual = model.geom_group == 1
    base_rgba = model.geom_rgba.copy()
    res = np.abs(np.asarray(residual, dtype=float))
    rt = np.asarray(residual_time, dtype=float)
    scale = float(effort_max) if effort_max else float(res.max()) if res.size else 1.0
    scale = scale if scale > 0 else 1.0
    t_log = np.asarray(log["time"], dtype=float)
    links = [str(x) for x in np.asarray(log.get("truth_contact_links", []))]
    points = np.asarray(log.get("truth_contact_points_local", np.zeros((0, 3))), dtype=float)
    fw = np.asarray(log.get("truth_contact_forces_world", np.zeros((len(t_log), 0, 3))))
    bodies = [mj.body_id(link) for link in links]
    z0 = float(log["base_position"][0][2])
    if force_scale is None:
        fmax = float(np.linalg.norm(fw, axis=-1).max()) if fw.size else 0.0
        force_scale = 0.3 * z0 / fmax if fmax > 0 else 0.0
    model.vis.headlight.ambient[:] = 0.35
    model.vis.headlight.diffuse[:] = 0.55
    try:
        renderer = new_renderer(model, height, width)
    except Exception as exc:  # no GL backend
        msg = " ".join(str(exc).split())
        raise ContactResidualsError(f"cannot render offscreen (try MUJOCO_GL=egl): {msg}") from None
    images = []
    try:
        opt = mujoco.MjvOption()
        opt.geomgroup[:] = 0
        opt.geomgroup[0] = opt.geomgroup[1] = opt.geomgroup[3] = 1
        for t in times:
            k = int(np.clip(np.searchsorted(t_log, t - 1e-9), 0, len(t_log) - 1))
            set_state(mj, data, log["q"][k], log["base_position"][k], log["base_quaternion"][k])
            if rt.size:
                kr = int(np.clip(np.searchsorted(rt, t - 1e-9), 0, len(rt) - 1))
                w = np.clip(res[kr] / scale, 0.0, 1.0)
            else:
                w = np.zeros(robot.n)
            wg = np.where(gj >= 0, w[np.maximum(gj, 0)], 0.0)[:, None].astype(np.float32)
            rgba = (1.0 - wg) * _GREY + wg * _RED
            model.geom_rgba[visual] = rgba[visual]
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_FREE
            base = data.xpos[mj.root_body]
            cam.lookat[:] = [base[0], base[1], 0.6 * z0]
            cam.distance = 2.7 * max(0.4, z0)
            cam.azimuth = azimuth
            cam.elevation = elevation
            renderer.update_scene(data, camera=cam, scene_option=opt)
            scene = renderer.scene
            for i, body in enumerate(bodies):
                f = fw[k, i] if fw.ndim == 3 and fw.shape[1] > i else np.zeros(3)
                if np.linalg.norm(f) < 1e-6 or scene.ngeom >= scene.maxgeom:
                    continue
                p = data.xpos[body] + data.xmat[body].reshape(3, 3) @ points[i]
                geom = scene.geoms[scene.ngeom]
                mujoco.mjv_initGeom(
                    geom,
                    mujoco.mjtGeom.mjGEOM_ARROW,
                    np.zeros(3),
                    np.zeros(3),
                    np.zeros(9),
                    np.array([0.9, 0.0, 0.0, 1.0], dtype=np.float32),
                )
                mujoco.mjv_connector(
                    geom, mujoco.mjtGeom.mjGEOM_ARROW, 0.02 * z0, p - force_scale * f, p
                )
                scene.ngeom += 1
            images.append(renderer.render().copy())
    finally:
        renderer.close()
        model.geom_rgba[:] = base_rgba
    return images
