"""The demo report's built-in sections: the paper's Figs. 3-4 (classical and internal
residuals), Figs. 7-8 (external residual, contact force of eq. 19) and the MuJoCo snapshot,
each a function ``section(ctx) -> {title, text, figures, metrics}``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.errors import ContactResidualsError
from contact_residuals.experiments.report_context import (
    APPLIED_RGBA,
    ERROR_COLOR,
    ESTIMATE_STYLE,
    ESTIMATED_RGBA,
    GRID_STYLE,
    SNAPSHOT_LIFT,
    TRUTH_STYLE,
    VIRTUAL_JOINTS,
    ReportContext,
    channel_errors,
    percent_text,
    relative_rms_error,
)

if TYPE_CHECKING:
    pass

Array = NDArray[np.float64]

__all__ = [
    "pyplot",
    "section_classical",
    "section_internal",
    "section_external",
    "section_force",
    "section_snapshot",
]


# ============================================================================ plotting
def pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _darker(color: str, factor: float = 0.6) -> tuple[float, float, float]:
    from matplotlib.colors import to_rgb

    r, g, b = to_rgb(color)
    return (r * factor, g * factor, b * factor)


def _colors(k: int) -> list[str]:
    palette = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b"]
    return [palette[i % len(palette)] for i in range(k)]


def _plot_channels(
    ax: Any,
    t: Array,
    est: Array,
    truth: Array | None,
    labels: Sequence[str],
    ylabel: str,
    *,
    truth_label: str = "truth, filtered (dashed)",
    legend_outside: bool = True,
) -> None:
    """Estimate (solid) and truth (dashed, darker shade of the same colour) per channel."""
    from matplotlib.lines import Line2D

    cols = _colors(len(labels))
    for i, c in enumerate(cols):
        ax.plot(t, est[:, i], color=c, **ESTIMATE_STYLE)
        if truth is not None:
            ax.plot(t, truth[:, i], color=_darker(c), **TRUTH_STYLE)
    handles = [
        Line2D([], [], color=c, linewidth=2.5, label=lab)
        for lab, c in zip(labels, cols, strict=True)
    ]
    handles.append(Line2D([], [], color="0.3", label="estimate (solid)", **ESTIMATE_STYLE))
    if truth is not None:
        handles.append(Line2D([], [], color="0.15", label=truth_label, **TRUTH_STYLE))
    if legend_outside:
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    else:
        ax.legend(handles=handles, loc="upper left", fontsize=7, ncol=2, framealpha=0.8)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.margins(x=0)


def _plot_error(
    ax: Any,
    t: Array,
    errors: Sequence[tuple[Array, str, str]],
    scale: Sequence[tuple[Array, str]],
    ylabel: str,
) -> None:
    """Error norms (solid) and the truth's norm (dotted, for scale) on a log axis."""
    peak = max([float(np.max(s)) for s, _ in scale] + [float(np.max(e)) for e, _, _ in errors])
    for s, lab in scale:
        ax.semilogy(t, np.maximum(s, 1e-300), color="0.55", linestyle=":", linewidth=1.5, label=lab)
    for e, lab, c in errors:
        ax.semilogy(t, np.maximum(e, 1e-300), color=c, linewidth=1.4, label=lab)
    if peak > 0:
        # Down to where the errors live (a near-exact estimate sits far below its signal).
        positive = np.concatenate([e[e > 0] for e, _, _ in errors] or [np.zeros(0)])
        low = float(np.percentile(positive, 5)) / 3.0 if positive.size else peak * 1e-6
        ax.set_ylim(max(min(peak * 1e-6, low), peak * 1e-12), peak * 3.0)
    ax.set_ylabel(ylabel)
    ax.set_xlabel("time (s)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax.grid(True, which="major", alpha=0.3)
    ax.margins(x=0)


def _force_window(ax_list: Sequence[Any], ctx: ReportContext) -> None:
    """Shade the time before the force starts (the robot only stands)."""
    starts = [
        f.profile.start if f.profile.kind == "sine" else f.profile.t0 for f in ctx.scenario.forces
    ]
    if not starts:
        return
    t0 = float(min(starts))
    for ax in ax_list:
        ax.axvspan(float(ctx.time[0]), t0, color="0.92", zorder=-10, linewidth=0)


# ============================================================================ sections
def _knee_chest(ctx: ReportContext) -> tuple[list[int], list[str], int, str]:
    s = ctx.setup
    knees = [ctx.joint(j) for j in s.knees]
    return knees, list(s.knees), ctx.joint(s.chest_yaw), s.chest_yaw


def _truth_int_ref(ctx: ReportContext) -> Array:
    if "ref_tau_int" not in ctx.cache:
        ctx.cache["ref_tau_int"] = ctx.reference(ctx.log.truth["truth_tau_int"], ctx.gain_internal)
    return ctx.cache["ref_tau_int"]  # type: ignore[no-any-return]


def section_classical(ctx: ReportContext) -> dict[str, Any]:
    """Fig. 3: the classical residual (eq. 7 on model 8) against the internal truth."""
    plt = pyplot()
    t = ctx.time
    rc = np.asarray(ctx.estimate["r_classical"], dtype=float)
    virt, joints = rc[:, :6], rc[:, 6:]
    ref = _truth_int_ref(ctx)
    knees, knee_names, chest, chest_name = _knee_chest(ctx)
    rel = relative_rms_error(joints, ref)
    err = np.linalg.norm(joints - ref, axis=1)

    fig = plt.figure(figsize=(11, 11))
    gs = fig.add_gridspec(4, 2, **GRID_STYLE, wspace=0.22)
    ax_lin = fig.add_subplot(gs[0, 0])
    ax_rot = fig.add_subplot(gs[0, 1], sharex=ax_lin)
    ax_knee = fig.add_subplot(gs[1, :], sharex=ax_lin)
    ax_chest = fig.add_subplot(gs[2, :], sharex=ax_lin)
    ax_err = fig.add_subplot(gs[3, :], sharex=ax_lin)
    _plot_channels(
        ax_lin,
        t,
        virt[:, :3],
        None,
        ["x", "y", "z"],
        "virtual joint force (N)",
        legend_outside=False,
    )
    ax_lin.set_title(
        "virtual prismatic joints: estimate only\n(no physical truth exists)", fontsize=10
    )
    _plot_channels(
        ax_rot,
        t,
        virt[:, 3:],
        None,
        ["yaw", "pitch", "roll"],
        "virtual joint torque (N·m)",
        legend_outside=False,
    )
    ax_rot.set_title(
        "virtual revolute joints: estimate only\n(no physical truth exists)", fontsize=10
    )
    _plot_channels(ax_knee, t, joints[:, knees], ref[:, knees], knee_names, "torque (N·m)")
    ax_knee.set_title(
        "knee pitch joints: classical residual reads 0, the real torque does not", fontsize=10
    )
    _plot_channels(ax_chest, t, joints[:, [chest]], ref[:, [chest]], [chest_name], "torque (N·m)")
    ax_chest.set_title(
        "chest yaw: classical residual is wrong (contact → FB chain only)", fontsize=10
    )
    _plot_error(
        ax_err,
        t,
        [(err, "‖r_classical,joints − truth‖", ERROR_COLOR)],
        [(np.linalg.norm(ref, axis=1), "‖truth‖ (scale)")],
        "error norm (N·m)",
    )
    ax_err.set_title(
        f"error norm over all {ctx.robot.n} joints: relative RMS error {percent_text(rel)}",
        fontsize=10,
    )
    _force_window([ax_lin, ax_rot, ax_knee, ax_chest, ax_err], ctx)
    fig.suptitle(
        f"Fig. 3 — classical residual on {ctx.label}: the virtual joints absorb the contact,"
        " legs read 0, chest wrong",
        fontsize=12,
    )
    name = ctx.save_figure(fig, "fig3_classical.png")

    names = [*knee_names, chest_name]
    cols = [*knees, chest]
    metrics = {
        "relative_error": rel,
        "joints": channel_errors(joints[:, cols], ref[:, cols], names, "Nm"),
        "knee_peak_abs_estimate_Nm": float(np.max(np.abs(joints[:, knees]))),
        "knee_peak_abs_truth_Nm": float(np.max(np.abs(ref[:, knees]))),
        "virtual_joint_peak_abs": {
            lab: float(np.max(np.abs(virt[:, i]))) for i, (lab, _) in enumerate(VIRTUAL_JOINTS)
        },
    }
    caption = (
        "Fig. 3: classical residual (eq. 7 on the virtual-joint model 8). Top: the 6 virtual "
        "joints (estimate only; their truth is meaningless). Middle: knee pitches and chest yaw, "
        "estimate (solid) vs the filtered internal truth τ̂_c,real (dashed). Bottom: error norm "
        "over all joints."
    )
    return {
        "title": "Classical residual (Fig. 3)",
        "figures": [(name, caption)],
        "metrics": metrics,
    }


def section_internal(ctx: ReportContext) -> dict[str, Any]:
    """Fig. 4: the internal residual (eq. 11) against the internal truth."""
    plt = pyplot()
    t = ctx.time
    r = np.asarray(ctx.estimate["r_int"], dtype=float)
    ref = _truth_int_ref(ctx)
    knees, knee_names, chest, chest_name = _knee_chest(ctx)
    rel = relative_rms_error(r, ref)
    err = np.linalg.norm(r - ref, axis=1)

    fig, axes = plt.subplots(3, 1, figsize=(11, 8.5), sharex=True, gridspec_kw=GRID_STYLE)
    _plot_channels(axes[0], t, r[:, knees], ref[:, knees], knee_names, "torque (N·m)")
    axes[0].set_title(
        "knee pitch joints: the internal residual feels the shoulder force", fontsize=10
    )
    _plot_channels(axes[1], t, r[:, [chest]], ref[:, [chest]], [chest_name], "torque (N·m)")
    axes[1].set_title("chest yaw: correct", fontsize=10)
    _plot_error(
        axes[2],
        t,
        [(err, "‖r_int − truth‖", ERROR_COLOR)],
        [(np.linalg.norm(ref, axis=1), "‖truth‖ (scale)")],
        "error norm (N·m)",
    )
    axes[2].set_title(
        f"error norm over all {ctx.robot.n} joints: relative RMS error {percent_text(rel)}",
        fontsize=10,
    )
    _force_window(axes, ctx)
    fig.suptitle(
        f"Fig. 4 — internal residual on {ctx.label}: every joint's torque due to the contact"
        " is right (legs included)",
        fontsize=12,
    )
    name = ctx.save_figure(fig, "fig4_internal.png")
    names = [*knee_names, chest_name]
    cols = [*knees, chest]
    metrics = {
        "relative_error": rel,
        "joints": channel_errors(r[:, cols], ref[:, cols], names, "Nm"),
        "max_abs_error_Nm": float(np.max(np.abs(r - ref))),
    }
    caption = (
        "Fig. 4: internal residual (eq. 11): knee pitches (top) and chest yaw (middle), estimate "
        "(solid) vs the filtered truth τ̂_c,real (dashed); error norm over all joints (bottom)."
    )
    return {"title": "Internal residual (Fig. 4)", "figures": [(name, caption)], "metrics": metrics}


def section_external(ctx: ReportContext) -> dict[str, Any]:
    """Fig. 7: the external residual (eq. 16) against the total unknown wrench in F0."""
    plt = pyplot()
    t = ctx.time
    est = np.hstack([ctx.estimate["r_ext_moment"], ctx.estimate["r_ext_force"]]).astype(float)
    truth = np.hstack(
        [ctx.log.truth["truth_ext_moment_base"], ctx.log.truth["truth_ext_force_base"]]
    )
    ref = ctx.reference(truth, ctx.gain_external)
    rel = relative_rms_error(est, ref)
    e_m = np.linalg.norm(est[:, :3] - ref[:, :3], axis=1)
    e_f = np.linalg.norm(est[:, 3:] - ref[:, 3:], axis=1)

    fig, axes = plt.subplots(3, 1, figsize=(11, 8.5), sharex=True, gridspec_kw=GRID_STYLE)
    _plot_channels(
        axes[0], t, est[:, :3], ref[:, :3], ["n_x", "n_y", "n_z"], "moment about F0 (N·m)"
    )
    axes[0].set_title("r_ext,m: total external moment, in F0 about its origin", fontsize=10)
    _plot_channels(axes[1], t, est[:, 3:], ref[:, 3:], ["f_x", "f_y", "f_z"], "force in F0 (N)")
    axes[1].set_title("r_ext,f: total external force, in F0", fontsize=10)
    _plot_error(
        axes[2],
        t,
        [(e_m, "‖moment error‖ (N·m)", "#8e44ad"), (e_f, "‖force error‖ (N)", ERROR_COLOR)],
        [
            (np.linalg.norm(ref[:, :3], axis=1), "‖true moment‖ (N·m)"),
            (np.linalg.norm(ref[:, 3:], axis=1), "‖true force‖ (N)"),
        ],
        "error norm (N·m, N)",
    )
    axes[2].set_title(
        f"error norms: relative RMS error of the wrench {percent_text(rel)}", fontsize=10
    )
    _force_window(axes, ctx)
    fig.suptitle(
        f"Fig. 7 — external residual on {ctx.label}: the total unknown wrench on the"
        " floating base is right",
        fontsize=12,
    )
    name = ctx.save_figure(fig, "fig7_external.png")
    labels = ["moment_x", "moment_y", "moment_z", "force_x", "force_y", "force_z"]
    metrics = {
        "relative_error": rel,
        "relative_error_moment": relative_rms_error(est[:, :3], ref[:, :3]),
        "relative_error_force": relative_rms_error(est[:, 3:], ref[:, 3:]),
        "components": {
            **channel_errors(est[:, :3], ref[:, :3], labels[:3], "Nm"),
            **channel_errors(est[:, 3:], ref[:, 3:], labels[3:], "N"),
        },
    }
    caption = (
        "Fig. 7: external residual (eq. 16): moment (top) and force (middle) in F0, estimate "
        "(solid) vs the filtered true total unknown wrench (dashed); error norms (bottom)."
    )
    return {"title": "External residual (Fig. 7)", "figures": [(name, caption)], "metrics": metrics}


def _force_estimate_world(ctx: ReportContext) -> Array:
    """Eq. 19: f = world_R_base · r_ext,f (T, 3)."""
    if "force_world" not in ctx.cache:
        R = ctx.world_R_base()
        ctx.cache["force_world"] = np.einsum(
            "tij,tj->ti", R, np.asarray(ctx.estimate["r_ext_force"], dtype=float)
        )
    return ctx.cache["force_world"]  # type: ignore[no-any-return]


def _applied_force_world(ctx: ReportContext) -> Array:
    """Sum of the true unknown forces, world frame (T, 3) (one contact: that force)."""
    f = np.asarray(ctx.log.truth["truth_contact_forces_world"], dtype=float)
    return f.sum(axis=1) if f.ndim == 3 else f


def section_force(ctx: ReportContext) -> dict[str, Any]:
    """Fig. 8: single-contact force by eq. 19 against the applied force."""
    plt = pyplot()
    t = ctx.time
    est = _force_estimate_world(ctx)
    ref = ctx.reference(_applied_force_world(ctx), ctx.gain_external)
    rel = relative_rms_error(est, ref)
    err = np.linalg.norm(est - ref, axis=1)
    links = [str(x) for x in ctx.log.truth.get("truth_contact_links", [])]

    fig, axes = plt.subplots(
        2,
        1,
        figsize=(11, 6.5),
        sharex=True,
        gridspec_kw={"height_ratios": [1.6, 1.0], **GRID_STYLE},
    )
    _plot_channels(
        axes[0],
        t,
        est,
        ref,
        ["f_x", "f_y", "f_z"],
        "force, world frame (N)",
        truth_label="applied force, filtered (dashed)",
    )
    axes[0].set_title(
        f"force on {', '.join(links) or 'the contact'}: eq. 19 world_R_base · r_ext,f (solid) vs"
        " applied (dashed)",
        fontsize=10,
    )
    _plot_error(
        axes[1],
        t,
        [(err, "‖f_est − f_applied‖", ERROR_COLOR)],
        [(np.linalg.norm(ref, axis=1), "‖f_applied‖ (scale)")],
        "error norm (N)",
    )
    axes[1].set_title(f"error norm: relative RMS error {percent_text(rel)}", fontsize=10)
    _force_window(axes, ctx)
    fig.suptitle(
        f"Fig. 8 — {ctx.label}: a single contact force is the rotated force part of r_ext (eq. 19)",
        fontsize=12,
    )
    name = ctx.save_figure(fig, "fig8_force.png")
    metrics = {
        "relative_error": rel,
        "components": channel_errors(est, ref, ["x", "y", "z"], "N"),
        "peak_applied_force_N": float(np.max(np.linalg.norm(_applied_force_world(ctx), axis=1))),
        "contact_links": links,
    }
    caption = (
        "Fig. 8: force of the single unknown contact by eq. 19 (world_R_base · r_ext,f, solid) "
        "vs the applied force through the same filter (dashed), world frame; error norm (bottom)."
    )
    return {
        "title": "Single-contact force (Fig. 8)",
        "figures": [(name, caption)],
        "metrics": metrics,
    }


def _side_azimuth(force: Array, contact_from_base: Array, oblique: float = 20.0) -> float:
    """Camera azimuth (deg) looking across the force's horizontal direction, from the contact's
    side of the robot (so the arrow is seen full length and not hidden by the body)."""
    d = np.asarray(force[:2], dtype=float)
    if float(np.linalg.norm(d)) < 1e-9:
        return 135.0
    d = d / np.linalg.norm(d)
    side = np.array([-d[1], d[0]])
    if float(np.dot(side, contact_from_base[:2])) < 0:
        side = -side
    forward = -side  # the camera sits on ``side`` and looks back at the robot
    az = math.degrees(math.atan2(forward[1], forward[0]))
    return az + oblique


def section_snapshot(ctx: ReportContext) -> dict[str, Any]:
    """The robot at the peak force, applied and estimated (eq. 19) forces as arrows."""
    applied = _applied_force_world(ctx)
    mags = np.linalg.norm(applied, axis=1)
    if not np.any(mags > 0) or ctx.log.base_position is None:
        return {"figures": [], "metrics": {"rendered": False, "reason": "no force or no pose"}}
    import mujoco

    from contact_residuals.sim.mjmodel import build_mujoco_model
    from contact_residuals.sim.render import render_snapshot, set_state

    k = int(np.argmax(mags))
    f_true = applied[k]
    f_est = _force_estimate_world(ctx)[k]
    log = ctx.log
    base_position = log.base_position
    assert base_position is not None  # checked above
    links = [str(x) for x in log.truth["truth_contact_links"]]
    points = np.asarray(log.truth["truth_contact_points_local"], dtype=float).reshape(-1, 3)
    try:
        mj = build_mujoco_model(ctx.robot, visual=True)
        data = mujoco.MjData(mj.model)
        set_state(mj, data, log.q[k], base_position[k], log.base_quaternion[k])
        b = mj.body_id(links[0])
        p = data.xpos[b] + data.xmat[b].reshape(3, 3) @ points[0]
        peak = float(mags[k])
        scale = 0.5 / peak  # the applied arrow is 50 cm long
        kwargs: dict[str, Any] = {
            "force_scale": scale,
            "width": 900,
            "height": 760,
            "azimuth": _side_azimuth(f_true, p - data.xpos[mj.root_body]),
            "elevation": -10.0,
            "distance": 2.4 * max(0.4, float(data.xpos[mj.root_body][2])),
        }
        # Applied and estimated forces agree to a fraction of a newton: drawn at the same point
        # the arrows would coincide, so the estimate is drawn a little above (same tip x, y).
        lift = np.array([0.0, 0.0, SNAPSHOT_LIFT])
        full = render_snapshot(
            mj,
            log.q[k],
            base_position[k],
            log.base_quaternion[k],
            forces=[(p, f_true), (p + lift, f_est)],
            colors=[APPLIED_RGBA, ESTIMATED_RGBA],
            **kwargs,
        )
    except ContactResidualsError as exc:  # no offscreen GL: the rest of the report stands
        warnings.warn(f"snapshot skipped: {exc}", stacklevel=2)
        return {"figures": [], "metrics": {"rendered": False, "reason": str(exc)}}

    plt = pyplot()
    from matplotlib.patches import Patch

    fig, ax = plt.subplots(figsize=(9, 7.6))
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.01, top=0.95)
    ax.imshow(full)
    ax.set_axis_off()
    err = float(np.linalg.norm(f_est - f_true))
    ax.legend(
        handles=[
            Patch(
                color=APPLIED_RGBA[:3],
                label=f"applied force (truth): {np.linalg.norm(f_true):.1f} N",
            ),
            Patch(
                color=ESTIMATED_RGBA[:3],
                alpha=ESTIMATED_RGBA[3],
                label=(
                    f"estimated, eq. 19: {np.linalg.norm(f_est):.1f} N (|error| {err:.2f} N); "
                    f"drawn {100 * SNAPSHOT_LIFT:.0f} cm above the point"
                ),
            ),
        ],
        loc="lower left",
        fontsize=10,
        framealpha=0.9,
    )
    ax.set_title(
        f"{ctx.label} at t = {ctx.time[k]:.3f} s (peak force) — arrows end at the contact "
        f"point on {links[0]} ({100 * scale:.1f} cm/N)",
        fontsize=10,
    )
    name = ctx.save_figure(fig, "snapshot.png", dpi=100)
    metrics = {
        "rendered": True,
        "time_s": float(ctx.time[k]),
        "contact_point_world_m": p,
        "applied_force_world_N": f_true,
        "estimated_force_world_N": f_est,
        "error_N": err,
    }
    caption = (
        "The robot at the instant of the peak applied force: applied force (red) and its "
        f"estimate by eq. 19 (blue, drawn {100 * SNAPSHOT_LIFT:.0f} cm higher so that the two "
        "do not hide each other), arrows ending at the contact point."
    )
    return {"title": "Snapshot", "figures": [(name, caption)], "metrics": metrics}
