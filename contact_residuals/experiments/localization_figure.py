"""Fig. 9 of the demo report: single-contact localization (§VI).

The demo's shoulder force acts at a joint origin inside the arm and changes sign, so it is
no surface push; this section simulates its own: a 10-50 N push within 30° of the inward
normal at a random point of the right arm's or the torso's collision surface, held on the
standing robot. At the end of the push the external residual gives the force and its line
of action (eq. 22); the line's entry points into the collision geometry are the candidates;
the one whose J_fbᵀ f matches the internal residual is the contact.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from contact_residuals.contacts.geometry import robot_geometry
from contact_residuals.contacts.localizer import contact_localizer
from contact_residuals.dynamics.state import RobotState

__all__ = ["report_section"]


#: links the illustrative push is drawn on (a push through the arm towards the torso makes
#: a line with several candidates)
PUSH_LINKS = ("arm_right_2_link", "arm_right_3_link", "arm_right_4_link", "torso_2_link")
CALIBRATION_S, HOLD_S = 0.5, 0.8


def _push_log(robot: Any, seed: int = 3) -> tuple[Any, Any, Any]:
    """Simulate one push on the standing robot; return (log, estimate residuals, contact)."""
    from contact_residuals.contacts.sampling import identifiable, sample_surface_contacts
    from contact_residuals.io.log import log_from_dict
    from contact_residuals.observers.residual import ResidualObserver
    from contact_residuals.pipeline.estimation import run_on_log
    from contact_residuals.sim import ForceProfile, ForceSpec, load_scenario, simulate

    locz = contact_localizer(robot)
    base = load_scenario("standing").with_(duration=0.002, robot=robot.name)
    log0 = simulate(base, robot=robot)
    posed0 = locz.pose_arrays(log0["q"][0], log0["base_quaternion"][0], log0["base_position"][0])
    bodies = sorted({robot.frame(lk).body for lk in PUSH_LINKS if lk in robot.frames})
    rng = np.random.default_rng(seed)
    contact = None
    for _ in range(50):
        c = sample_surface_contacts(locz, posed0, rng, 1, bodies=bodies)[0]
        hits = locz.cast_line(posed0, c.point_base, c.force_base)
        if identifiable(locz, posed0, c) and len(set(hits.body[hits.cos < 0].tolist())) >= 2:
            contact = c
            break
    if contact is None:
        contact = sample_surface_contacts(locz, posed0, rng, 1, bodies=bodies)[0]
    f_world = posed0.world_R_base @ contact.force_base
    prof = ForceProfile("step", f_world, np.zeros(3), t0=CALIBRATION_S, stop=np.inf)
    sc = base.with_(
        duration=CALIBRATION_S + HOLD_S, forces=(ForceSpec(contact.link, contact.point_link, prof),)
    )
    log = log_from_dict(simulate(sc, robot=robot), robot)
    obs = ResidualObserver(
        robot, log.dt, 50.0, 50.0, ft_frames=log.ft_frames, torque_hold="previous",
        wrench_hold="previous",
    )  # fmt: skip
    R = run_on_log(obs, log)
    return log, R, contact


def report_section(ctx: Any) -> dict[str, Any]:
    """Fig. 9 and localization metrics (the demo's ``localization`` section)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    robot = ctx.robot
    log, R, contact = _push_log(robot)
    n = robot.n
    k = len(log) - 1
    state = RobotState(
        log.q[k],
        log.dq[k],
        log.base_quaternion[k],
        log.base_angular_velocity[k],
        log.base_linear_velocity[k],
        log.base_position[k],
    )
    locz = contact_localizer(robot)
    loc = locz.localize(state, R[k, :n], R[k, n:])
    posed = locz.pose(state)
    hits = locz.cast_line(posed, loc.line_point_base, loc.line_direction_base)
    fr = robot.frame(contact.link)
    true_F0 = posed.body_p[fr.body] + posed.body_R[fr.body] @ (
        fr.body_p_frame + fr.body_R_frame @ contact.point_link
    )
    true_w = posed.to_world(true_F0)
    f_true = log.truth["truth_contact_forces_world"][k, 0]

    # geometry in the world, subsampled
    geo = robot_geometry(robot)
    cloud = []
    for g in range(geo.n_geometries):
        b = int(geo.geom_body[g])
        V = geo.vertices_body(g)
        V = V[:: max(1, len(V) // 400)]
        V_F0 = V @ posed.body_R[b].T + posed.body_p[b]
        cloud.append(V_F0 @ posed.world_R_base.T + posed.base_position)
    P = np.concatenate(cloud)
    d_w = posed.world_R_base @ loc.line_direction_base
    centre = loc.point_world if loc.localized else posed.to_world(loc.line_point_base)
    seg = np.array([centre - 0.5 * d_w, centre + 0.25 * d_w])
    entries = hits.cos < 0
    cand_w = np.array([posed.to_world(p) for p in hits.points_F0[entries]]).reshape(-1, 3)

    fig = plt.figure(figsize=(12, 6.2))
    for i, (elev, azim) in enumerate([(10, -60), (20, -150)]):
        ax = fig.add_subplot(1, 2, i + 1, projection="3d")
        ax.scatter(P[:, 0], P[:, 1], P[:, 2], s=0.3, c="0.6", alpha=0.35, depthshade=False)
        ax.quiver(*(true_w - 0.01 * f_true), *(0.01 * f_true), color="red", lw=2,
                  label=f"applied force ({np.linalg.norm(f_true):.0f} N)")  # fmt: skip
        ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], "b-", lw=2, label="line of action (eq. 22)")
        if len(cand_w):
            ax.scatter(*cand_w.T, s=30, c="orange", marker="o", depthshade=False,
                       label=f"candidates: entry points ({len(cand_w)})")  # fmt: skip
        if loc.localized:
            ax.scatter(*loc.point_world, s=160, c="green", marker="*", depthshade=False,
                       label=f"chosen ({loc.link})")  # fmt: skip
        ax.scatter(*true_w, s=80, c="red", marker="x", depthshade=False, label="true point")
        mid = true_w if i == 1 else P.mean(axis=0)
        half = 0.25 if i == 1 else 0.55 * float(np.ptp(P, axis=0).max())
        ax.set_xlim(mid[0] - half, mid[0] + half)
        ax.set_ylim(mid[1] - half, mid[1] + half)
        ax.set_zlim(mid[2] - half, mid[2] + half)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.view_init(elev=elev, azim=azim)
        if i == 0:
            ax.legend(loc="upper left", fontsize=8)
    err = float(np.linalg.norm(loc.point_world - true_w)) if loc.localized else float("inf")
    fig.suptitle(
        f"Fig. 9 — {robot.name.upper()}, push on {contact.link}: r_ext gives the force and its "
        f"line, r_int picks the candidate (error {100 * err:.2f} cm, ambiguity "
        f"{loc.ambiguity:.2f})"
    )
    ctx.save_figure(fig, "fig9_localization.png")
    metrics = {
        "push_link": contact.link,
        "push_force_N": float(np.linalg.norm(f_true)),
        "sample_time_s": float(log.time[k]),
        "localized": bool(loc.localized),
        "chosen_link": loc.link,
        "correct_body": bool(loc.body == fr.body),
        "position_error_m": err,
        "force_error_N": float(np.linalg.norm(loc.force_world - f_true)),
        "ambiguity": float(loc.ambiguity),
        "candidates": int(entries.sum()),
        "candidate_bodies": int(len(set(hits.body[entries].tolist()))),
    }
    caption = (
        "Fig. 9: robot collision geometry (grey), the line of action from r_ext, its entry "
        "points (candidates), the point chosen by matching J_fbᵀ f to r_int, and the true point."
    )
    return {
        "title": "Contact localization (Fig. 9, §VI)",
        "figures": [("fig9_localization.png", caption)],
        "metrics": metrics,
    }
