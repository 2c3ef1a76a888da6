"""Base motions over feet that stay put: swaying, squatting and a static crawl in place.

The base (frame F0) follows a planned pose while every stance foot keeps its place on the
floor; the joint set-point of the PD is the inverse kinematics of the planned base pose and
foot places (damped Gauss-Newton on MuJoCo's Jacobians, in a scratch ``MjData``: point feet
constrain the foot frame's origin, soles its whole pose). Joints off the legs keep the
standing posture.

Motions (the scenario's ``[base_motion]`` table, ``kind``):

* ``"sway"``: the base moved side to side (``y``) and fore-aft (``x``),
  ``x = a_x sin(2π 0.7 f t)``, ``y = a_y sin(2π f t)`` (a Lissajous figure);
* ``"squat"``: the base height moved down and up, ``z = −a_z (1 − cos 2π f t) / 2``;
* ``"crawl"``: a static crawl in place: foot after foot, the base moves so that the CoM lies
  over the centroid of the three other feet, the foot is unloaded (its load share in the
  gravity compensation ramped to 0, see :class:`~.controller.GravityCompensation`), lifted by
  ``step_height`` and put back down where it was, then loaded again during the next shift.

Every motion fades in over ``ramp`` seconds from ``start``. Default amplitudes scale with the
robot: its footprint half length ``a`` and half width ``b`` (the feet's spread about the base)
and the base height ``h`` above the floor: sway ``(0.2 a, 0.25 b)`` (soles: ``(0, 0.5 b)``, a
weight shift from foot to foot), squat ``0.12 h``, step height ``0.12 h``.

Nothing here uses :mod:`contact_residuals.dynamics` beyond the model's names and tree.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from contact_residuals.errors import ContactResidualsError

__all__ = [
    "BASE_MOTION_KINDS",
    "BaseMotionSpec",
    "FootIK",
    "base_motion_hook",
    "parse_base_motion",
]

Array = NDArray[np.float64]

BASE_MOTION_KINDS = ("sway", "squat", "crawl")
_KEYS = {
    "kind",
    "amplitude",
    "frequency",
    "start",
    "ramp",
    "step_height",
    "shift_time",
    "swing_time",
    "order",
}


@dataclass(frozen=True)
class BaseMotionSpec:
    """A base motion (the scenario's ``[base_motion]`` table; see the module docstring).

    Attributes:
        kind: ``"sway"``, ``"squat"`` or ``"crawl"``.
        amplitude: sway ``(a_x, a_y)``, squat ``(a_z,)`` in m; ``None``: scaled defaults.
        frequency: Hz (sway: the lateral one; squat).
        start: s of quiet standing before the motion.
        ramp: s over which the motion fades in.
        step_height: crawl: foot lift (m); ``None``: ``0.12 h``.
        shift_time: crawl: s to move the base over the next support triangle.
        swing_time: crawl: s a foot is in the air.
        order: crawl: foot frames in stepping order (default: hind right, front right, hind
            left, front left).
    """

    kind: str
    amplitude: tuple[float, ...] | None = None
    frequency: float = 0.3
    start: float = 1.0
    ramp: float = 1.0
    step_height: float | None = None
    shift_time: float = 1.2
    swing_time: float = 0.6
    order: tuple[str, ...] = ()


def parse_base_motion(table: Any, duration: float) -> BaseMotionSpec:
    """Validate a ``[base_motion]`` table (one-line errors naming the key)."""
    if not isinstance(table, dict):
        raise ContactResidualsError("base_motion: must be a table")
    unknown = sorted(set(table) - _KEYS)
    if unknown:
        raise ContactResidualsError(
            f"base_motion: unknown key {unknown[0]!r} (allowed: {', '.join(sorted(_KEYS))})"
        )
    kind = table.get("kind")
    if kind not in BASE_MOTION_KINDS:
        raise ContactResidualsError(
            f"base_motion.kind: must be one of {', '.join(BASE_MOTION_KINDS)}, got {kind!r}"
        )

    def num(key: str, default: float | None, *, positive: bool = False) -> float | None:
        v = table.get(key, default)
        if v is None:
            return None
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ContactResidualsError(f"base_motion.{key}: must be a number, got {v!r}")
        if v < 0 or (positive and v == 0):
            raise ContactResidualsError(
                f"base_motion.{key}: must be {'> 0' if positive else '>= 0'}, got {v!r}"
            )
        return float(v)

    amp = table.get("amplitude")
    if amp is not None:
        n = 2 if kind == "sway" else 1
        vals = amp if isinstance(amp, list) else [amp]
        if len(vals) != n or any(
            isinstance(v, bool) or not isinstance(v, (int, float)) for v in vals
        ):
            raise ContactResidualsError(
                f"base_motion.amplitude: {kind} takes {n} number{'s' if n > 1 else ''} (m), "
                f"got {amp!r}"
            )
        amp = tuple(float(v) for v in vals)
    order = table.get("order", [])
    if not isinstance(order, list) or not all(isinstance(f, str) for f in order):
        raise ContactResidualsError("base_motion.order: must be a list of foot frame names")
    start = num("start", 1.0)
    assert start is not None
    if start >= duration:
        raise ContactResidualsError(
            f"base_motion.start: must be before the end ({duration} s), got {start}"
        )
    return BaseMotionSpec(
        kind=kind,
        amplitude=amp,
        frequency=num("frequency", 0.3, positive=True) or 0.3,
        start=start,
        ramp=num("ramp", 1.0) or 0.0,
        step_height=num("step_height", None),
        shift_time=num("shift_time", 1.2, positive=True) or 1.2,
        swing_time=num("swing_time", 0.6, positive=True) or 0.6,
        order=tuple(order),
    )


class FootIK:
    """Joint angles putting the feet at given world places for a given base pose.

    Damped Gauss-Newton on the leg joints (the joints on the chains from the root to the
    feet) with MuJoCo's Jacobians, in a scratch ``MjData`` of the simulator's model. A sole
    constrains its frame's pose (6 rows). A point foot is a sphere of radius r centred on its
    frame (3 rows) that *rolls*: when the leg turns the foot by the rotation vector φ (from
    its reference orientation), a sphere that does not slip has its centre moved by
    ``r φ × z``; holding the centre still instead would make the stiff legs spin their feet
    against friction (internal forces, slipping). So the constrained point is
    ``c − r φ × z``, whose Jacobian is the one of the sphere's point on the floor,
    ``J_p + r [z]× J_r``.

    Args:
        model: the MuJoCo model (free joint first).
        qpos_adr, dof_adr: (n,) qpos/dof address of each joint.
        foot_bodies: MuJoCo body of each foot frame (the body's origin is the frame's).
        leg_mask: (n,) True for the joints the IK moves.
        point: point feet (position only) or soles (pose).
    """

    def __init__(
        self,
        model: Any,
        qpos_adr: NDArray[np.int64],
        dof_adr: NDArray[np.int64],
        foot_bodies: tuple[int, ...],
        leg_mask: NDArray[np.bool_],
        point: bool,
        radius: Array | None = None,
    ) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.qpos_adr = np.asarray(qpos_adr)
        self.leg = np.flatnonzero(leg_mask)
        self.cols = np.asarray(dof_adr)[self.leg]
        self.feet = foot_bodies
        self.point = point
        self.radius = np.zeros(len(foot_bodies)) if radius is None else np.asarray(radius)
        self._quat = np.zeros(4)
        self._jp = np.zeros((3, model.nv))
        self._jr = np.zeros((3, model.nv))

    def solve(
        self,
        base_pos: Array,
        base_quat_wxyz: Array,
        q: Array,
        foot_pos: Array,
        foot_R: Array | None = None,
        iterations: int = 20,
        tol: float = 1e-8,
    ) -> Array:
        """Joint angles (n,) from ``q`` (the initial guess; non-leg joints are kept).

        Args:
            base_pos: (3,) world position of F0.
            base_quat_wxyz: (4,) world orientation of F0 (MuJoCo order).
            q: (n,) initial guess.
            foot_pos: (n_feet, 3) world positions of the foot frames.
            foot_R: (n_feet, 3, 3) world orientations of the soles; for point feet the
                reference orientations the rolling is counted from.
        """
        d, m = self.data, self.model
        q = np.array(q, dtype=float)
        k = 3 if self.point else 6
        J = np.zeros((k * len(self.feet), len(self.cols)))
        e = np.zeros(k * len(self.feet))
        for _ in range(iterations):
            d.qpos[0:3] = base_pos
            d.qpos[3:7] = base_quat_wxyz
            d.qpos[self.qpos_adr] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            for i, b in enumerate(self.feet):
                mujoco.mj_jac(m, d, self._jp, self._jr, d.xpos[b], b)
                J[k * i : k * i + 3] = self._jp[:, self.cols]
                e[k * i : k * i + 3] = foot_pos[i] - d.xpos[b]
                r = self.radius[i]
                if self.point and r > 0.0 and foot_R is not None:
                    R = d.xmat[b].reshape(3, 3)
                    mujoco.mju_mat2Quat(self._quat, (R @ foot_R[i].T).reshape(9))
                    phi = np.zeros(3)
                    mujoco.mju_quat2Vel(phi, self._quat, 1.0)  # rotation vector, world
                    e[k * i : k * i + 3] += r * np.array([phi[1], -phi[0], 0.0])  # r φ × z
                    jr = self._jr[:, self.cols]
                    J[k * i : k * i + 3] += r * np.array([-jr[1], jr[0], np.zeros_like(jr[0])])
                if not self.point:
                    assert foot_R is not None
                    R = d.xmat[b].reshape(3, 3)
                    J[k * i + 3 : k * i + 6] = self._jr[:, self.cols]
                    e[k * i + 3 : k * i + 6] = 0.5 * np.cross(R, foot_R[i], axis=0).sum(axis=1)
            if float(e @ e) < tol * tol:
                break
            dq = J.T @ np.linalg.solve(J @ J.T + 1e-8 * np.eye(len(e)), e)
            q[self.leg] += dq
        return q


def _smooth(s: float) -> float:
    """0 → 1 on s ∈ [0, 1], zero velocity at both ends."""
    s = min(max(s, 0.0), 1.0)
    return 0.5 * (1.0 - math.cos(math.pi * s))


def base_motion_hook(
    spec: BaseMotionSpec, leg_mask: NDArray[np.bool_]
) -> Callable[[Any, dict[str, Array]], Array]:
    """A step hook (see :data:`~.simulator.StepHook`) moving the base as ``spec`` says.

    The plan starts from the simulator's state at its first call (sample 0: the settled
    standing robot): base pose, foot places and CoM. A crawl also sets
    ``sim.foot_weights`` (each foot's load share in the gravity compensation).

    Args:
        spec: the motion.
        leg_mask: (n,) joints the IK moves (the legs').
    """
    state: dict[str, Any] = {}

    def setup(sim: Any) -> None:
        d = sim.data
        feet = sim.mj.foot_bodies
        base = sim.mj.root_body
        p0 = d.xpos[base].copy()
        R0 = d.xmat[base].reshape(3, 3).copy()
        quat0 = d.qpos[3:7].copy()
        P = np.array([d.xpos[b] for b in feet])  # foot frames, world
        Rf = np.array([d.xmat[b].reshape(3, 3) for b in feet])
        local = (R0.T @ (P - p0).T).T  # foot places in F0
        a = float(np.max(np.abs(local[:, 0])))
        b = float(np.max(np.abs(local[:, 1])))
        h = float(p0[2] - np.min(P[:, 2]))
        com = d.subtree_com[base].copy()
        point = sim.point_feet
        if spec.amplitude is not None:
            amp = np.array(spec.amplitude, dtype=float)
        elif spec.kind == "sway":
            amp = np.array([0.2 * a, 0.25 * b]) if point else np.array([0.0, 0.5 * b])
        else:
            amp = np.array([0.12 * h])
        order = list(spec.order)
        names = list(sim.robot.feet)
        for f in order:
            if f not in names:
                raise ContactResidualsError(
                    f"base_motion.order: {f!r} is not a foot of {sim.robot.name!r} "
                    f"(feet: {', '.join(names)})"
                )
        if spec.kind == "crawl":
            if len(names) < 4 or not point:
                raise ContactResidualsError(
                    "base_motion: a crawl needs four or more point feet, robot "
                    f"{sim.robot.name!r} has {len(names)} {sim.robot.foot_kind} feet"
                )
            if not order:  # hind right, front right, hind left, front left
                order = sorted(
                    names,
                    key=lambda f: (local[names.index(f), 1] > 0, local[names.index(f), 0] > 0),
                )
        state.update(
            p0=p0,
            quat0=quat0,
            P=P,
            Rf=Rf,
            amp=amp,
            h=h,
            com_offset=com[:2] - p0[:2],
            order=[names.index(f) for f in order],
            step=spec.step_height if spec.step_height is not None else 0.12 * h,
            q=sim.q_standing.copy(),
            ik=FootIK(
                sim.model,
                sim.mj.qpos_adr,
                sim.mj.dof_adr,
                feet,
                leg_mask,
                point,
                sim._foot_radius if point else None,
            ),
        )

    def crawl(t: float, weights: Array) -> tuple[Array, Array]:
        """(base xy offset, foot targets) at time t of the crawl; writes the load shares."""
        order = state["order"]
        Ts, Tw = spec.shift_time, spec.swing_time
        period = Ts + Tw
        cycle = int(t // period)
        u = t - cycle * period
        i = order[cycle % len(order)]
        prev = order[(cycle - 1) % len(order)] if cycle > 0 else None
        P = state["P"].copy()

        def target(foot: int) -> Array:
            others = [j for j in range(len(P)) if j != foot]
            c = P[others, :2].mean(axis=0)
            return c - state["com_offset"] - state["p0"][:2]

        start_xy = target(prev) if prev is not None else np.zeros(2)
        xy = start_xy + _smooth(u / Ts) * (target(i) - start_xy)
        weights[:] = 1.0
        if u < Ts:
            if prev is not None:
                weights[prev] = _smooth(2.0 * u / Ts)
            weights[i] = 1.0 - _smooth(2.0 * u / Ts - 1.0)
        else:
            weights[i] = 0.0
            s = (u - Ts) / Tw
            P[i, 2] += state["step"] * 0.5 * (1.0 - math.cos(2.0 * math.pi * s))
        return xy, P

    def hook(sim: Any, sample: dict[str, Array]) -> Array:
        if not state:
            setup(sim)
        t = float(sample["time"]) - spec.start
        if t <= 0.0:
            return sim.q_standing.copy()
        env = _smooth(t / spec.ramp) if spec.ramp > 0 else 1.0
        off = np.zeros(3)
        P = state["P"]
        amp = state["amp"]
        f = spec.frequency
        if spec.kind == "sway":
            off[0] = env * amp[0] * math.sin(2.0 * math.pi * 0.7 * f * t)
            off[1] = env * amp[1] * math.sin(2.0 * math.pi * f * t)
        elif spec.kind == "squat":
            off[2] = -env * amp[0] * 0.5 * (1.0 - math.cos(2.0 * math.pi * f * t))
        else:
            xy, P = crawl(t, sim.foot_weights)
            off[:2] = xy
        q = state["ik"].solve(state["p0"] + off, state["quat0"], state["q"], P, state["Rf"])
        state["q"] = q
        return q

    return hook
