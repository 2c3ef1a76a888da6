"""Joint admittance driven by a residual (paper §IV, eq. 14, Figs. 5-6).

The paper's law is

    q̇_d = K_a τ̂_c,   q_d = q + q̇_d T                                          (14)

with K_a a diagonal gain matrix, T the control period and τ̂_c the estimated joint torques of
the unknown contacts: the classical residual r of the virtual-joint model (eq. 7-8) or the
internal residual r_int (eq. 11). The robot then yields along the torques it feels.

**Which q.** With the measured q, ``q_d = q + q̇_d T`` hands the PD a set-point that is only
``K_a r T`` (≈ 1e-4 rad) away from where the robot already is: the PD loses its position
stiffness, becomes a pure damper, and the joints go wherever the unknown force (and any model
error) pushes them, whatever the residual says. The two residuals would then hardly differ, and
measurement noise on q would enter the set-point directly. :class:`JointAdmittance` therefore
integrates the set-point, ``q_d ← q_d + q̇_d T`` (``reference="integrated"``, the default): the
PD keeps its stiffness around a reference that moves at exactly ``K_a r``, so when the PD tracks
(q ≈ q_d) it is eq. 14, the motion is the one the residual commands, and it stays where it got
to when the force is gone. ``reference="measured"`` is the paper's literal form.

Saturations keep a large push harmless: the commanded velocity per joint (``max_velocity``),
the offset from the nominal posture (``max_offset``) and the URDF limits less a margin.

The closed loop runs through the simulator's step hook (:func:`admittance_hook`): the chosen
observer is updated online from the *measured* sample only, and its residual drives the law.
:func:`run_admittance_experiment` runs the paper's press on the shoulders; :func:`report_section`
produces Figs. 5-6 and the displacement figure for the demo report.
"""

from __future__ import annotations

import math
import os
import time as _time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_residuals.errors import ContactResidualsError
from contact_residuals.model import RobotModel, load_robot
from contact_residuals.observers import ClassicalResidualObserver, ResidualObserver
from contact_residuals.state import RobotState

__all__ = [
    "JointAdmittance",
    "AdmittanceHook",
    "admittance_hook",
    "ADMITTANCE_SETUPS",
    "AdmittanceSetup",
    "press_scenario",
    "joint_chains",
    "admittance_metrics",
    "run_admittance_experiment",
    "render_effort_snapshots",
    "report_section",
]

Array = NDArray[np.float64]

RESIDUALS = ("internal", "classical")


def _per_joint(name: str, value: float | ArrayLike, n: int, *, positive: bool = False) -> Array:
    """A scalar or (n,) parameter as a finite (n,) vector (one-line error otherwise)."""
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise ContactResidualsError(f"{name} must be a scalar or have shape ({n},), got {a.shape}")
    if np.any(np.isnan(a)):
        raise ContactResidualsError(f"{name} contains NaN")
    if positive and np.any(a <= 0):
        raise ContactResidualsError(f"{name} must be > 0")
    if not positive and np.any(a < 0):
        raise ContactResidualsError(f"{name} must be >= 0")
    return a


