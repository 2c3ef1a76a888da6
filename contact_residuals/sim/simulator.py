"""The simulation loop: controller, external forces, F/T sensors, ground truth, log.

Sample convention (DESIGN.md "Robot log"): sample k holds the state at ``t_k = k dt``;
``tau_motor[k]`` is the motor torque applied (zero-order hold) over ``[t_k, t_k + dt)``; the
external forces are held at their value ``f(t_k)`` over the same interval (their application
point moves with the link); ``ft_force[k]``/``ft_moment[k]`` are the floor contact wrenches
MuJoCo computes at ``t_k`` (those integrated over the first sim step of the interval); every
``truth_*`` entry at k describes the external forces acting at ``t_k``.

Ground truth uses MuJoCo's own quantities only: ``mj_jac`` (translational Jacobian at the
world point) gives each force's generalized force ``τ = Jᵀ f``, projected with MuJoCo's mass
matrix (``mj_fullM``) onto the joints as ``τ_j − M_jb M_bb⁻¹ τ_b`` (b: the six free-joint dofs),
which is ``J_fbᵀ f`` of the paper's eq. 12 and does not depend on the base velocity
parametrization. Joint armature only adds to ``M_jj`` and so leaves this projection unchanged;
its effect on an estimator that ignores it (the torque ``A q̈``) is reported in the metadata.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from contact_residuals.dynamics.model import RobotModel, load_robot
from contact_residuals.errors import ContactResidualsError
from contact_residuals.sim.base_motion import base_motion_hook
from contact_residuals.sim.controller import (
    GravityCompensation,
    compute_gains,
    joint_inertias,
    leg_joint_mask,
    standing_posture,
)
from contact_residuals.sim.mjmodel import (
    GroundParams,
    MujocoRobot,
    build_mujoco_model,
    urdf_inertials,
)
from contact_residuals.sim.model_error import friction_torque, perturb_inertials
from contact_residuals.sim.scenario import DEFAULT_IMU_FRAMES, Scenario, load_scenario

__all__ = ["Simulator", "simulate", "StepHook", "quat_wxyz_to_xyzw"]

Array = NDArray[np.float64]

#: ``hook(sim, sample) -> q_desired | None``, called every control step before the torque is
#: computed. ``sample`` is the measured (noisy) sample k: ``time``, ``q``, ``dq``,
#: ``base_position``, ``base_quaternion``, ``base_angular_velocity``, ``base_linear_velocity``,
#: plus the previous interval's ``prev_tau_motor``, ``prev_ft_force``, ``prev_ft_moment``
#: (zeros at k = 0; the current ones depend on the command being computed).
StepHook = Callable[["Simulator", dict[str, Array]], "Array | None"]


def quat_wxyz_to_xyzw(q: Array) -> Array:
    """MuJoCo (w, x, y, z) to the project's (x, y, z, w)."""
    return np.array([q[1], q[2], q[3], q[0]])


_BOX_CORNERS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])


def _cross(a: Array, b: Array) -> Array:
    """Row-wise cross product (np.cross is slow on small arrays)."""
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def _rotation_between(a: Array, b: Array) -> Array:
    """Smallest rotation taking unit vector a onto unit vector b."""
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    s = float(np.linalg.norm(v))
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = v / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    ang = math.atan2(s, c)
    return np.eye(3) + math.sin(ang) * K + (1 - math.cos(ang)) * K @ K


