"""The demo report (``contact-residuals demo``, ``make demo``): the paper's Figs. 3, 4, 7, 8.

:func:`run_demo` simulates the bundled ``shoulder-sine`` scenario (paper §II-C: a sinusoidal
force on the right shoulder of a standing humanoid), runs the three residuals on the log
(K_int = K_ext = 50 s⁻¹) and writes into one folder:

* ``fig3_classical.png`` — classical residual (eq. 7 on the virtual-joint model 8) vs truth;
* ``fig4_internal.png`` — internal residual (eq. 11) vs truth;
* ``fig7_external.png`` — external residual (eq. 16) vs the total unknown wrench in F0;
* ``fig8_force.png`` — single-contact force by eq. 19 vs the applied force;
* ``snapshot.png`` — the robot at the peak force, applied and estimated forces as arrows;
* ``metrics.json`` and ``index.html`` (all figures and the metrics, relative image paths).

Every comparison is against the ground truth passed through the residuals' own first-order
filter ṙ = K (truth − r) (:mod:`contact_residuals.reference_filter`), computed here without
the observers.

Section protocol (for extensions such as Fig. 9 localization or Figs. 5-6 admittance): the
report is a list of *sections*, functions ``section(ctx: ReportContext) -> dict`` returning::

    {"figures": [(filename, caption), ...],   # PNGs the section wrote into ctx.out_dir
     "metrics": {...},                        # JSON-serializable, stored under the name
     "title": "...", "text": "..."}           # optional, shown in index.html

The built-in sections are :data:`BUILTIN_SECTIONS`. After them, every module named in
:data:`OPTIONAL_SECTIONS` that defines ``report_section(ctx)`` is called the same way (a
missing module or function is skipped silently); its figures go into ``index.html`` and its
metrics into ``metrics.json["sections"][name]``. An optional section that raises becomes a
warning and ``{"error": ...}`` metrics; the environment variable
``CONTACT_RESIDUALS_REPORT_SECTIONS`` (comma-separated names, empty for none) restricts which
optional sections run (e.g. a fast CI demo).
"""

from __future__ import annotations

import contextlib
import html
import importlib
import json
import math
import os
import sys
import time as _time
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_residuals.errors import ContactResidualsError
from contact_residuals.io import atomic_output
from contact_residuals.reference_filter import first_order_filter, reference_hold_of

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from contact_residuals.io import RobotLog
    from contact_residuals.model import RobotModel
    from contact_residuals.sim.scenario import Scenario

__all__ = [
    "BUILTIN_SECTIONS",
    "DEMO_ROBOTS",
    "DemoRobot",
    "OPTIONAL_SECTIONS",
    "ReportContext",
    "Section",
    "demo_scenario",
    "relative_rms_error",
    "run_demo",
]

Array = NDArray[np.float64]

#: The bundled scenario the demo runs (written for Talos).
DEMO_SCENARIO = "shoulder-sine"
#: Mass (kg) of the robot the scenario's force amplitude was chosen for (Talos reduced).
REFERENCE_MASS = 90.27
#: Residual gains of the demo (1/s), as in the paper's figures.
DEMO_GAIN = 50.0
#: The shortest ``duration`` accepted: the force must act for a while (it starts at 1 s).
MIN_FORCE_TIME = 0.5


@dataclass(frozen=True)
class DemoRobot:
    """How the demo applies the shoulder force to one robot and which joints it plots.

    Attributes:
        link: the shoulder link the force acts on (force at the link frame's origin).
        knees: the left and right knee pitch joints (Figs. 3, 4).
        chest_yaw: the chest (torso) yaw joint (Figs. 3, 4).
        force_scale: factor on the scenario's force amplitude (tuned for Talos); ``None``
            means the robot's mass over :data:`REFERENCE_MASS`.
        note: why the scale differs from the mass ratio, if it does.
        label: the robot's name in titles.
    """

    link: str
    knees: tuple[str, str]
    chest_yaw: str
    force_scale: float | None = None
    note: str = ""
    label: str = ""