# ---------------------------------------------------------------------------- the law (eq. 14)
class JointAdmittance:
    """Joint admittance of eq. 14 with velocity, offset and joint-limit saturation.

    Each call of :meth:`command` computes ``q̇_d = sat_v(K_a r)`` and
    ``q_d = sat_q(q_ref + q̇_d T)``, where ``q_ref`` is the previous set-point (integrated,
    default) or the measured q (the paper's literal form), ``sat_v`` clips each joint to
    ``±max_velocity`` and ``sat_q`` clips ``q_d − q_nominal`` to ``±max_offset`` and ``q_d`` to
    ``[lower + limit_margin, upper − limit_margin]`` (widened to contain ``q_nominal`` when the
    nominal posture is itself closer to a limit than the margin).

    Args:
        robot: the robot (joint order and URDF limits).
        gain: K_a, the diagonal of the admittance gain, scalar or (n,), rad/(N·m·s) (m/(N·s)
            for prismatic joints). Zero freezes a joint.
        dt: the control period T (s).
        max_velocity: saturation of |q̇_d| per joint, scalar or (n,), rad/s.
        max_offset: saturation of |q_d − q_nominal| per joint, scalar or (n,), rad.
        q_nominal: the nominal posture (n,) (default: ``robot.reference_posture()``); the
            integrated set-point starts there.
        limit_margin: distance kept from the URDF limits, scalar or (n,), rad.
        deadband: residual magnitude below which a joint is not moved, scalar or (n,), N·m
            (soft: ``sign(r) max(|r| − deadband, 0)``); 0 by default.
        reference: ``"integrated"`` (``q_d ← q_d + q̇_d T``) or ``"measured"``
            (``q_d = q + q̇_d T``, eq. 14 literally); see the module docstring.

    Example:
        >>> adm = JointAdmittance(robot, gain=0.05, dt=1e-3, max_velocity=0.5, max_offset=0.5)
        >>> q_d = adm.command(q, r_int)
    """

    def __init__(
        self,
        robot: RobotModel,
        gain: float | ArrayLike,
        dt: float,
        max_velocity: float | ArrayLike = 0.5,
        max_offset: float | ArrayLike = 0.5,
        q_nominal: ArrayLike | None = None,
        limit_margin: float | ArrayLike = 0.05,
        *,
        deadband: float | ArrayLike = 0.0,
        reference: str = "integrated",
    ) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ContactResidualsError(f"dt must be positive, got {dt}")
        if reference not in ("integrated", "measured"):
            raise ContactResidualsError(
                f"reference must be 'integrated' or 'measured', got {reference!r}"
            )
        n = robot.n
        self.robot = robot
        self.n = n
        self.dt = float(dt)
        self.gain = _per_joint("gain", gain, n)
        self.max_velocity = _per_joint("max_velocity", max_velocity, n)
        self.max_offset = _per_joint("max_offset", max_offset, n)
        self.limit_margin = _per_joint("limit_margin", limit_margin, n)
        self.deadband = _per_joint("deadband", deadband, n)
        self.reference = reference
        q_nom = robot.reference_posture() if q_nominal is None else np.asarray(q_nominal, float)
        if q_nom.shape != (n,) or not np.all(np.isfinite(q_nom)):
            raise ContactResidualsError(f"q_nominal must be a finite vector of shape ({n},)")
        self.q_nominal = q_nom.copy()
        lo = np.asarray(robot.lower_limit, dtype=float) + self.limit_margin
        hi = np.asarray(robot.upper_limit, dtype=float) - self.limit_margin
        lo = np.where(np.isfinite(lo), lo, -np.inf)
        hi = np.where(np.isfinite(hi), hi, np.inf)
        # The nominal posture is always admissible (Talos's half-sitting is within 0.05 rad of
        # some limits): the box never pulls a joint away from it.
        self.lower = np.minimum(np.maximum(lo, self.q_nominal - self.max_offset), self.q_nominal)
        self.upper = np.maximum(np.minimum(hi, self.q_nominal + self.max_offset), self.q_nominal)
        self.q_desired = self.q_nominal.copy()
        self.dq_desired = np.zeros(n)

    def reset(self, q_desired: ArrayLike | None = None) -> None:
        """Restart the integrated set-point at ``q_desired`` (default: the nominal posture)."""
        q0 = self.q_nominal if q_desired is None else np.asarray(q_desired, dtype=float)
        if q0.shape != (self.n,) or not np.all(np.isfinite(q0)):
            raise ContactResidualsError(f"q_desired must be a finite vector of shape ({self.n},)")
        self.q_desired = np.clip(q0, self.lower, self.upper)
        self.dq_desired = np.zeros(self.n)

    def velocity(self, r: ArrayLike) -> Array:
        """The saturated commanded velocity ``q̇_d = sat_v(K_a r)`` (n,) of eq. 14."""
        rv = np.asarray(r, dtype=float)
        if rv.shape != (self.n,) or not np.all(np.isfinite(rv)):
            raise ContactResidualsError(f"residual must be a finite vector of shape ({self.n},)")
        if np.any(self.deadband > 0):
            rv = np.sign(rv) * np.maximum(np.abs(rv) - self.deadband, 0.0)
        return np.clip(self.gain * rv, -self.max_velocity, self.max_velocity)

    def command(self, q: ArrayLike, r: ArrayLike) -> Array:
        """One step of eq. 14: the new PD set-point q_d (n,).

        Args:
            q: measured joint positions (n,) (the reference of ``reference="measured"``).
            r: estimated joint torques of the unknown contacts (n,): r_int or the joint part
                of the classical residual.

        Returns:
            q_d (n,), a copy, within the offset and joint-limit bounds.
        """
        dq_d = self.velocity(r)
        if self.reference == "measured":
            q = np.asarray(q, dtype=float)
            if q.shape != (self.n,) or not np.all(np.isfinite(q)):
                raise ContactResidualsError(f"q must be a finite vector of shape ({self.n},)")
            base = q
        else:
            base = self.q_desired
        self.dq_desired = dq_d
        self.q_desired = np.clip(base + dq_d * self.dt, self.lower, self.upper)
        return self.q_desired.copy()


