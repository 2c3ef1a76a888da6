"""What every section of the demo report shares: the demo robots and their scenario
settings, the :class:`ReportContext` (log, estimate, filtered truth), error measures, plot
styles and report-text helpers.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_residuals.io.files import atomic_output
from contact_residuals.observers.reference_filter import first_order_filter

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from contact_residuals.dynamics.model import RobotModel
    from contact_residuals.io.log import RobotLog
    from contact_residuals.sim.scenario import Scenario

Array = NDArray[np.float64]

__all__ = ["DEMO_ROBOTS", "DemoRobot", "ReportContext", "Section", "relative_rms_error"]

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
GRID_STYLE: dict[str, float] = {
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
        estimate: :func:`~contact_residuals.pipeline.estimation.estimate_log` output (``r_int``,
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
    """‖e‖rms / ‖truth‖rms over all samples and channels (``None`` when the truth is 0)."""
    e = np.asarray(estimate, dtype=float) - np.asarray(truth, dtype=float)
    den = float(np.sqrt(np.sum(np.asarray(truth, dtype=float) ** 2)))
    if not math.isfinite(den) or den == 0.0:
        return None
    return float(np.sqrt(np.sum(e**2))) / den


def rms(x: ArrayLike) -> float:
    a = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(a**2))) if a.size else 0.0


def channel_errors(est: Array, ref: Array, names: Sequence[str], unit: str) -> dict[str, Any]:
    """Per-channel relative and absolute RMS errors."""
    return {
        name: {
            "relative_error": relative_rms_error(est[:, i], ref[:, i]),
            f"rms_error_{unit}": rms(est[:, i] - ref[:, i]),
            f"rms_truth_{unit}": rms(ref[:, i]),
        }
        for i, name in enumerate(names)
    }


def json_safe(value: Any) -> Any:
    """Plain JSON types; NaN and infinities become ``None``."""
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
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


def write_report_text(path: Path, text: str) -> None:
    with atomic_output(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def percent_text(value: float | None) -> str:
    if value is None:
        return "n/a"
    p = 100.0 * value
    if p >= 10:
        return f"{p:.0f} %"
    if p >= 0.1:
        return f"{p:.2f} %"
    return f"{p:.2g} %"