#: The robots the demo knows. The force is scaled by mass; G1 stands on short feet (the
#: mass-scaled 15 N tips it over at 0.5 Hz), so it gets 10 N.
DEMO_ROBOTS: dict[str, DemoRobot] = {
    "talos": DemoRobot(
        "arm_right_1_link",
        ("leg_left_4_joint", "leg_right_4_joint"),
        "torso_1_joint",
        label="TALOS",
    ),
    "g1": DemoRobot(
        "right_shoulder_pitch_link",
        ("left_knee_joint", "right_knee_joint"),
        "waist_yaw_joint",
        force_scale=0.25,
        note="mass ratio 0.37 tips G1 over (short feet); 0.25 keeps both feet flat",
        label="Unitree G1",
    ),
    "icub": DemoRobot("r_shoulder_1", ("l_knee", "r_knee"), "torso_yaw", label="iCub"),
    "romeo": DemoRobot(
        "RShoulderPitchLink", ("LKneePitch", "RKneePitch"), "TrunkYaw", label="Romeo"
    ),
}

#: Virtual joints of the classical model (8), in ``r_classical`` order, with their units.
VIRTUAL_JOINTS = (
    ("x", "N"),
    ("y", "N"),
    ("z", "N"),
    ("yaw", "N·m"),
    ("pitch", "N·m"),
    ("roll", "N·m"),
)

#: Margins of the time-series figures (legends sit right of the axes; no layout engine: the
#: constrained layout costs about a second per figure).
_GRID: dict[str, float] = {
    "left": 0.075,
    "right": 0.80,
    "top": 0.92,
    "bottom": 0.06,
    "hspace": 0.38,
}
ESTIMATE_STYLE: dict[str, Any] = {"linestyle": "-", "linewidth": 2.0, "alpha": 0.85}
TRUTH_STYLE: dict[str, Any] = {"linestyle": "--", "linewidth": 1.3}
ERROR_COLOR = "#c0392b"
APPLIED_RGBA = (0.90, 0.15, 0.10, 1.0)
ESTIMATED_RGBA = (0.10, 0.45, 0.95, 1.0)
#: Height (m) above the contact point at which the snapshot draws the estimated force.
SNAPSHOT_LIFT = 0.06


# ============================================================================ context
@dataclass
class ReportContext:
    """Everything a report section needs (built once by :func:`run_demo`).

    Attributes:
        robot: the robot model.
        robot_name: the bundled robot name (``"talos"``, ``"g1"``...).
        scenario: the simulated scenario (after the robot substitution and ``duration``).
        log: the simulated log, with ground truth (``log.truth``).
        estimate: :func:`~contact_residuals.estimation.estimate_log` output (``r_int``,
            ``r_ext_force``, ``r_ext_moment``, ``r_classical``).
        out_dir: the output folder (exists); sections write their PNGs there.
        progress: whether progress bars are wanted.
        duration: the ``duration`` asked for (``None``: the scenario's own).
        setup: the robot's :class:`DemoRobot` entry.
        gain_internal: K_int (1/s).
        gain_external: K_ext (1/s).
        reference_hold: the inter-sample model of the truth for the reference filter.
        timings: wall times so far (s), by phase.
        cache: free space for sections to share intermediate results.
    """

    robot: RobotModel
    robot_name: str
    scenario: Scenario
    log: RobotLog
    estimate: dict[str, NDArray[Any]]
    out_dir: Path
    progress: bool
    duration: float | None
    setup: DemoRobot
    gain_internal: float = DEMO_GAIN
    gain_external: float = DEMO_GAIN
    reference_hold: str = "linear"
    timings: dict[str, float] = field(default_factory=dict)
    cache: dict[str, Any] = field(default_factory=dict)

    @property
    def label(self) -> str:
        """The robot's name for titles."""
        return self.setup.label or self.robot_name

    @property
    def time(self) -> Array:
        """(T,) sample times, s."""
        return self.log.time

    def reference(self, x: ArrayLike, gain: float | ArrayLike | None = None) -> Array:
        """Truth as a residual sees it: ``x`` through ṙ = K (x − r) (default K = K_int).

        Args:
            x: (T, ...) truth samples.
            gain: K (1/s), scalar or one per channel of the last axis.
        """
        K = self.gain_internal if gain is None else gain
        return first_order_filter(x, K, self.log.time, hold=self.reference_hold)

    def world_R_base(self) -> Array:
        """(T, 3, 3) world_R_base from the log's quaternions (x, y, z, w)."""
        if "world_R_base" not in self.cache:
            self.cache["world_R_base"] = quaternions_to_rotations(self.log.base_quaternion)
        return self.cache["world_R_base"]  # type: ignore[no-any-return]

    def joint(self, name: str) -> int:
        """Column of joint ``name`` in the joint arrays."""
        return self.log.joint_names.index(name)

    def save_figure(self, fig: Figure, filename: str, dpi: int = 110) -> str:
        """Write a matplotlib figure atomically into :attr:`out_dir` and close it.

        Returns:
            ``filename`` (for the section's ``figures`` list).
        """
        import matplotlib.pyplot as plt

        try:
            with atomic_output(self.out_dir / filename) as tmp:
                fig.savefig(tmp, dpi=dpi, format="png", pil_kwargs={"compress_level": 3})
        finally:
            plt.close(fig)
        return filename