# ---------------------------------------------------------------------------- simulator hook
class AdmittanceHook:
    """Step hook (``hook(sim, sample) -> q_d``) closing the loop residual → eq. 14 → PD.

    At control step k the simulator's sample holds the measured state at t_k and the motor
    torques and F/T wrenches of the previous interval [t_{k−1}, t_k). The observers' "previous"
    hold mode expects, at the update of sample j, the torques and wrenches held over
    [t_j, t_{j+1}); so the hook updates the observer with the *previous* sample's state and the
    interval's torques and wrenches. The residual is then exactly the one the offline observer
    computes on the log, one control period (1 ms) late. Only measured data reach the observer
    (never the simulator's truth).

    Attributes:
        times: (steps,) time of each residual sample recorded (when ``record``).
        residuals: recorded residual rows (n,) (the joint part for the classical residual).
        q_desired: recorded set-points (n,).
    """

    def __init__(
        self,
        robot: RobotModel,
        admittance: JointAdmittance,
        residual: str = "internal",
        *,
        dt: float | None = None,
        gain_internal: float | ArrayLike = 50.0,
        gain_external: float | ArrayLike = 50.0,
        gain_classical: float | ArrayLike = 50.0,
        start: float = 0.0,
        record: bool = True,
    ) -> None:
        if residual not in RESIDUALS:
            raise ContactResidualsError(
                f"residual must be 'internal' or 'classical', got {residual!r}"
            )
        self.robot = robot
        self.admittance = admittance
        self.residual = residual
        dt = admittance.dt if dt is None else float(dt)
        self._internal: ResidualObserver | None = None
        self._classical: ClassicalResidualObserver | None = None
        self.observer: ResidualObserver | ClassicalResidualObserver
        if residual == "internal":
            self.observer = self._internal = ResidualObserver(
                robot,
                dt,
                gain_internal,
                gain_external,
                ft_frames=robot.feet,
                torque_hold="previous",
                wrench_hold="previous",
            )
        else:
            self.observer = self._classical = ClassicalResidualObserver(
                robot,
                dt,
                gain_classical,
                ft_frames=robot.feet,
                torque_hold="previous",
                wrench_hold="previous",
            )
        self.start = float(start)
        self.record = record
        self.times: list[float] = []
        self.residuals: list[Array] = []
        self.q_desired: list[Array] = []
        self._prev: tuple[RobotState, float] | None = None
        self._started = False

    def reset(self) -> None:
        """Forget the observer's and the recorder's history (the admittance is not reset)."""
        self.observer.reset()
        self.times.clear()
        self.residuals.clear()
        self.q_desired.clear()
        self._prev = None
        self._started = False

    @staticmethod
    def _state(sample: dict[str, Array]) -> RobotState:
        return RobotState(
            sample["q"],
            sample["dq"],
            sample["base_quaternion"],
            sample["base_angular_velocity"],
            sample["base_linear_velocity"],
            sample["base_position"],
        )

    def __call__(self, sim: Any, sample: dict[str, Array]) -> Array | None:
        """Update the observer with sample k − 1 and return the new set-point (None at k = 0)."""
        state = self._state(sample)
        t = float(sample["time"])
        if not self._started:
            # The admittance starts from the PD's current set-point.
            self.admittance.reset(np.asarray(sim.q_desired, dtype=float))
            self._started = True
        if self._prev is None:
            self._prev = (state, t)
            return None
        prev, t_prev = self._prev
        wrenches = (sample["prev_ft_force"], sample["prev_ft_moment"])
        tau = sample["prev_tau_motor"]
        if self._internal is not None:
            r = self._internal.update(prev, tau, wrenches, t=t_prev).r_int
        else:
            assert self._classical is not None
            rv = self._classical.update(prev, tau, wrenches, t=t_prev)
            r = rv[rv.shape[0] - self.robot.n :]
        self._prev = (state, t)
        r = np.array(r)
        if t_prev < self.start:
            r[:] = 0.0
        q_d = self.admittance.command(state.q, r)
        if self.record:
            self.times.append(t_prev)
            self.residuals.append(r)
            self.q_desired.append(q_d)
        return q_d

    def history(self) -> dict[str, Array]:
        """The recorded ``time`` (T,), ``residual`` (T, n) and ``q_desired`` (T, n)."""
        n = self.robot.n
        return {
            "time": np.asarray(self.times, dtype=float),
            "residual": np.asarray(self.residuals, dtype=float).reshape(-1, n),
            "q_desired": np.asarray(self.q_desired, dtype=float).reshape(-1, n),
        }


def admittance_hook(
    robot: RobotModel,
    admittance: JointAdmittance,
    residual: str = "internal",
    *,
    dt: float | None = None,
    gain_internal: float | ArrayLike = 50.0,
    gain_external: float | ArrayLike = 50.0,
    gain_classical: float | ArrayLike = 50.0,
    record: bool = True,
) -> AdmittanceHook:
    """A simulator step hook running an observer online and the admittance of eq. 14.

    Args:
        robot: the robot (the estimator's model, same URDF as the simulator's).
        admittance: the law (its ``q_nominal`` should be the PD's standing set-point).
        residual: ``"internal"`` (r_int, eq. 11) or ``"classical"`` (eq. 7 on the virtual
            model (8); its joint part drives the law, the 6 virtual joints are dropped).
        dt: observer period (default: the admittance's T).
        gain_internal, gain_external: gains of :class:`ResidualObserver`, 1/s.
        gain_classical: gain of :class:`ClassicalResidualObserver`, 1/s.
        record: keep the residual and set-point history (:meth:`AdmittanceHook.history`).

    Returns:
        The hook, for ``Simulator(scenario, hook=...)`` or ``simulate(..., hook=...)``.
    """
    return AdmittanceHook(
        robot,
        admittance,
        residual,
        dt=dt,
        gain_internal=gain_internal,
        gain_external=gain_external,
        gain_classical=gain_classical,
        record=record,
    )


