"""The closed-loop admittance experiment of §IV (paper Figs. 5-6): the press on the
shoulders in MuJoCo with the joint admittance of eq. 14 driven online by the classical or
the internal residual, and its metrics.

The law itself is :mod:`contact_residuals.control.admittance`.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_residuals.control.admittance import JointAdmittance, admittance_hook
from contact_residuals.dynamics.model import RobotModel, load_robot
from contact_residuals.errors import ContactResidualsError
from contact_residuals.experiments.admittance_snapshots import render_effort_snapshots

Array = NDArray[np.float64]

__all__ = [
    "ADMITTANCE_SETUPS",
    "AdmittanceSetup",
    "SNAPSHOT_TIMES",
    "TimeMap",
    "setup_for_robot",
    "press_scenario",
    "joint_chains",
    "admittance_metrics",
    "run_admittance_experiment",
]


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


def setup_for_robot(robot: str) -> AdmittanceSetup:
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

    sc = load_scenario(setup_for_robot(robot).scenario)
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
    setup = setup_for_robot(model.name)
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