#: A report section: ``section(ctx) -> {"figures": [(file, caption)], "metrics": {...}}``.
Section = Callable[[ReportContext], Mapping[str, Any]]


# ============================================================================ helpers
def quaternions_to_rotations(quat_xyzw: ArrayLike) -> Array:
    """(T, 3, 3) rotation matrices from (T, 4) unit quaternions (x, y, z, w)."""
    q = np.asarray(quat_xyzw, dtype=float)
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    R = np.empty((q.shape[0], 3, 3))
    R[:, 0, 0] = 1 - 2 * (y * y + z * z)
    R[:, 0, 1] = 2 * (x * y - z * w)
    R[:, 0, 2] = 2 * (x * z + y * w)
    R[:, 1, 0] = 2 * (x * y + z * w)
    R[:, 1, 1] = 1 - 2 * (x * x + z * z)
    R[:, 1, 2] = 2 * (y * z - x * w)
    R[:, 2, 0] = 2 * (x * z - y * w)
    R[:, 2, 1] = 2 * (y * z + x * w)
    R[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def relative_rms_error(estimate: ArrayLike, truth: ArrayLike) -> float | None:
    """‖e‖_rms / ‖truth‖_rms over all samples and channels (``None`` when the truth is 0)."""
    e = np.asarray(estimate, dtype=float) - np.asarray(truth, dtype=float)
    den = float(np.sqrt(np.sum(np.asarray(truth, dtype=float) ** 2)))
    if not math.isfinite(den) or den == 0.0:
        return None
    return float(np.sqrt(np.sum(e**2))) / den


def _rms(x: ArrayLike) -> float:
    a = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(a**2))) if a.size else 0.0


def _channel_errors(est: Array, ref: Array, names: Sequence[str], unit: str) -> dict[str, Any]:
    """Per-channel relative and absolute RMS errors."""
    return {
        name: {
            "relative_error": relative_rms_error(est[:, i], ref[:, i]),
            f"rms_error_{unit}": _rms(est[:, i] - ref[:, i]),
            f"rms_truth_{unit}": _rms(ref[:, i]),
        }
        for i, name in enumerate(names)
    }


def _json_safe(value: Any) -> Any:
    """Plain JSON types; NaN and infinities become ``None``."""
    if isinstance(value, Mapping):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return _json_safe(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, Path):
        return str(value)
    if value is None or isinstance(value, str):
        return value
    return str(value)


def _write_text(path: Path, text: str) -> None:
    with atomic_output(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def _pct(value: float | None) -> str:
    if value is None:
        return "n/a"
    p = 100.0 * value
    if p >= 10:
        return f"{p:.0f} %"
    if p >= 0.1:
        return f"{p:.2f} %"
    return f"{p:.2g} %"


# ============================================================================ plotting
def _pyplot() -> Any:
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
    plt = _pyplot()
    t = ctx.time
    rc = np.asarray(ctx.estimate["r_classical"], dtype=float)
    virt, joints = rc[:, :6], rc[:, 6:]
    ref = _truth_int_ref(ctx)
    knees, knee_names, chest, chest_name = _knee_chest(ctx)
    rel = relative_rms_error(joints, ref)
    err = np.linalg.norm(joints - ref, axis=1)

    fig = plt.figure(figsize=(11, 11))
    gs = fig.add_gridspec(4, 2, **_GRID, wspace=0.22)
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
        f"error norm over all {ctx.robot.n} joints: relative RMS error {_pct(rel)}", fontsize=10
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
        "joints": _channel_errors(joints[:, cols], ref[:, cols], names, "Nm"),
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
    plt = _pyplot()
    t = ctx.time
    r = np.asarray(ctx.estimate["r_int"], dtype=float)
    ref = _truth_int_ref(ctx)
    knees, knee_names, chest, chest_name = _knee_chest(ctx)
    rel = relative_rms_error(r, ref)
    err = np.linalg.norm(r - ref, axis=1)

    fig, axes = plt.subplots(3, 1, figsize=(11, 8.5), sharex=True, gridspec_kw=_GRID)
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
        f"error norm over all {ctx.robot.n} joints: relative RMS error {_pct(rel)}", fontsize=10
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
        "joints": _channel_errors(r[:, cols], ref[:, cols], names, "Nm"),
        "max_abs_error_Nm": float(np.max(np.abs(r - ref))),
    }
    caption = (
        "Fig. 4: internal residual (eq. 11): knee pitches (top) and chest yaw (middle), estimate "
        "(solid) vs the filtered truth τ̂_c,real (dashed); error norm over all joints (bottom)."
    )
    return {"title": "Internal residual (Fig. 4)", "figures": [(name, caption)], "metrics": metrics}