# ---------------------------------------------------------------------------- the experiment
#: Snapshot instants on the paper's 15 s timeline (s): press start, rise, peak, fall, end, run end.
SNAPSHOT_TIMES = (5.0, 7.0, 8.5, 10.0, 12.0, 15.0)


@dataclass(frozen=True)
class AdmittanceSetup:
    """The press experiment for one robot.

    Attributes:
        scenario: bundled scenario name (two downward poly forces on the shoulders).
        gain: K_a (scalar), rad/(N·m·s), for the paper's 15 s timing.
        max_velocity: |q̇_d| saturation, rad/s.
        max_offset: |q_d − q_nominal| saturation, rad.
        limit_margin: distance kept from the URDF limits, rad.
        standing_drop: the robot counts as fallen when its base drops more than this (m).
        standing_tilt: ... or tilts more than this (deg).
    """

    scenario: str
    gain: float
    max_velocity: float = 0.5
    max_offset: float = 0.6
    limit_margin: float = 0.05
    standing_drop: float = 0.25
    standing_tilt: float = 30.0


#: Per-robot set-ups. The magnitudes are in the scenario files (see their comments and the
#: module docstring of the report section); K_a is chosen so that the internal residual's
#: largest joint moves by ~0.1-0.2 rad over the 7 s press (∫ r dt ≈ 3.5 s × peak).
ADMITTANCE_SETUPS: dict[str, AdmittanceSetup] = {
    "talos": AdmittanceSetup("shoulders-press", gain=0.03),
    "g1": AdmittanceSetup("shoulders-press-g1", gain=0.15),
}


def _setup(robot: str) -> AdmittanceSetup:
    try:
        return ADMITTANCE_SETUPS[robot]
    except KeyError:
        raise ContactResidualsError(
            f"no admittance experiment for robot {robot!r} (available: "
            f"{', '.join(sorted(ADMITTANCE_SETUPS))})"
        ) from None


@dataclass(frozen=True)
class TimeMap:
    """How a run's time relates to the paper's 15 s timeline: ``t_sim = (t_paper − cut) s``.

    Attributes:
        cut: seconds of the initial standing phase removed (s).
        scale: time squeeze factor s (1: the paper's timing).
    """

    cut: float = 0.0
    scale: float = 1.0

    def to_sim(self, t_paper: float) -> float:
        return (t_paper - self.cut) * self.scale


def press_scenario(
    robot: str = "talos", duration: float | None = None, *, cut: float = 0.0
) -> tuple[Any, TimeMap]:
    """The press scenario of a robot, its standing phase cut and the rest squeezed in time.

    The first ``cut`` seconds (the robot stands still before the press at 5 s) are removed,
    then every time (force profile t0, t1, t2, the run's length) is multiplied by
    ``s = duration / (scenario.duration − cut)``. :func:`run_admittance_experiment` divides K_a
    and the velocity saturation by s, so that the set-point travels the same ∫ K_a r dt.

    Args:
        robot: robot name (:data:`ADMITTANCE_SETUPS`).
        duration: length of the run (s); None: ``scenario.duration − cut`` (no squeeze).
        cut: standing time removed (s), less than the press start.

    Returns:
        (scenario, time map).
    """
    from contact_residuals.sim import load_scenario

    sc = load_scenario(_setup(robot).scenario)
    start = min((f.profile.t0 for f in sc.forces), default=sc.duration)
    if not (0.0 <= cut < start):
        raise ContactResidualsError(f"cut must be in [0, {start:g}) s, got {cut}")
    rest = sc.duration - cut
    if duration is None:
        duration = rest
    if not (math.isfinite(duration) and duration > 0):
        raise ContactResidualsError(f"duration must be positive, got {duration}")
    tm = TimeMap(cut, float(duration) / rest)
    if tm.cut == 0.0 and tm.scale == 1.0:
        return sc, tm
    forces = []
    for f in sc.forces:
        p = f.profile
        prof = replace(
            p,
            t0=tm.to_sim(p.t0),
            t1=tm.to_sim(p.t1),
            t2=tm.to_sim(p.t2),
            start=max(0.0, tm.to_sim(p.start)),
            stop=tm.to_sim(p.stop),
        )
        forces.append(replace(f, profile=prof))
    return sc.with_(duration=float(duration), forces=tuple(forces)), tm