class Simulator:
    """A scenario running in MuJoCo, one control step at a time.

    Args:
        scenario: the scenario (see :func:`load_scenario`).
        robot: the robot model (default: ``load_robot(scenario.robot)``).
        hook: optional step hook (see :data:`StepHook`), e.g. a joint-admittance law that
            moves the PD set-point :attr:`q_desired`.
        visual: build visual meshes too (for :func:`render_snapshot`).

    Attributes:
        q_desired: the PD set-point (n,), may be changed between steps.
        gains: the PD gains.
        k: index of the next sample.
    """

    def __init__(
        self,
        scenario: Scenario,
        *,
        robot: RobotModel | None = None,
        hook: StepHook | None = None,
        visual: bool = False,
    ) -> None:
        self.scenario = scenario
        self.robot = robot or load_robot(scenario.robot)
        sc = scenario
        substeps = sc.sim.substeps
        me = sc.model_error
        self.true_inertials = (
            perturb_inertials(urdf_inertials(self.robot), me) if me.perturbs_inertia else None
        )
        self.mj: MujocoRobot = build_mujoco_model(
            self.robot,
            timestep=sc.dt / substeps,
            ground=GroundParams(sc.sim.ground_stiffness, sc.sim.ground_damping, sc.sim.friction),
            armature=sc.sim.armature,
            damping=sc.sim.damping,
            frictionloss=sc.sim.frictionloss,
            visual=visual,
            integrator=sc.sim.integrator,
            inertials=self.true_inertials,
            imu_frame=sc.imu.frame or DEFAULT_IMU_FRAMES.get(self.robot.name, self.robot.root_link),
        )
        self.imu_frame = sc.imu.frame or DEFAULT_IMU_FRAMES.get(
            self.robot.name, self.robot.root_link
        )
        self._imu_adr = [
            int(
                self.mj.model.sensor_adr[
                    mujoco.mj_name2id(self.mj.model, mujoco.mjtObj.mjOBJ_SENSOR, s)
                ]
            )
            for s in ("imu_gyro", "imu_accel")
        ]
        self._motions = [(self.robot.joint_index(mo.joint), mo) for mo in sc.motions]
        self._base_motion = (
            base_motion_hook(sc.base_motion, leg_joint_mask(self.robot))
            if sc.base_motion is not None
            else None
        )
        self.model = self.mj.model
        self.data = mujoco.MjData(self.model)
        self.hook = hook
        self.n = self.robot.n
        self.nv = self.model.nv
        self.q_standing = standing_posture(self.robot, sc.posture)
        self.q_desired = self.q_standing.copy()
        self._ja = self.mj.qpos_adr
        self._jv = self.mj.dof_adr
        self._act = self.mj.actuator_ids
        self._forces = [
            (self.mj.body_id(f.link), np.asarray(f.point, dtype=float), f.profile)
            for f in sc.forces
        ]
        self._force_links = [f.link for f in sc.forces]
        self._foot_geom_owner = np.full(self.model.ngeom, -1, dtype=np.int64)
        for i, gids in enumerate(self.mj.foot_geoms):
            self._foot_geom_owner[list(gids)] = i
        self.point_feet = self.robot.foot_kind == "point"
        #: whether the log has ``ft_*`` keys: the scenario's ``[sim] foot_ft``, by default the
        #: robot's, except that simulated soles keep their F/T sensors (humanoid logs are
        #: F/T logs unless the scenario says ``foot_ft = false``)
        self.foot_ft = (
            sc.sim.foot_ft
            if sc.sim.foot_ft is not None
            else (self.robot.foot_ft or self.robot.foot_kind == "sole")
        )
        #: (n_feet,) load share of each foot in the gravity compensation (a motion hook
        #: ramps a foot's share to 0 before lifting it, see :mod:`.base_motion`)
        self.foot_weights = np.ones(len(self.robot.feet))
        self._foot_radius = np.array(
            [
                float(self.model.geom_size[g[0]][0]) if self.point_feet else 0.0
                for g in self.mj.foot_geoms
            ]
        )
        self._gravity = GravityCompensation(
            self.model,
            self.mj.root_body,
            self.mj.foot_bodies,
            self._jv,
            sc.controller.gravity_compensation,
            point=self.point_feet,
        )
        self._tau_limit = (
            np.where(np.isfinite(self.robot.effort_limit), self.robot.effort_limit, np.inf)
            if sc.controller.torque_limit
            else np.full(self.n, np.inf)
        )
        self._friction, self._ft_offset = self._model_error_terms()
        self._M = np.zeros((self.nv, self.nv))
        self._jacp = np.zeros((3, self.nv))
        self._f6 = np.zeros(6)
        self.reset()
        Mii, stance, art = joint_inertias(
            self.model, self.data, self.robot, self._jv, self.mj.root_body
        )
        self.gains = compute_gains(self.robot, sc.controller, Mii, stance, art, sc.dt)

    def _model_error_terms(self) -> tuple[tuple[Array, Array, float], Array]:
        """Joint friction (viscous, Coulomb, scale) and F/T offsets (k, 2, 3) of the true robot."""
        me = self.scenario.model_error
        names = self.robot.joint_names

        def per_joint(v: dict[str, float] | float) -> Array:
            if isinstance(v, dict):
                return np.array([float(v.get(n, 0.0)) for n in names])
            return np.full(self.n, float(v))

        fric = (per_joint(me.viscous), per_joint(me.coulomb), me.coulomb_velocity_scale)
        rng = np.random.default_rng(me.seed + 7919)
        off = np.zeros((len(self.robot.feet), 2, 3))
        for s, frame in enumerate(self.robot.feet):
            for c, v in enumerate((me.ft_force_offset, me.ft_moment_offset)):
                draw = rng.uniform(-1.0, 1.0, size=3)
                if isinstance(v, dict):
                    if frame in v:
                        off[s, c] = v[frame]
                else:
                    off[s, c] = float(v) * draw
        return fric, off

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Put the robot at its standing posture, feet flat on the floor, at rest."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[3:7] = [1.0, 0.0, 0.0, 0.0]
        d.qpos[self._ja] = self.q_standing
        mujoco.mj_kinematics(m, d)
        if self.point_feet:
            self._level_point_feet()
        else:
            self._level_soles()
        feet_mid = np.mean([d.xpos[b] for b in self.mj.foot_bodies], axis=0)
        zmin = min(
            p[2] for p in (self._foot_lowest_point(i) for i in range(len(self.mj.foot_geoms)))
        )
        d.qpos[0:3] = d.qpos[0:3] - np.array([feet_mid[0], feet_mid[1], zmin])
        self._settle_on_floor()
        self.q_desired = self.q_standing.copy()
        self.foot_weights = np.ones(len(self.robot.feet))
        self.k = 0
        self._prev_tau = np.zeros(self.n)
        self._prev_ft = np.zeros((len(self.robot.feet), 2, 3))
        self._reset_noise()

    def _level_point_feet(self) -> None:
        """Rotate the base so that the plane fitted through the point feet's lowest points is
        horizontal (the SRDF standing postures put the feet in a plane to a few mm)."""
        m, d = self.model, self.data
        P = np.array([self._foot_lowest_point(i) for i in range(len(self.mj.foot_geoms))])
        if len(P) < 3:
            return
        _, _, Vt = np.linalg.svd(P - P.mean(axis=0))
        n = Vt[2] if Vt[2][2] > 0 else -Vt[2]
        tilt = _rotation_between(n, np.array([0.0, 0.0, 1.0]))
        world_R_base = d.xmat[self.mj.root_body].reshape(3, 3)
        mujoco.mju_mat2Quat(d.qpos[3:7], (tilt @ world_R_base).reshape(9))
        mujoco.mj_kinematics(m, d)

    def _level_soles(self) -> None:
        """Rotate the base so the soles lie flat (the mean outward sole normal down), both feet
        on the floor."""
        m, d = self.model, self.data
        # Level the soles: rotate the base so the mean outward sole normal points down.
        n = np.mean(
            [
                dn * d.xmat[b].reshape(3, 3)[:, 2]
                for b, dn in zip(self.mj.foot_bodies, self.mj.info["foot_down"], strict=False)
            ],
            axis=0,
        )
        world_R_base = _rotation_between(n / np.linalg.norm(n), np.array([0.0, 0.0, -1.0]))
        mujoco.mju_mat2Quat(d.qpos[3:7], world_R_base.reshape(9))
        mujoco.mj_kinematics(m, d)
        # Both feet on the floor: tilt the base about the line joining the feet's lowest points
        # (the soles of a posture are rarely exactly coplanar; Talos's differ by 0.3 mm).
        lows = [self._foot_lowest_point(i) for i in range(len(self.mj.foot_geoms))]
        if len(lows) == 2:
            dv = lows[0] - lows[1]
            flat = np.array([dv[0], dv[1], 0.0])
            if np.linalg.norm(flat) > 1e-6:
                tilt = _rotation_between(dv / np.linalg.norm(dv), flat / np.linalg.norm(flat))
                mujoco.mju_mat2Quat(d.qpos[3:7], (tilt @ world_R_base).reshape(9))
                mujoco.mj_kinematics(m, d)

    def _reset_noise(self) -> None:
        self.rng = np.random.default_rng(self.scenario.seed)
        # the IMU draws from its own stream: the other channels' noise is unchanged by it
        self.imu_rng = np.random.default_rng([self.scenario.seed, 12])
        nz = self.scenario.imu.noise
        self.imu_bias = np.concatenate(
            [
                self.imu_rng.normal(0.0, nz["gyro_bias"], 3)
                if nz["gyro_bias"] > 0
                else np.zeros(3),
                self.imu_rng.normal(0.0, nz["accel_bias"], 3)
                if nz["accel_bias"] > 0
                else np.zeros(3),
            ]
        )
        self.imu_bias_initial = self.imu_bias.copy()

    def _foot_lowest_point(self, foot: int) -> Array:
        """World point of a foot's contact geometry closest to the floor."""
        d, m = self.data, self.model
        best = np.array([0.0, 0.0, np.inf])
        for g in self.mj.foot_geoms[foot]:
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE:
                pts = (d.geom_xpos[g] - np.array([0.0, 0.0, m.geom_size[g][0]]))[None]
            else:
                R = d.geom_xmat[g].reshape(3, 3)
                pts = d.geom_xpos[g] + (R @ (_BOX_CORNERS * m.geom_size[g]).T).T
            p = pts[np.argmin(pts[:, 2])]
            if p[2] < best[2]:
                best = p
        return best

    def _settle_on_floor(self) -> None:
        """Sink the robot into the spring-damper floor until the contacts carry its weight
        (with the gravity-compensation torques applied), so that sample 0 is at rest."""
        m, d = self.model, self.data
        z_touch = float(d.qpos[2])
        weight = -self._gravity.total_mass * float(m.opt.gravity[2])
        lo, hi = 0.0, 0.01
        for _ in range(30):
            depth = 0.5 * (lo + hi)
            d.qpos[2] = z_touch - depth
            d.qvel[:] = 0.0
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            d.ctrl[self._act] = self._gravity(d, self.foot_points())
            mujoco.mj_forward(m, d)
            ft = self._foot_wrenches()
            fz = sum(
                float((d.xmat[b].reshape(3, 3) @ ft[i, 0])[2])
                for i, b in enumerate(self.mj.foot_bodies)
            )
            if fz < weight:
                lo = depth
            else:
                hi = depth
        d.qpos[2] = z_touch - 0.5 * (lo + hi)
        d.ctrl[:] = 0.0
        mujoco.mj_forward(m, d)

    def joint_inertia(self) -> Array:
        """Diagonal of MuJoCo's joint-space mass matrix (n,), armature included."""
        mujoco.mj_fullM(self.model, self.data, self._M)
        return np.diag(self._M)[self._jv].copy()

    @property
    def time(self) -> float:
        return self.k * self.scenario.dt

    def true_sample(self) -> dict[str, Array]:
        """Noise-free state at the current time (kinematics must be up to date)."""
        d = self.data
        world_R_base = d.xmat[self.mj.root_body].reshape(3, 3)
        return {
            "time": np.array(self.time),
            "q": d.qpos[self._ja].copy(),
            "dq": d.qvel[self._jv].copy(),
            "base_position": d.qpos[0:3].copy(),
            "base_quaternion": quat_wxyz_to_xyzw(d.qpos[3:7]),
            "base_angular_velocity": d.qvel[3:6].copy(),  # MuJoCo: local frame already
            "base_linear_velocity": world_R_base.T @ d.qvel[0:3],  # MuJoCo: world frame
        }

    def _noisy(self, x: Array, sigma: float) -> Array:
        return x + self.rng.normal(0.0, sigma, size=x.shape) if sigma > 0 else x

    # ------------------------------------------------------------------ pieces
    def _apply_external(self, t: float) -> list[tuple[Array, Array]]:
        """Write the external forces at t into qfrc_applied; return (world point, force)."""
        d = self.data
        d.qfrc_applied[:] = 0.0
        out = []
        zero = np.zeros(3)
        for body, point, profile in self._forces:
            p = d.xpos[body] + d.xmat[body].reshape(3, 3) @ point
            f = profile(t)
            if f[0] != 0.0 or f[1] != 0.0 or f[2] != 0.0:  # inactive forces cost nothing
                mujoco.mj_applyFT(self.model, d, f, zero, p, body, d.qfrc_applied)
            out.append((p, f))
        return out

    def _foot_wrenches(self) -> Array:
        """(k, 2, 3) floor wrench on each foot (force, moment about the sensor origin), in the
        sensor frame, from the contacts of the last ``mj_step2``/``mj_forward``."""
        m, d = self.model, self.data
        nfeet = len(self.mj.foot_bodies)
        out = np.zeros((nfeet, 2, 3))
        ncon = d.ncon
        if ncon == 0:
            return out
        con = d.contact
        geoms = np.asarray(con.geom)[:ncon]
        owner = self._foot_geom_owner[geoms]  # (ncon, 2): foot index of geom1, geom2 or -1
        F = np.zeros((ncon, 6))
        for i in range(ncon):
            if owner[i, 0] >= 0 or owner[i, 1] >= 0:
                mujoco.mj_contactForce(m, d, i, F[i])
        # Contact frame rows: normal (pointing from geom1 to geom2), tangents; the wrench
        # returned, mapped to world, is the one geom1 exerts on geom2.
        frames = np.asarray(con.frame)[:ncon].reshape(ncon, 3, 3)
        f_on_2 = np.einsum("cij,ci->cj", frames, F[:, :3])
        t_on_2 = np.einsum("cij,ci->cj", frames, F[:, 3:])
        pos = np.asarray(con.pos)[:ncon]
        for side, sign in ((1, 1.0), (0, -1.0)):
            for foot in range(nfeet):
                sel = owner[:, side] == foot
                if not sel.any():
                    continue
                b = self.mj.foot_bodies[foot]
                f = sign * f_on_2[sel]
                r = pos[sel] - d.xpos[b]
                mom = _cross(r, f).sum(axis=0) + sign * t_on_2[sel].sum(axis=0)
                sensor_R_world = d.xmat[b].reshape(3, 3).T
                out[foot, 0] += sensor_R_world @ f.sum(axis=0)
                out[foot, 1] += sensor_R_world @ mom
        return out

    def _foot_wrenches_world(self, ft: Array) -> tuple[Array, Array]:
        """(n_feet, 3) ground force on each foot and (n_feet, 3) moment about the foot frame's
        origin, world frame, from the sensor-frame wrenches of :meth:`_foot_wrenches` (noise
        and offset free). Point feet: zero moments (their force is the contact sphere's,
        whose centre is the foot frame; the moment ``r × f_t`` of the friction force about
        the centre, radius r, is not a point-foot quantity)."""
        d = self.data
        R = np.array([d.xmat[b].reshape(3, 3) for b in self.mj.foot_bodies])
        f = np.einsum("fij,fj->fi", R, ft[:, 0])
        n = np.zeros_like(f) if self.point_feet else np.einsum("fij,fj->fi", R, ft[:, 1])
        return f, n

    def _truth(self, applied: list[tuple[Array, Array]]) -> tuple[Array, Array, Array]:
        """(tau_int (n,), force in F0 (3,), moment about F0's origin in F0 (3,))."""
        d = self.data
        if not any(f.any() for _, f in applied):
            return np.zeros(self.n), np.zeros(3), np.zeros(3)
        tau = np.zeros(self.nv)
        f_sum = np.zeros(3)
        n_sum = np.zeros(3)
        base = self.mj.root_body
        p0 = d.xpos[base]
        for (body, _, _), (p, f) in zip(self._forces, applied, strict=False):
            if not f.any():
                continue
            mujoco.mj_jac(self.model, d, self._jacp, None, p, body)
            tau += self._jacp.T @ f
            f_sum += f
            n_sum += _cross(p - p0, f)
        mujoco.mj_fullM(self.model, d, self._M)
        Mbb = self._M[:6, :6]
        Mjb = self._M[np.ix_(self._jv, np.arange(6))]
        tau_int = tau[self._jv] - Mjb @ np.linalg.solve(Mbb, tau[:6])
        base_R_world = d.xmat[base].reshape(3, 3).T
        return tau_int, base_R_world @ f_sum, base_R_world @ n_sum

    def foot_points(self) -> Array:
        """(n_feet, 3) world points where the gravity compensation puts the foot wrenches:
        the sole origins, the lowest points of point feet's spheres."""
        d = self.data
        P = np.array([d.xpos[b] for b in self.mj.foot_bodies])
        if self.point_feet:
            P[:, 2] -= self._foot_radius
        return P

    def control(self) -> Array:
        """Motor torques (n,) from the current (true) state and :attr:`q_desired`."""
        d = self.data
        tau = self._gravity(d, self.foot_points(), self.foot_weights)
        q = d.qpos[self._ja]
        dq = d.qvel[self._jv]
        tau = tau + self.gains.kp * (self.q_desired - q) - self.gains.kd * dq
        return np.clip(tau, -self._tau_limit, self._tau_limit)

    # ------------------------------------------------------------------ stepping
    def step(self) -> dict[str, Array]:
        """Advance one control period; return the log row of sample k (then k += 1)."""
        m, d, sc = self.model, self.data, self.scenario
        t = self.time
        mujoco.mj_step1(m, d)  # positions/velocities at t_k, inertia, contacts
        true = self.true_sample()
        nz = sc.noise
        row: dict[str, Array] = {
            "time": np.array(t),
            "q": self._noisy(true["q"], nz.q),
            "dq": self._noisy(true["dq"], nz.dq),
            "base_position": true["base_position"],
            "base_quaternion": true["base_quaternion"],
            "base_angular_velocity": self._noisy(
                true["base_angular_velocity"], nz.base_angular_velocity
            ),
            "base_linear_velocity": self._noisy(
                true["base_linear_velocity"], nz.base_linear_velocity
            ),
        }
        row.update({f"truth_{k}": v for k, v in true.items() if k.startswith("base_")})
        if self._base_motion is not None:
            self.q_desired = self._base_motion(self, row)
        if self._motions:
            qd = (self.q_standing if self._base_motion is None else self.q_desired).copy()
            for j, mo in self._motions:
                qd[j] += mo(t)
            self.q_desired = qd
        if self.hook is not None:
            measured = dict(row)
            measured["prev_tau_motor"] = self._prev_tau
            measured["prev_ft_force"] = self._prev_ft[:, 0]
            measured["prev_ft_moment"] = self._prev_ft[:, 1]
            qd = self.hook(self, measured)
            if qd is not None:
                qd = np.asarray(qd, dtype=float)
                if qd.shape != (self.n,) or not np.all(np.isfinite(qd)):
                    raise ContactResidualsError(
                        f"step hook must return a finite q_desired of shape ({self.n},)"
                    )
                self.q_desired = qd
        tau = self.control()
        applied = self._apply_external(t)
        tau_int, f0, n0 = self._truth(applied)
        visc, coul, vscale = self._friction
        d.ctrl[self._act] = tau - friction_torque(visc, coul, vscale, true["dq"])
        mujoco.mj_step2(m, d)
        ft = self._foot_wrenches()  # contacts and kinematics of t_k, forces of the step
        foot_f, foot_n = self._foot_wrenches_world(ft)
        ft = ft + self._ft_offset  # sensor offsets of the true robot (zero without model error)
        imu = self._imu_sample()
        qacc = d.qacc[self._jv].copy()
        for _ in range(sc.sim.substeps - 1):
            mujoco.mj_step1(m, d)
            self._apply_external(t)
            mujoco.mj_step2(m, d)
        self._prev_tau = tau
        self._prev_ft = ft
        self.k += 1
        row["tau_motor"] = self._noisy(tau, nz.tau_motor)
        if self.foot_ft:
            row["ft_force"] = self._noisy(ft[:, 0], nz.ft_force)
            row["ft_moment"] = self._noisy(ft[:, 1], nz.ft_moment)
        row["truth_foot_forces_world"] = foot_f
        row["truth_foot_moments_world"] = foot_n
        row["imu_angular_velocity"] = imu[0:3]
        row["imu_linear_acceleration"] = imu[3:6]
        row["truth_tau_int"] = tau_int
        row["truth_ext_force_base"] = f0
        row["truth_ext_moment_base"] = n0
        row["truth_contact_forces_world"] = (
            np.array([f for _, f in applied]) if applied else np.zeros((0, 3))
        )
        row["_qacc"] = qacc
        row["_tau_true"] = tau
        return row

    def _imu_sample(self) -> Array:
        """Gyro and accelerometer of sample k (the gyro at t_k, the accelerometer the
        acceleration of the step from t_k), with white noise and the drifting biases."""
        d = self.data
        ga, aa = self._imu_adr
        out = np.concatenate([d.sensordata[ga : ga + 3], d.sensordata[aa : aa + 3]])
        nz = self.scenario.imu.noise
        rng = self.imu_rng
        white = np.array([nz["gyro_noise"]] * 3 + [nz["accel_noise"]] * 3)
        walk = np.array([nz["gyro_bias_walk"]] * 3 + [nz["accel_bias_walk"]] * 3)
        out += self.imu_bias
        if white.any():
            out += rng.normal(0.0, 1.0, 6) * white
        if walk.any():
            self.imu_bias = self.imu_bias + rng.normal(0.0, 1.0, 6) * walk * np.sqrt(
                self.scenario.dt
            )
        return out

    def run(self, progress: bool = False) -> dict[str, np.ndarray]:
        """Run the whole scenario from the current state; return the log (see module doc)."""
        T = self.scenario.n_samples - self.k
        rows: dict[str, list[Array]] = {}
        it: Any = range(T)
        if progress:
            from tqdm import tqdm

            it = tqdm(
                it,
                desc=f"simulate {self.scenario.name or self.robot.name}",
                unit="step",
                mininterval=0.5,
            )
        for _ in it:
            row = self.step()
            for key, v in row.items():
                rows.setdefault(key, []).append(v)
            if not np.all(np.isfinite(row["q"])):
                raise ContactResidualsError(
                    f"simulation diverged at t = {row['time']:.3f} s (non-finite state)"
                )
        log: dict[str, np.ndarray] = {k: np.asarray(v) for k, v in rows.items()}
        qacc = log.pop("_qacc")
        log.pop("_tau_true")
        log["joint_names"] = np.array(self.robot.joint_names, dtype=np.str_)
        if self.foot_ft:
            log["ft_frames"] = np.array(self.robot.feet, dtype=np.str_)
        log["truth_foot_frames"] = np.array(self.robot.feet, dtype=np.str_)
        log["imu_frame"] = np.array(self.imu_frame, dtype=np.str_)
        if not self.scenario.imu.base_state:
            for key in [k for k in log if k.startswith("base_")]:
                del log[key]
        log["truth_contact_links"] = np.array(self._force_links, dtype=np.str_).reshape(-1)
        log["truth_contact_points_local"] = np.array(
            [p for _, p, _ in self._forces], dtype=float
        ).reshape(-1, 3)
        log["truth_contact_forces_world"] = log["truth_contact_forces_world"].reshape(
            T, len(self._forces), 3
        )
        log["metadata"] = np.array(json.dumps(self.metadata(qacc)), dtype=np.str_)
        return log

    def metadata(self, qacc: Array | None = None) -> dict[str, Any]:
        """Everything needed to reproduce or interpret the run (JSON-serializable)."""
        sc = self.scenario
        names = self.robot.joint_names
        arm = {n: float(a) for n, a in zip(names, self.mj.armature, strict=True) if a}
        meta: dict[str, Any] = {
            "robot": self.robot.name,
            "urdf": self.robot.urdf_path,
            "scenario": sc.name,
            "scenario_source": sc.source,
            "description": sc.description,
            "dt": sc.dt,
            "duration": sc.duration,
            "sim_timestep": sc.dt / sc.sim.substeps,
            "substeps": sc.sim.substeps,
            "integrator": sc.sim.integrator,
            "mujoco_version": mujoco.__version__,
            "seed": sc.seed,
            "noise": sc.noise.as_dict(),
            "imu": {
                "frame": self.imu_frame,
                "noise": dict(sc.imu.noise),
                "bias_initial": self.imu_bias_initial.tolist(),
                "base_state_written": sc.imu.base_state,
            },
            "foot_ft": bool(self.foot_ft),
            "foot_kind": self.robot.foot_kind,
            "base_motion": None
            if sc.base_motion is None
            else {
                k: (list(v) if isinstance(v, tuple) else v)
                for k, v in sc.base_motion.__dict__.items()
            },
            "motions": [
                {
                    "joint": mo.joint,
                    "amplitude": mo.amplitude,
                    "frequency": mo.frequency,
                    "start": mo.start,
                    "stop": None if math.isinf(mo.stop) else mo.stop,
                }
                for mo in sc.motions
            ],  # fmt: skip
            "armature": arm,
            "damping": sc.sim.damping or 0.0,
            "frictionloss": sc.sim.frictionloss or 0.0,
            "ground": {
                "stiffness": sc.sim.ground_stiffness,
                "damping": sc.sim.ground_damping,
                "friction": sc.sim.friction,
                "solref": [-sc.sim.ground_stiffness, -sc.sim.ground_damping],
            },
            "controller": {
                "frequency": sc.controller.frequency,
                "damping_ratio": sc.controller.damping_ratio,
                "kp_bound": sc.controller.kp_bound,
                "kd_bound": sc.controller.kd_bound,
                "gravity_compensation": sc.controller.gravity_compensation,
                "torque_limit": sc.controller.torque_limit,
                "kp": dict(zip(names, np.round(self.gains.kp, 6).tolist(), strict=True)),
                "kd": dict(zip(names, np.round(self.gains.kd, 6).tolist(), strict=True)),
            },
            "posture": dict(zip(names, self.q_standing.tolist(), strict=True)),
            "forces": [
                {
                    "link": link,
                    "point": p.tolist(),
                    "profile": prof.kind,
                    "vector": prof.vector.tolist(),
                    "offset": prof.offset.tolist(),
                    "frequency": prof.frequency,
                    "phase": prof.phase,
                    "t0": prof.t0,
                    "t1": prof.t1,
                    "t2": prof.t2,
                    "start": prof.start,
                    "stop": None if math.isinf(prof.stop) else prof.stop,
                }
                for link, (_, p, prof) in zip(self._force_links, self._forces, strict=False)
            ],
            "conventions": {
                "tau_motor": "torque applied over [t_k, t_k+dt) (zero-order hold)",
                "external_forces": "f(t_k) held over [t_k, t_k+dt), point fixed in the link",
                "ft": "floor wrench on the foot at t_k, sensor frame, moment about its origin",
                "truth": "external forces acting at t_k; noise-free",
                "truth_foot": "ground wrench on each foot at t_k (the ft one, offset and noise "
                "free), world frame, moment about the foot frame origin (0 for point feet)",
                "base_quaternion": "x, y, z, w (world_R_base)",
            },
            "model": {k: v for k, v in self.mj.info.items()},
        }
        me = sc.model_error
        if me != type(me)() or self.true_inertials is not None:
            visc, coul, vscale = self._friction
            meta["model_error"] = {
                "seed": me.seed,
                "mass": me.mass,
                "com": me.com,
                "inertia": me.inertia,
                "friction": {
                    "viscous": dict(zip(names, visc.tolist(), strict=True)),
                    "coulomb": dict(zip(names, coul.tolist(), strict=True)),
                    "velocity_scale": vscale,
                },
                "ft_offsets": {
                    f: {
                        "force": self._ft_offset[s, 0].tolist(),
                        "moment": self._ft_offset[s, 1].tolist(),
                    }
                    for s, f in enumerate(self.robot.feet)
                },
                "inertials": {
                    link: {"mass": m_, "com": c_.tolist(), "inertia": I_.tolist()}
                    for link, (m_, c_, I_) in (self.true_inertials or {}).items()
                },
            }
        if qacc is not None and arm:
            a_tau = qacc * self.mj.armature  # torque an armature-free model would miss
            meta["armature_torque_rms"] = {
                n: float(np.sqrt(np.mean(a_tau[:, i] ** 2)))
                for i, n in enumerate(self.robot.joint_names)
                if self.mj.armature[i]
            }
            meta["armature_torque_max"] = float(np.abs(a_tau).max())
        return meta


def simulate(
    scenario: Scenario | str,
    progress: bool = False,
    *,
    hook: StepHook | None = None,
    robot: RobotModel | None = None,
) -> dict[str, np.ndarray]:
    """Run a scenario and return its log (DESIGN.md "Robot log" + "Ground truth" + metadata).

    Args:
        scenario: a :class:`Scenario`, a scenario file path or a bundled scenario name.
        progress: show a progress bar.
        hook: optional step hook (see :data:`StepHook`).
        robot: optional pre-loaded robot model.
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    base = scenario.sim.base
    robot = robot or load_robot(scenario.robot, fixed_base=base == "fixed")
    if base == "floating" and not robot.floating:
        raise ContactResidualsError(
            f"[sim] base = 'floating' but robot {robot.name!r} is fixed-base"
        )
    if not robot.floating:
        if hook is not None:
            raise ContactResidualsError("step hooks are for floating-base robots")
        from contact_residuals.sim.fixed_base import FixedBaseSimulator

        return FixedBaseSimulator(scenario, robot).run(progress=progress)
    return Simulator(scenario, robot=robot, hook=hook).run(progress=progress)
