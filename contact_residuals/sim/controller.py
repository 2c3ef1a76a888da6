"""Low-level joint controller: gravity compensation + joint PD around a standing posture.

Gravity compensation is *contact consistent*: the joint torques that hold the robot's weight
with both feet on the floor, from MuJoCo's own quantities (whole-body CoM Jacobian for gravity,
sole Jacobians for the foot wrenches). With plain fixed-base gravity compensation the legs would
only carry their own weight and the PD would sag until it makes up the rest.

PD gains are scaled per joint from MuJoCo's inertias at the standing posture. Joint i gets
``Kp = ω² I_i`` and ``Kd = 2 ζ ω I_i`` with ``I_i`` its *stance* inertia: for arm, torso and head
joints the inertia of the child side (the diagonal ``M_ii`` of the joint-space mass matrix); for
leg joints, whose stance moves the rest of the robot, the rigid inertia of the parent side
about the joint axis (whole-robot composite inertia minus the child subtree). An explicit PD held
over the control period T is only stable while ``a = Kp T² / m`` and ``b = Kd T / m`` stay small
for the lightest inertia m the joint can move, its articulated inertia ``m = 1 / (M⁻¹)_ii``
(every other dof free; up to 18 times smaller than ``M_ii`` on Talos's torso), so the gains are
capped at ``Kp ≤ (α/T)² m`` and ``Kd ≤ β m / T``. The discrete loop of a single inertia is
stable for ``a + 2b < 4``; the default α = β = 0.5 keeps a factor > 2 of margin.

Nothing here uses :mod:`contact_residuals.dynamics` or :mod:`contact_residuals.observers`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from contact_residuals.dynamics.model import RobotModel
from contact_residuals.errors import ContactResidualsError

__all__ = [
    "ControllerSpec",
    "Gains",
    "standing_posture",
    "STANDING_POSTURES",
    "compute_gains",
    "GravityCompensation",
]

Array = NDArray[np.float64]

#: Standing postures (joint name -> rad) applied over the SRDF posture (zeros when none).
#: Talos uses the SRDF ``half_sitting`` as is; iCub and G1 stand with slightly bent knees and
#: the arms off the body.
STANDING_POSTURES: dict[str, dict[str, float]] = {
    "talos": {},
    "icub": {
        "l_hip_pitch": 0.25,
        "r_hip_pitch": 0.25,
        "l_knee": -0.35,
        "r_knee": -0.35,
        "l_ankle_pitch": -0.15,
        "r_ankle_pitch": -0.15,
        "l_hip_roll": 0.05,
        "r_hip_roll": 0.05,
        "l_ankle_roll": -0.05,
        "r_ankle_roll": -0.05,
    },
    "g1": {
        "left_hip_pitch_joint": -0.2,
        "right_hip_pitch_joint": -0.2,
        "left_knee_joint": 0.4,
        "right_knee_joint": 0.4,
        "left_ankle_pitch_joint": -0.2,
        "right_ankle_pitch_joint": -0.2,
        "left_shoulder_roll_joint": 0.2,
        "right_shoulder_roll_joint": -0.2,
        "left_elbow_joint": 0.6,
        "right_elbow_joint": 0.6,
    },
}


def standing_posture(robot: RobotModel, posture: str | dict[str, float] | None = None) -> Array:
    """The standing joint posture (n,) of a robot.

    Args:
        robot: the robot.
        posture: ``None`` (the project's standing posture for the robot), the name of an SRDF
            ``group_state``, or a mapping joint name -> angle applied over the default.

    Raises:
        ContactResidualsError: unknown posture or joint name.
    """
    if isinstance(posture, str):
        return robot.reference_posture(posture)
    q = robot.reference_posture()
    for name, value in STANDING_POSTURES.get(robot.name, {}).items():
        q[robot.joint_index(name)] = value
    for name, value in (posture or {}).items():
        q[robot.joint_index(name)] = float(value)
    return q


@dataclass(frozen=True)
class ControllerSpec:
    """Controller parameters (the scenario's ``[controller]`` table).

    Attributes:
        frequency: natural frequency (Hz) of the inertia-scaled PD.
        damping_ratio: ζ of the inertia-scaled PD.
        kp_bound: α, cap ``Kp ≤ (α/T)² m`` (T: control period, m: articulated inertia).
        kd_bound: β, cap ``Kd ≤ β m / T``.
        kp, kd: explicit gains per joint name (override the scaled ones, no cap).
        gravity_compensation: ``"contact"`` (both feet carry the weight), ``"fixed"``
            (MuJoCo's joint gravity torques, base held) or ``"none"``.
        torque_limit: clip the command to the URDF effort limits.
    """

    frequency: float = 10.0
    damping_ratio: float = 1.0
    kp_bound: float = 0.5
    kd_bound: float = 0.5
    kp: dict[str, float] = field(default_factory=dict)
    kd: dict[str, float] = field(default_factory=dict)
    gravity_compensation: str = "contact"
    torque_limit: bool = True


@dataclass(frozen=True)
class Gains:
    """Per-joint PD gains in ``robot.joint_names`` order, and the inertias they came from."""

    kp: Array
    kd: Array
    inertia: Array
    stance_inertia: Array
    articulated_inertia: Array


def leg_joint_mask(robot: RobotModel) -> NDArray[np.bool_]:
    """(n,) True for joints on the chain from the root to a foot."""
    mask = np.zeros(robot.n, dtype=bool)
    for foot in robot.feet:
        if foot:
            mask |= robot.ancestors[robot.body_of(foot)]
    return mask


def _inertia_6x6(c: Array) -> Array:
    """MuJoCo's 10-number com-based inertia (I_xx, I_yy, I_zz, I_xy, I_xz, I_yz, m c, m) as
    a 6x6 matrix acting on [angular; linear] motion."""
    I = np.array([[c[0], c[3], c[4]], [c[3], c[1], c[5]], [c[4], c[5], c[2]]])
    h = c[6:9]
    H = np.array([[0, -h[2], h[1]], [h[2], 0, -h[0]], [-h[1], h[0], 0]])
    out = np.zeros((6, 6))
    out[:3, :3] = I
    out[:3, 3:] = H
    out[3:, :3] = H.T
    out[3:, 3:] = c[9] * np.eye(3)
    return out


def joint_inertias(
    model: Any, data: Any, robot: RobotModel, dof_adr: NDArray[np.int64], root_body: int
) -> tuple[Array, Array, Array]:
    """(M_ii, stance, articulated) inertia per joint at the current configuration.

    The stance inertia of a leg joint is the rigid inertia of everything *but* its child
    subtree about the joint axis; of any other joint, ``M_ii``. The articulated inertia is
    ``1 / (M⁻¹)_ii``. ``mj_forward`` must have run.
    """
    nv = model.nv
    M = np.zeros((nv, nv))
    mujoco.mj_fullM(model, data, M)
    Mii = np.diag(M)[dof_adr].copy()
    crb_root = _inertia_6x6(data.crb[root_body])
    leg = leg_joint_mask(robot)
    stance = Mii.copy()
    for i, dof in enumerate(dof_adr):
        if not leg[i]:
            continue
        body = model.dof_bodyid[dof]
        s = data.cdof[dof]
        stance[i] = max(Mii[i], float(s @ (crb_root - _inertia_6x6(data.crb[body])) @ s))
    art = 1.0 / np.diag(np.linalg.inv(M))[dof_adr]
    return Mii, stance, art


def compute_gains(
    robot: RobotModel,
    spec: ControllerSpec,
    joint_inertia: Array,
    stance_inertia: Array,
    articulated_inertia: Array,
    period: float,
) -> Gains:
    """Inertia-scaled, stability-capped PD gains (see module docstring).

    Args:
        robot: the robot.
        spec: controller parameters.
        joint_inertia: (n,) ``M_ii`` at the standing posture (armature included).
        stance_inertia: (n,) stance inertia per joint (see :func:`joint_inertias`).
        articulated_inertia: (n,) ``1 / (M⁻¹)_ii``, bounds the gains.
        period: control period T (s).
    """
    w = 2.0 * np.pi * spec.frequency
    M = np.asarray(joint_inertia, dtype=float)
    Is = np.asarray(stance_inertia, dtype=float)
    m = np.asarray(articulated_inertia, dtype=float)
    kp = np.minimum(w * w * Is, (spec.kp_bound / period) ** 2 * m)
    kd = np.minimum(2.0 * spec.damping_ratio * w * Is, spec.kd_bound * m / period)
    for name, v in spec.kp.items():
        kp[robot.joint_index(name)] = v
    for name, v in spec.kd.items():
        kd[robot.joint_index(name)] = v
    return Gains(kp, kd, M, Is, m)


class GravityCompensation:
    """Joint torques holding the robot's weight, from MuJoCo quantities.

    ``"contact"`` mode: the base rows of the dynamics at rest, ``g_b = Σ J_c,bᵀ w_c``, are solved
    for the foot wrenches ``w_c`` (at the sole origins, world frame) by weighted least norm
    (moments weighted by a 0.1 m lever), and the joint torques are ``τ = g_j − Σ J_c,jᵀ w_c``.
    Point feet (``point=True``) carry forces only (3 unknowns each). Per-foot weights
    ``ω_i ≥ 0`` share the load: ``w = Ω Aᵀ (A Ω Aᵀ)⁺ g_b`` minimises ``Σ |w_i|² / ω_i``, so a
    foot of weight 0 carries nothing (a lifted foot) and weights ramped to 0 unload a foot
    smoothly before it lifts.
    """

    LEVER = 0.1  # m: moments are weighted as forces at this lever arm

    def __init__(
        self,
        model: Any,
        root_body: int,
        foot_bodies: tuple[int, ...],
        dof_adr: NDArray[np.int64],
        mode: str = "contact",
        point: bool = False,
    ) -> None:
        if mode not in ("contact", "fixed", "none"):
            raise ContactResidualsError(
                f"gravity_compensation must be 'contact', 'fixed' or 'none', got {mode!r}"
            )
        self.model = model
        self.root_body = root_body
        self.foot_bodies = foot_bodies
        self.dof_adr = np.asarray(dof_adr)
        self.mode = mode
        self.point = point
        self._k = 3 if point else 6  # unknowns per foot
        self.total_mass = float(model.body_subtreemass[root_body])
        nv = model.nv
        self._jcom = np.zeros((3, nv))
        self._jp = np.zeros((3, nv))
        self._jr = np.zeros((3, nv))
        self._Jc = np.zeros((self._k * len(foot_bodies), nv))
        self.last_foot_wrenches = np.zeros((len(foot_bodies), 6))

    def generalized_gravity(self, data: Any) -> Array:
        """(nv,) generalized gravity force g with ``M qdd + c + g = τ`` convention (bias)."""
        mujoco.mj_jacSubtreeCom(self.model, data, self._jcom, self.root_body)
        return -self.total_mass * (self._jcom.T @ self.model.opt.gravity)

    def __call__(self, data: Any, foot_points: Array, weights: Array | None = None) -> Array:
        """Joint torques (n,) at the current kinematics (``mj_fwdPosition`` done).

        Args:
            data: MuJoCo data with positions computed.
            foot_points: (k, 3) world points where the foot wrenches act (sole origins,
                the contact points of point feet).
            weights: (k,) load share ω_i ≥ 0 of each foot (default: all 1).
        """
        if self.mode == "none":
            return np.zeros(len(self.dof_adr))
        g = self.generalized_gravity(data)
        if self.mode == "fixed":
            return g[self.dof_adr]
        k = self._k
        for i, (body, p) in enumerate(zip(self.foot_bodies, foot_points, strict=False)):
            mujoco.mj_jac(self.model, data, self._jp, self._jr, p, body)
            self._Jc[k * i : k * i + 3] = self._jp
            if not self.point:
                self._Jc[k * i + 3 : k * i + 6] = self._jr * self.LEVER
        A = self._Jc[:, :6].T  # (6, k * feet): base rows
        om = np.ones(len(self.foot_bodies)) if weights is None else np.asarray(weights, float)
        Om = np.repeat(om, k)
        AO = A * Om
        w = Om * (A.T @ np.linalg.lstsq(AO @ A.T, g[:6], rcond=1e-12)[0])
        tau = g[self.dof_adr] - self._Jc[:, self.dof_adr].T @ w
        w = w.reshape(-1, k)
        out = np.zeros((len(self.foot_bodies), 6))
        out[:, :3] = w[:, :3]
        if not self.point:
            out[:, 3:] = w[:, 3:] * self.LEVER
        self.last_foot_wrenches = out
        return tau