def joint_chains(robot: RobotModel) -> dict[str, NDArray[np.bool_]]:
    """Joint masks per kinematic chain: ``legs``, ``torso``, ``arms``, ``head`` (if any).

    Legs: the joints between the root and a foot. Torso: the other joints whose subtree
    branches (they carry both arms, or arms and head). Head: remaining joints named
    ``head``/``neck``. Arms: the rest (grippers, wrists included).
    """
    n = robot.n
    parent = np.asarray(robot.parent)
    children: list[list[int]] = [[] for _ in range(n + 1)]
    for b in range(1, n + 1):
        children[int(parent[b])].append(b)
    leaves = np.zeros(n + 1, dtype=np.int64)
    for b in range(n, -1, -1):
        leaves[b] = 1 if not children[b] else sum(int(leaves[c]) for c in children[b])
    legs = np.zeros(n, dtype=bool)
    for foot in robot.feet:
        if foot:
            legs |= robot.ancestors[robot.body_of(foot)]
    torso = np.zeros(n, dtype=bool)
    head = np.zeros(n, dtype=bool)
    for j in range(n):
        if legs[j]:
            continue
        name = robot.joint_names[j].lower()
        if leaves[j + 1] > 1:
            torso[j] = True
        elif "head" in name or "neck" in name:
            head[j] = True
    arms = ~(legs | torso | head)
    out = {"legs": legs, "torso": torso, "arms": arms}
    if head.any():
        out["head"] = head
    return out


def _tilt_deg(quat_xyzw: Array) -> Array:
    """Angle (deg) between the base z axis and the world vertical, per row."""
    x, y = quat_xyzw[:, 0], quat_xyzw[:, 1]
    cos = np.clip(1.0 - 2.0 * (x * x + y * y), -1.0, 1.0)  # (R e_z)_z
    return np.degrees(np.arccos(cos))


def admittance_metrics(
    robot: RobotModel,
    log: dict[str, Any],
    q_nominal: Array,
    residual: Array | None = None,
    *,
    threshold: float = 0.02,
    standing_drop: float = 0.25,
    standing_tilt: float = 30.0,
) -> dict[str, Any]:
    """Reaction metrics of a closed-loop run.

    Args:
        robot: the robot.
        log: the simulator's log.
        q_nominal: the nominal posture (n,) (the PD's standing set-point).
        residual: optional (T', n) recorded residual (peak |r| per chain).
        threshold: displacement counted as a move (rad).
        standing_drop, standing_tilt: fall thresholds (m, deg).

    Returns:
        A JSON-friendly dict: ``joints_moved`` (count), ``moved_joints`` (names),
        ``max_displacement`` and ``final_displacement`` per chain (rad),
        ``base_height_change`` (min and final, m), ``max_tilt_deg``, ``min_foot_force`` (N,
        smallest normal force on either foot), ``standing`` (bool), ``peak_residual`` per chain.
    """
    q = np.asarray(log["q"], dtype=float)
    disp = q - np.asarray(q_nominal, dtype=float)[None, :]
    peak = np.abs(disp).max(axis=0)
    chains = joint_chains(robot)
    z = np.asarray(log["base_position"], dtype=float)[:, 2]
    tilt = _tilt_deg(np.asarray(log["base_quaternion"], dtype=float))
    fz = np.asarray(log["ft_force"], dtype=float)[:, :, 2]  # sensor frame ≈ sole normal
    min_foot = float(np.min(np.abs(fz).min(axis=1))) if fz.size else float("nan")
    drop = float(z.min() - z[0])
    standing = bool(-drop < standing_drop and tilt.max() < standing_tilt and min_foot > 1.0)
    out: dict[str, Any] = {
        "threshold_rad": threshold,
        "joints_moved": int((peak > threshold).sum()),
        "moved_joints": [robot.joint_names[j] for j in np.flatnonzero(peak > threshold)],
        "joints_moved_per_chain": {c: int((peak[m] > threshold).sum()) for c, m in chains.items()},
        "max_displacement": {c: float(peak[m].max()) for c, m in chains.items()},
        "final_displacement": {c: float(np.abs(disp[-1, m]).max()) for c, m in chains.items()},
        "base_height_change_min": drop,
        "base_height_change_final": float(z[-1] - z[0]),
        "max_tilt_deg": float(tilt.max()),
        "min_foot_force": min_foot,
        "standing": standing,
    }
    if residual is not None and len(residual):
        ra = np.abs(np.asarray(residual, dtype=float)).max(axis=0)
        out["peak_residual"] = {c: float(ra[m].max()) for c, m in chains.items()}
    return out