def section_external(ctx: ReportContext) -> dict[str, Any]:
    """Fig. 7: the external residual (eq. 16) against the total unknown wrench in F0."""
    plt = _pyplot()
    t = ctx.time
    est = np.hstack([ctx.estimate["r_ext_moment"], ctx.estimate["r_ext_force"]]).astype(float)
    truth = np.hstack(
        [ctx.log.truth["truth_ext_moment_base"], ctx.log.truth["truth_ext_force_base"]]
    )
    ref = ctx.reference(truth, ctx.gain_external)
    rel = relative_rms_error(est, ref)
    e_m = np.linalg.norm(est[:, :3] - ref[:, :3], axis=1)
    e_f = np.linalg.norm(est[:, 3:] - ref[:, 3:], axis=1)

    fig, axes = plt.subplots(3, 1, figsize=(11, 8.5), sharex=True, gridspec_kw=_GRID)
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
    axes[2].set_title(f"error norms: relative RMS error of the wrench {_pct(rel)}", fontsize=10)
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
            **_channel_errors(est[:, :3], ref[:, :3], labels[:3], "Nm"),
            **_channel_errors(est[:, 3:], ref[:, 3:], labels[3:], "N"),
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
    plt = _pyplot()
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
        gridspec_kw={"height_ratios": [1.6, 1.0], **_GRID},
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
    axes[1].set_title(f"error norm: relative RMS error {_pct(rel)}", fontsize=10)
    _force_window(axes, ctx)
    fig.suptitle(
        f"Fig. 8 — {ctx.label}: a single contact force is the rotated force part of r_ext (eq. 19)",
        fontsize=12,
    )
    name = ctx.save_figure(fig, "fig8_force.png")
    metrics = {
        "relative_error": rel,
        "components": _channel_errors(est, ref, ["x", "y", "z"], "N"),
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

    plt = _pyplot()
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


#: The demo's own sections, in report order: (name, function).
BUILTIN_SECTIONS: tuple[tuple[str, Section], ...] = (
    ("classical", section_classical),
    ("internal", section_internal),
    ("external", section_external),
    ("force", section_force),
    ("snapshot", section_snapshot),
)

#: Sections run after all others (they initialize EGL, after which forking is unsafe).
RUN_LAST = frozenset({"snapshot"})

#: Optional sections: (name, module); ``module.report_section(ctx)`` is called if it exists.
OPTIONAL_SECTIONS: tuple[tuple[str, str], ...] = (
    ("localization", "contact_residuals.localization"),
    ("control", "contact_residuals.control"),
)


#: Environment variable restricting the optional sections run by the demo: a comma-separated
#: list of names (``"localization"``), empty for none; unset runs every one that exists.
SECTIONS_ENV = "CONTACT_RESIDUALS_REPORT_SECTIONS"


def _optional_sections() -> list[tuple[str, Section]]:
    """The optional sections that exist (and that :data:`SECTIONS_ENV` allows)."""
    wanted = os.environ.get(SECTIONS_ENV)
    allowed = None if wanted is None else {w.strip() for w in wanted.split(",") if w.strip()}
    found: list[tuple[str, Section]] = []
    for name, module in OPTIONAL_SECTIONS:
        if allowed is not None and name not in allowed:
            continue
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name and (module == exc.name or module.startswith(exc.name + ".")):
                continue  # the module does not exist (yet)
            raise
        fn = getattr(mod, "report_section", None)
        if callable(fn):
            found.append((name, fn))
    return found


def _prefetch_optional(
    sections: list[tuple[str, Section]], robot: Any, out_dir: Path, duration: float | None
) -> dict[str, Any]:
    """Call ``report_prefetch(robot, out_dir, duration)`` of the optional sections that have
    one (it starts background work and returns a handle that ``report_section`` finds in
    ``ctx.cache["prefetched"][name]``); failures only lose the head start."""
    handles: dict[str, Any] = {}
    for name, fn in sections:
        mod = importlib.import_module(fn.__module__)
        pre = getattr(mod, "report_prefetch", None)
        if callable(pre):
            try:
                handles[name] = pre(robot, out_dir, duration)
            except Exception as exc:
                msg = " ".join(f"{type(exc).__name__}: {exc}".split())
                warnings.warn(f"report section {name!r}: prefetch failed: {msg}", stacklevel=2)
    return handles


def _run_optional(name: str, fn: Section, ctx: ReportContext) -> Mapping[str, Any]:
    """Run an optional section; its failure becomes a warning and an error entry."""
    try:
        res = fn(ctx)
        if not isinstance(res, Mapping):
            raise TypeError(f"returned {type(res).__name__}, not a dict")
    except Exception as exc:  # an extension's bug must not cost the whole report
        msg = " ".join(f"{type(exc).__name__}: {exc}".split())
        warnings.warn(f"report section {name!r} failed: {msg}", stacklevel=2)
        return {
            "title": f"{name} (failed)",
            "text": f"This section raised {msg}",
            "figures": [],
            "metrics": {"error": msg},
        }
    return res


# ============================================================================ the demo
def _demo_setup(robot_name: str) -> tuple[str, DemoRobot]:
    key = robot_name.lower()
    if key not in DEMO_ROBOTS:
        raise ContactResidualsError(
            f"the demo has no shoulder setup for robot {robot_name!r}; "
            f"supported: {', '.join(sorted(DEMO_ROBOTS))}"
        )
    return key, DEMO_ROBOTS[key]


def demo_scenario(robot: RobotModel, setup: DemoRobot, duration: float | None) -> Scenario:
    """The ``shoulder-sine`` scenario moved to ``robot`` (link, force scale) and shortened.

    Args:
        robot: the robot model.
        setup: its demo entry (:data:`DEMO_ROBOTS`).
        duration: simulated time (s), or ``None`` for the scenario's 10 s.

    Raises:
        ContactResidualsError: unknown link, or a duration that leaves the force out.
    """
    from contact_residuals.sim.scenario import load_scenario

    sc = load_scenario(DEMO_SCENARIO, check_robot=False)
    if setup.link not in robot.link_names:
        raise ContactResidualsError(f"demo link {setup.link!r} is not a link of {robot.name}")
    scale = (
        setup.force_scale if setup.force_scale is not None else robot.total_mass / REFERENCE_MASS
    )
    forces = tuple(
        replace(
            f,
            link=setup.link,
            profile=replace(
                f.profile, vector=f.profile.vector * scale, offset=f.profile.offset * scale
            ),
        )
        for f in sc.forces
    )
    start = min((f.profile.start for f in sc.forces), default=0.0)
    if duration is not None:
        if not math.isfinite(duration) or duration < start + MIN_FORCE_TIME:
            raise ContactResidualsError(
                f"--duration must be at least {start + MIN_FORCE_TIME:g} s: the demo force starts "
                f"at {start:g} s (got {duration:g} s)"
            )
        sc = sc.with_(duration=float(duration))
    desc = sc.description
    if robot.name != sc.robot:
        desc = (
            f"{robot.name}: the shoulder-sine force ×{scale:.3f} on {setup.link}"
            f" ({setup.note or 'scaled by mass'})"
        )
    return sc.with_(robot=robot.name, forces=forces, description=desc)


def _standing_check(log: RobotLog) -> dict[str, Any]:
    """Did the robot stay up: base height drop, base tilt, both feet loaded."""
    bp = log.base_position
    R = quaternions_to_rotations(log.base_quaternion)
    cos_tilt = np.clip(np.einsum("ti,i->t", R[:, :, 2], R[0, :, 2]), -1.0, 1.0)
    tilt = float(np.degrees(np.max(np.arccos(cos_tilt))))
    drop = float(bp[0, 2] - np.min(bp[:, 2])) if bp is not None else 0.0
    foot = np.linalg.norm(log.ft_force, axis=2)  # (T, k)
    min_foot = float(np.min(foot)) if foot.size else 0.0
    ok = drop < 0.05 and tilt < 10.0 and min_foot > 1.0
    return {
        "ok": bool(ok),
        "base_height_drop_m": drop,
        "max_base_tilt_deg": tilt,
        "min_foot_force_N": min_foot,
    }


class _Phases:
    """A progress bar over the demo's phases (tqdm on stderr) plus their wall times."""

    def __init__(self, names: Sequence[str], enabled: bool) -> None:
        from tqdm import tqdm

        self.bar = tqdm(
            total=len(names),
            desc="demo",
            unit="phase",
            file=sys.stderr,
            disable=not enabled,
            leave=True,
            bar_format="{desc}: {n_fmt}/{total_fmt} |{bar}| {elapsed} {postfix}",
        )
        self.timings: dict[str, float] = {}

    @contextlib.contextmanager
    def phase(self, name: str) -> Iterator[None]:
        self.bar.set_postfix_str(name, refresh=True)
        t0 = _time.perf_counter()
        try:
            yield
        finally:
            self.timings[name] = _time.perf_counter() - t0
            self.bar.update(1)

    def note(self, text: str) -> None:
        self.bar.set_postfix_str(text, refresh=False)

    def close(self) -> None:
        self.bar.set_postfix_str("done", refresh=False)
        self.bar.close()


def _summary_rows(results: Mapping[str, Mapping[str, Any]]) -> list[tuple[str, str, float | None]]:
    """(key, label, relative error) of the built-in comparisons."""
    rows = [
        ("r_int", "internal residual r_int vs τ_c,real (eq. 11)", "internal"),
        ("r_ext", "external residual r_ext vs total wrench (eq. 16)", "external"),
        ("force_eq19", "single-contact force, eq. 19", "force"),
        ("r_classical_joints", "classical residual, joints, vs τ_c,real (eq. 7)", "classical"),
    ]
    out = []
    for key, label, sec in rows:
        m = results.get(sec, {}).get("metrics", {})
        out.append((key, label, m.get("relative_error")))
    return out


def _print_summary(
    metrics: Mapping[str, Any], rows: Sequence[tuple[str, str, float | None]]
) -> None:
    w = max(len(label) for _, label, _ in rows)
    st = metrics["standing"]
    tm = metrics["timings"]
    lines = [
        f"contact-residuals demo: {metrics['robot']}, {metrics['scenario']} "
        f"({metrics['duration_s']:g} s, {metrics['samples']} samples), "
        f"K_int = K_ext = {metrics['gains']['internal']:g} 1/s",
        f"  {'comparison (vs filtered truth)':<{w}}  relative RMS error",
        *(f"  {label:<{w}}  {_pct(v)}" for _, label, v in rows),
        f"  robot standing: {'yes' if st['ok'] else 'NO'} (base drop "
        f"{1000 * st['base_height_drop_m']:.1f} mm, tilt {st['max_base_tilt_deg']:.2f}°)",
        f"  time: simulation {tm['simulation_s']:.1f} s, estimation {tm['estimation_s']:.1f} s, "
        f"figures {tm['figures_s']:.1f} s, total {tm['total_s']:.1f} s",
    ]
    print("\n".join(lines), flush=True)


def _flatten(d: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.extend(_flatten(v, key + "."))
        else:
            out.append((key, v))
    return out


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list):
        if all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            return "[" + ", ".join(f"{x:.4g}" for x in v) + "]"
        return ", ".join(str(x) for x in v)
    return "—" if v is None else str(v)


def _html(
    metrics: Mapping[str, Any],
    sections: Sequence[tuple[str, Mapping[str, Any]]],
    rows: Sequence[tuple[str, str, float | None]],
) -> str:
    esc = html.escape
    st = metrics["standing"]
    tm = metrics["timings"]
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>contact_residuals demo — {esc(metrics['robot'])}</title>",
        "<style>body{font-family:system-ui,sans-serif;max-width:1150px;margin:2em auto;"
        "padding:0 1em;color:#222}table{border-collapse:collapse;margin:.5em 0 1.5em}"
        "td,th{border:1px solid #ccc;padding:.25em .6em;text-align:left;font-size:.92em}"
        "th{background:#f2f2f2}td.num{text-align:right;font-variant-numeric:tabular-nums}"
        "figure{margin:1em 0 2em}img{max-width:100%;border:1px solid #ddd}"
        "figcaption{font-size:.92em;color:#444;margin-top:.3em}details{margin-bottom:1.5em}"
        "</style></head><body>",
        "<h1>Residual-based contact estimation for humanoids — demo</h1>",
        "<p>Flacco, Paolillo &amp; Kheddar (2016), <i>Residual-based contacts estimation for "
        f"humanoid robots</i>. Robot <b>{esc(metrics['robot'])}</b>, scenario "
        f"<b>{esc(metrics['scenario'])}</b> ({esc(metrics.get('description', ''))}), "
        f"{metrics['duration_s']:g} s at {1000 * metrics['dt_s']:g} ms, gains K_int = "
        f"{metrics['gains']['internal']:g} s⁻¹, K_ext = {metrics['gains']['external']:g} s⁻¹. "
        "Every comparison is against the truth passed through the residual's own first-order "
        f"filter (reference hold: {esc(metrics['reference_filter']['hold'])}).</p>",
        "<h2>Summary</h2><table><tr><th>comparison (vs filtered truth)</th>"
        "<th>relative RMS error</th></tr>",
        *(
            f"<tr><td>{esc(label)}</td><td class='num'>{esc(_pct(v))}</td></tr>"
            for _, label, v in rows
        ),
        "</table>",
        f"<p>Robot standing: <b>{'yes' if st['ok'] else 'NO'}</b> (base height drop "
        f"{1000 * st['base_height_drop_m']:.2f} mm, max tilt {st['max_base_tilt_deg']:.2f}°, "
        f"min foot force {st['min_foot_force_N']:.0f} N). Wall time: simulation "
        f"{tm['simulation_s']:.1f} s, estimation {tm['estimation_s']:.1f} s, figures "
        f"{tm['figures_s']:.1f} s, total {tm['total_s']:.1f} s.</p>",
    ]
    for name, res in sections:
        parts.append(f"<h2>{esc(str(res.get('title') or name))}</h2>")
        if res.get("text"):
            parts.append(f"<p>{esc(str(res['text']))}</p>")
        for fname, caption in res.get("figures", []):
            parts.append(
                f'<figure><img src="{esc(str(fname))}" alt="{esc(str(fname))}">'
                f"<figcaption>{esc(str(caption))}</figcaption></figure>"
            )
        flat = _flatten(res.get("metrics", {}))
        if flat:
            parts.append(f"<details><summary>metrics: {esc(name)}</summary><table>")
            parts.extend(
                f"<tr><td>{esc(k)}</td><td class='num'>{esc(_fmt(v))}</td></tr>" for k, v in flat
            )
            parts.append("</table></details>")
    parts.append("<h2>All metrics</h2><p><a href='metrics.json'>metrics.json</a></p>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def run_demo(
    robot: str = "talos",
    out_dir: Path | str = "out/demo",
    duration: float | None = None,
    progress: bool = True,
    *,
    optional_sections: bool = True,
) -> dict[str, Any]:
    """Simulate the shoulder-force scenario, estimate, and write the report.

    Args:
        robot: a robot of :data:`DEMO_ROBOTS` (``talos``, ``g1``, ``icub``, ``romeo``).
        out_dir: output folder (created).
        duration: simulated time (s; default the scenario's 10 s); at least 1.5 s, since the
            force starts at 1 s.
        progress: show a progress bar over the phases (stderr).
        optional_sections: also run the :data:`OPTIONAL_SECTIONS` that exist. One that
            raises is reported (a warning, ``{"error": ...}`` as its metrics) and the report
            goes on; the built-in sections' errors propagate.

    Returns:
        The metrics (the content of ``metrics.json``), with ``out_dir``.

    Raises:
        ContactResidualsError: unknown robot, bad duration, output folder not writable.
    """
    t_start = _time.perf_counter()
    robot_key, setup = _demo_setup(robot)
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ContactResidualsError(f"output {out} exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)

    optional = _optional_sections() if optional_sections else []
    sections: list[tuple[str, Section]] = [*BUILTIN_SECTIONS, *optional]
    ph = _Phases(
        ["setup", "simulation", "estimation", *(n for n, _ in sections), "write"], progress
    )
    try:
        from contact_residuals.estimation import estimate_log
        from contact_residuals.io import log_from_dict
        from contact_residuals.model import load_robot
        from contact_residuals.sim import simulate

        with ph.phase("setup"):
            model = load_robot(robot_key)
            scenario = demo_scenario(model, setup, duration)
            # optional sections may start independent background work now, before this
            # process simulates or renders (forking after an EGL context is unsafe)
            prefetched = _prefetch_optional(optional, model, out, duration)
        with ph.phase("simulation"):
            every = max(1, int(round(0.25 / scenario.dt)))

            def hook(sim: Any, sample: Mapping[str, Any]) -> None:
                if sim.k % every == 0:
                    ph.note(f"simulation t = {float(sample['time']):.2f}/{scenario.duration:g} s")
                    ph.bar.refresh()

            raw = simulate(scenario, robot=model, hook=hook if progress else None)
            log = log_from_dict(raw, model)
        with ph.phase("estimation"):
            estimate = estimate_log(
                model,
                log,
                gain_internal=DEMO_GAIN,
                gain_external=DEMO_GAIN,
                classical=True,
                progress=False,
            )
        ctx = ReportContext(
            robot=model,
            robot_name=robot_key,
            scenario=scenario,
            log=log,
            estimate=estimate,
            out_dir=out,
            progress=progress,
            duration=duration,
            setup=setup,
            reference_hold=reference_hold_of(log.metadata),
            timings=ph.timings,
        )
        ctx.cache["prefetched"] = prefetched
        results: dict[str, Mapping[str, Any]] = {}
        builtin = {n for n, _ in BUILTIN_SECTIONS}
        # Offscreen rendering (EGL) runs last: a process that has an EGL context cannot fork
        # workers safely (they hang), and optional sections may fork (control.run_both).
        order = [s for s in sections if s[0] not in RUN_LAST] + [
            s for s in sections if s[0] in RUN_LAST
        ]
        for name, fn in order:
            with ph.phase(name):
                if name in builtin:
                    res = fn(ctx)
                else:
                    res = _run_optional(name, fn, ctx)
            if not isinstance(res, Mapping):
                raise TypeError(
                    f"report section {name!r} returned {type(res).__name__}, not a dict"
                )
            results[name] = res
        results = {name: results[name] for name, _ in sections}  # report order

        with ph.phase("write"):
            t_write = _time.perf_counter()
            standing = _standing_check(log)
            if not standing["ok"]:
                warnings.warn(
                    f"{robot_key} did not stay standing (tilt {standing['max_base_tilt_deg']:.1f}°,"
                    f" base drop {standing['base_height_drop_m']:.3f} m): the figures are of a "
                    "falling robot",
                    stacklevel=2,
                )
            rows = _summary_rows(results)
            tm = ph.timings
            timings = {
                "setup_s": tm["setup"],
                "simulation_s": tm["simulation"],
                "estimation_s": tm["estimation"],
                "figures_s": sum(tm[n] for n in builtin),
                "sections_s": {n: tm[n] for n, _ in sections},
            }
            f0 = scenario.forces[0].profile if scenario.forces else None
            metrics: dict[str, Any] = {
                "robot": robot_key,
                "robot_mass_kg": model.total_mass,
                "joints": model.n,
                "scenario": DEMO_SCENARIO,
                "description": scenario.description,
                "duration_s": scenario.duration,
                "dt_s": scenario.dt,
                "samples": len(log),
                "force": {
                    "link": setup.link,
                    "amplitude_N": None if f0 is None else f0.vector,
                    "frequency_Hz": None if f0 is None else f0.frequency,
                    "start_s": None if f0 is None else f0.start,
                },
                "gains": {"internal": DEMO_GAIN, "external": DEMO_GAIN, "classical": DEMO_GAIN},
                "reference_filter": {
                    "equation": "dr/dt = K (truth - r), r(0) = 0",
                    "hold": ctx.reference_hold,
                },
                "relative_error": {key: v for key, _, v in rows},
                "standing": standing,
                "timings": timings,
                "sections": {name: res.get("metrics", {}) for name, res in results.items()},
                "figures": [f for res in results.values() for f, _ in res.get("figures", [])],
            }
            metrics["timings"]["total_s"] = _time.perf_counter() - t_start  # as of the HTML
            _write_text(out / "index.html", _html(metrics, list(results.items()), rows))
            metrics["timings"]["write_s"] = _time.perf_counter() - t_write
            metrics["timings"]["total_s"] = _time.perf_counter() - t_start
            text = json.dumps(_json_safe(metrics), indent=2, allow_nan=False)
            _write_text(out / "metrics.json", text + "\n")
    finally:
        ph.close()
    _print_summary(metrics, rows)
    return {**_json_safe(metrics), "out_dir": str(out)}