def run_admittance_experiment(
    robot: str | RobotModel = "talos",
    residual: str = "internal",
    duration: float | None = None,
    progress: bool = False,
    *,
    cut: float = 0.0,
    gain: float | ArrayLike | None = None,
    noise: str | None = None,
    snapshots: bool = False,
) -> dict[str, Any]:
    """The paper's §IV experiment, closed loop: press on both shoulders, eq. 14 on a residual.

    Args:
        robot: robot name or model (a set-up must exist in :data:`ADMITTANCE_SETUPS`).
        residual: ``"internal"`` (r_int, eq. 11) or ``"classical"`` (eq. 7 on model (8)).
        duration: run length (s): the scenario (less ``cut``) is squeezed to it
            (:func:`press_scenario`), K_a and the velocity saturation are scaled so that the
            motion is comparable. None: the paper's timing (15 s).
        progress: show a progress bar.
        cut: standing time removed before the press (s).
        gain: K_a override (for the paper's timing; scaled like the default).
        noise: ``"standard"`` to add the standard sensor noise (DESIGN.md), default none.
        snapshots: also render the effort-coloured snapshots at :data:`SNAPSHOT_TIMES`.

    Returns:
        ``{"log": simulator log, "history": hook history (time, residual, q_desired),
        "metrics": admittance_metrics(...), "q_nominal", "time_map", "residual", "robot",
        "gain" (K_a at the paper's timing), "wall_time", and with ``snapshots``: "snapshots"
        (images), "snapshot_times" (s, run time)}``.
    """
    from contact_residuals.sim import NoiseSpec, Simulator

    t_start = _time.perf_counter()
    model = robot if isinstance(robot, RobotModel) else load_robot(robot)
    setup = _setup(model.name)
    sc, tm = press_scenario(model.name, duration, cut=cut)
    s = tm.scale
    if noise == "standard":
        sc = sc.with_(noise=NoiseSpec.standard())
    elif noise not in (None, "none"):
        raise ContactResidualsError(f"noise must be 'standard' or None, got {noise!r}")
    k_a = np.asarray(setup.gain if gain is None else gain, dtype=float)
    sim = Simulator(sc, robot=model)
    adm = JointAdmittance(
        model,
        k_a / s,
        sc.dt,
        max_velocity=setup.max_velocity / s,
        max_offset=setup.max_offset,
        q_nominal=sim.q_desired,
        limit_margin=setup.limit_margin,
    )
    hook = admittance_hook(model, adm, residual)
    sim.hook = hook
    log = sim.run(progress=progress)
    hist = hook.history()
    metrics = admittance_metrics(
        model,
        log,
        adm.q_nominal,
        hist["residual"],
        standing_drop=setup.standing_drop,
        standing_tilt=setup.standing_tilt,
    )
    out: dict[str, Any] = {
        "log": log,
        "history": hist,
        "metrics": metrics,
        "q_nominal": adm.q_nominal,
        "time_map": tm,
        "residual": residual,
        "robot": model.name,
        "gain": float(np.max(k_a)),
        "sim_wall_time": _time.perf_counter() - t_start,
    }
    if snapshots:
        times = [tm.to_sim(t) for t in SNAPSHOT_TIMES]
        out["snapshots"] = render_effort_snapshots(
            model, log, hist["residual"], hist["time"], times
        )
        out["snapshot_times"] = times
    out["wall_time"] = _time.perf_counter() - t_start
    return out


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


# ---------------------------------------------------------------------------- figures


def _snapshot_figure(
    images: list[NDArray[np.uint8]],
    times: Sequence[float],
    paper_times: Sequence[float],
    title: str,
    path: Path,
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h, w = images[0].shape[:2]
    fig, axes = plt.subplots(1, len(images), figsize=(1.9 * len(images), 1.9 * h / w + 0.55))
    for ax, img, t, tp in zip(np.atleast_1d(axes), images, times, paper_times, strict=True):
        ax.imshow(img)
        label = f"t = {t:.2f} s" if abs(t - tp) < 1e-9 else f"t = {t:.2f} s ({tp:g} s)"
        ax.set_title(label, fontsize=8)
        ax.axis("off")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.93), w_pad=0.2)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _displacement_figure(
    robot: RobotModel, runs: dict[str, dict[str, Any]], path: Path, press: tuple[float, float]
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    chains = joint_chains(robot)
    names = list(chains)
    order = [r for r in RESIDUALS if r in runs]
    fig, axes = plt.subplots(
        len(order), len(names), figsize=(3.3 * len(names), 2.6 * len(order)), sharex=True
    )
    axes = np.atleast_2d(axes)
    for c, chain in enumerate(names):
        idx = np.flatnonzero(chains[chain])
        lim = max(
            float(np.abs(runs[r]["log"]["q"][:, idx] - runs[r]["q_nominal"][idx]).max())
            for r in order
        )
        lim = max(1.1 * lim, 0.03)
        for row, r in enumerate(order):
            ax = axes[row, c]
            log = runs[r]["log"]
            d = log["q"][:, idx] - runs[r]["q_nominal"][idx]
            moved = np.abs(d).max(axis=0) > 0.02
            step = max(1, len(log["time"]) // 1500)  # plenty of points for a smooth line
            for k, j in enumerate(idx):
                lab = robot.joint_names[j] if moved[k] else None
                lw = 1.0 if moved[k] else 0.6
                ax.plot(log["time"][::step], d[::step, k], lw=lw, label=lab)
            ax.axvspan(*press, color="0.92", zorder=0)
            ax.axhline(0.02, color="0.5", lw=0.5, ls=":")
            ax.axhline(-0.02, color="0.5", lw=0.5, ls=":")
            ax.set_ylim(-lim, lim)
            ax.set_title(f"{r} residual: {chain} ({int(moved.sum())} > 0.02 rad)", fontsize=9)
            if c == 0:
                ax.set_ylabel("q − q_nominal (rad)")
            if row == len(order) - 1:
                ax.set_xlabel("time (s)")
            if moved.any():
                ax.legend(fontsize=5.5, loc="best", ncol=2)
            ax.tick_params(labelsize=7)
    fig.suptitle(
        f"{robot.name}: joint displacements under the admittance of eq. 14, same K_a "
        "(grey: press; dotted: ±0.02 rad)",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def make_figures(
    robot: RobotModel, runs: dict[str, dict[str, Any]], out_dir: Path
) -> list[tuple[str, str]]:
    """Write Figs. 5-6 and the displacement figure; return (filename, caption) pairs.

    Args:
        robot: the robot.
        runs: ``{"internal": ..., "classical": ...}`` results of
            :func:`run_admittance_experiment` (snapshots are rendered here when missing).
        out_dir: where to write the PNGs.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    tm: TimeMap = next(iter(runs.values()))["time_map"]
    press = (tm.to_sim(5.0), tm.to_sim(12.0))
    when = (
        "paper timing"
        if tm.cut == 0 and tm.scale == 1
        else f"the 15 s scenario less its first {tm.cut:g} s, squeezed ×{tm.scale:.3f}; "
        "paper times in parentheses"
    )
    spec = {
        "classical": (
            "fig5_classical_admittance.png",
            "Fig. 5: admittance (eq. 14) driven by the classical residual (eq. 7 on the "
            "virtual-joint model (8)). Links are coloured grey to red in proportion to their "
            "joint's |r_j| (red arrows: the two unknown forces). The press is felt on the chest "
            f"pitch only, so only the chest yields ({when}).",
        ),
        "internal": (
            "fig6_internal_admittance.png",
            "Fig. 6: the same admittance (same K_a) driven by the internal residual (eq. 11). "
            "The press is felt on the whole body, legs included, and the robot yields with a "
            f"whole-body motion ({when}).",
        ),
    }
    figures = []
    for r in ("classical", "internal"):
        if r not in runs:
            continue
        fname, cap = spec[r]
        run = runs[r]
        times = run.get("snapshot_times") or [tm.to_sim(t) for t in SNAPSHOT_TIMES]
        imgs = run.get("snapshots") or render_effort_snapshots(
            robot, run["log"], run["history"]["residual"], run["history"]["time"], times
        )
        rmax = float(np.abs(run["history"]["residual"]).max())
        title = f"{robot.name}, {r} residual: links coloured by |r_j| / {rmax:.2f} N·m"
        _snapshot_figure(imgs, times, SNAPSHOT_TIMES, title, out_dir / fname)
        figures.append((fname, cap))
    fname = "admittance_displacements.png"
    _displacement_figure(robot, runs, out_dir / fname, press)
    figures.append(
        (
            fname,
            "Joint displacements q − q_nominal per chain with the internal (top) and the "
            "classical (bottom) residual driving the same admittance (same K_a): only the "
            "internal residual moves the legs.",
        )
    )
    return figures


# ---------------------------------------------------------------------------- report
#: Length (s) of the report's runs: the paper's 15 s less its first :data:`REPORT_CUT` s of
#: standing, squeezed to this length (two 15 s Talos runs would take ~16 s of wall time each,
#: over the section's budget).
REPORT_DURATION = 6.0
#: Standing time removed before the press in the report's runs (s): the press starts at 1 s
#: of the paper's timeline after the cut.
REPORT_CUT = 4.0
#: The demo's own scenario length (s), to which ``ctx.duration`` is relative.
DEMO_DURATION = 10.0
#: Shortest run (s): the press then lasts ~1.3 s, still slow for the 10 Hz PD.
MIN_DURATION = 2.0

_FORK_ROBOT: RobotModel | None = None


def _worker(args: tuple[str, str, float | None, float]) -> dict[str, Any]:
    name, residual, duration, cut = args
    robot = _FORK_ROBOT if _FORK_ROBOT is not None and _FORK_ROBOT.name == name else name
    return run_admittance_experiment(robot, residual, duration, cut=cut, snapshots=True)


def run_both(
    robot: RobotModel,
    duration: float | None = None,
    progress: bool = False,
    *,
    cut: float = 0.0,
    parallel: bool = True,
) -> dict[str, dict[str, Any]]:
    """Run the internal and the classical closed loops, with their snapshots.

    The two runs are independent: with ``parallel`` and more than one core they run in two
    forked processes (no progress bar then).
    """
    global _FORK_ROBOT
    jobs = [(robot.name, r, duration, cut) for r in RESIDUALS]
    from contact_residuals.sim.render import gl_context_used

    # forking a process that already holds an EGL context can hang its children
    if parallel and (os.cpu_count() or 1) > 1 and not gl_context_used():
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        try:
            mpctx = mp.get_context("fork")
        except ValueError:
            mpctx = None
        if mpctx is not None:
            _FORK_ROBOT = robot
            try:
                with ProcessPoolExecutor(max_workers=2, mp_context=mpctx) as pool:
                    results = list(pool.map(_worker, jobs))
            finally:
                _FORK_ROBOT = None
            return dict(zip(RESIDUALS, results, strict=True))
    return {
        r: run_admittance_experiment(robot, r, duration, progress, cut=cut, snapshots=True)
        for r in RESIDUALS
    }


def report_duration(demo_duration: float | None) -> float:
    """The report's run length: :data:`REPORT_DURATION`, or, when the demo is shortened to
    ``demo_duration`` (CI), shortened in proportion (at least :data:`MIN_DURATION`)."""
    if demo_duration is None:
        return REPORT_DURATION
    scaled = REPORT_DURATION * float(demo_duration) / DEMO_DURATION
    return float(min(REPORT_DURATION, max(MIN_DURATION, scaled)))


def report_prefetch(robot: RobotModel, out_dir: Path, duration: float | None) -> Any:
    """Start both closed loops of the report in worker processes, before the demo's own
    simulation (the demo calls this first; :func:`report_section` collects the results).

    Returns the pending futures, or None when the runs cannot be started in parallel (one
    core, no fork, or this process has already rendered).
    """
    from contact_residuals.sim.render import gl_context_used

    if robot.name not in ADMITTANCE_SETUPS or (os.cpu_count() or 1) < 2 or gl_context_used():
        return None
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    try:
        mpctx = mp.get_context("fork")
    except ValueError:
        return None
    global _FORK_ROBOT
    _FORK_ROBOT = robot
    pool = ProcessPoolExecutor(max_workers=2, mp_context=mpctx)
    run_duration = report_duration(duration)
    futures = {
        r: pool.submit(_worker, (robot.name, r, run_duration, REPORT_CUT)) for r in RESIDUALS
    }
    pool.shutdown(wait=False)
    return futures


def report_section(ctx: Any) -> dict[str, Any]:
    """The admittance section of the demo report (Figs. 5-6, displacements, metrics).

    Both closed loops (internal and classical residual, same K_a) run in parallel on the
    robot's press scenario, shortened to :func:`report_duration`.

    Args:
        ctx: an object with ``robot`` (RobotModel), ``out_dir`` (Path), ``progress`` (bool) and
            ``duration`` (float | None: the demo's shortened length, for CI).

    Returns:
        ``{"figures": [(filename, caption)], "metrics": {...}}``.
    """
    t0 = _time.perf_counter()
    robot: RobotModel = ctx.robot
    if robot.name not in ADMITTANCE_SETUPS:
        return {
            "figures": [],
            "metrics": {"skipped": f"no admittance set-up for {robot.name!r}"},
        }
    duration = report_duration(getattr(ctx, "duration", None))
    pending = getattr(ctx, "cache", {}).get("prefetched", {}).get("control")
    if pending is not None:  # started by report_prefetch while the demo simulated
        runs = {r: f.result() for r, f in pending.items()}
    else:
        runs = run_both(robot, duration, bool(getattr(ctx, "progress", False)), cut=REPORT_CUT)
    t_runs = _time.perf_counter() - t0
    figures = make_figures(robot, runs, Path(ctx.out_dir))
    tm: TimeMap = runs["internal"]["time_map"]
    metrics: dict[str, Any] = {r: run["metrics"] for r, run in runs.items()}
    metrics["setup"] = {
        "scenario": _setup(robot.name).scenario,
        "gain_K_a": runs["internal"]["gain"],
        "run_duration_s": duration,
        "cut_s": tm.cut,
        "time_scale": tm.scale,
    }
    metrics["wall_time_s"] = {
        **{f"{r}_simulation": round(float(run["sim_wall_time"]), 2) for r, run in runs.items()},
        **{f"{r}_with_snapshots": round(float(run["wall_time"]), 2) for r, run in runs.items()},
        "runs": round(t_runs, 2),
        "total": round(_time.perf_counter() - t0, 2),
    }
    return {
        "title": "Whole-body reaction to a push: joint admittance (Figs. 5-6, §IV)",
        "figures": figures,
        "metrics": metrics,
    }
