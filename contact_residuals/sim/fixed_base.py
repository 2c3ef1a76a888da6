"""MuJoCo simulation of a fixed-base robot (an arm on its mount) with pushes and truth.

The root link is welded upright at the world origin (F0 = world; no free joint, no floor, no
feet). The controller holds the scenario's posture (plus its ``[[motions]]``) with a joint
PD whose gains follow ``[controller]`` (``frequency``, ``damping_ratio``: kp = M_ii ω²,
kd = 2 ζ M_ii ω from MuJoCo's own joint inertia at the start) plus MuJoCo's bias force
(gravity, Coriolis: ``qfrc_bias``), computed by the simulator, not by the estimator.

Timing as :class:`~contact_residuals.sim.simulator.Simulator`: sample k is the state at t_k;
the motor torque and the pushes of sample k act over [t_k, t_k+1) ("previous" hold).
The log carries no base and no IMU keys (a fixed-base log, DESIGN.md). Truth:
``truth_tau_int`` = Σ Jᵀ f of the pushes (MuJoCo's ``mj_jac``: on a fixed base the joint
torques of the unknown contacts, the target of eq. 7's residual), ``truth_contact_*`` as for
floating robots; ``truth_ext_*_base`` (the mount's share) are not written.
"""

from __future__ import annotations

import json
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from contact_residuals.dynamics.model import RobotModel
from contact_residuals.errors import ContactResidualsError
from contact_residuals.sim.controller import standing_posture
from contact_residuals.sim.mjmodel import build_mujoco_model, urdf_inertials
from contact_residuals.sim.model_error import friction_torque, perturb_inertials
from contact_residuals.sim.scenario import Scenario

Array = NDArray[np.float64]

__all__ = ["FixedBaseSimulator"]


class FixedBaseSimulator:
    """A scenario on a fixed-base robot (module docstring)."""

    def __init__(self, scenario: Scenario, robot: RobotModel) -> None:
        if robot.floating:
            raise ContactResidualsError(f"robot {robot.name!r} is floating-base")
        if scenario.imu.frame:
            raise ContactResidualsError("[imu] is for floating-base robots (a fixed base has none)")
        self.scenario = sc = scenario
        self.robot = robot
        me = sc.model_error
        self.true_inertials = (
            perturb_inertials(urdf_inertials(robot), me) if me.perturbs_inertia else None
        )
        self.mj = build_mujoco_model(
            robot,
            timestep=sc.dt / sc.sim.substeps,
            armature=sc.sim.armature,
            damping=sc.sim.damping,
            frictionloss=sc.sim.frictionloss,
            integrator=sc.sim.integrator,
            inertials=self.true_inertials,
            fixed_base=True,
        )
        self.model = self.mj.model
        self.data = mujoco.MjData(self.model)
        self.n = robot.n
        self._ja, self._jv, self._act = self.mj.qpos_adr, self.mj.dof_adr, self.mj.actuator_ids
        self.q_hold = standing_posture(robot, sc.posture)
        self._motions = [(robot.joint_index(mo.joint), mo) for mo in sc.motions]
        self._forces = [
            (self.mj.body_id(f.link), np.asarray(f.point, dtype=float), f.profile)
            for f in sc.forces
        ]
        self._force_links = [f.link for f in sc.forces]
        self._jacp = np.zeros((3, self.model.nv))
        self._M = np.zeros((self.model.nv, self.model.nv))
        names = robot.joint_names

        def per_joint(v: dict[str, float] | float) -> Array:
            if isinstance(v, dict):
                return np.array([float(v.get(j, 0.0)) for j in names])
            return np.full(self.n, float(v))

        # joint friction of the true robot (model error), as the floating simulator has it
        self._friction = (per_joint(me.viscous), per_joint(me.coulomb), me.coulomb_velocity_scale)
        self.rng = np.random.default_rng(sc.seed)
        self._reset()

    def _reset(self) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self._ja] = self.q_hold
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, self._M)
        Mii = np.diag(self._M)[self._jv]
        c = self.scenario.controller
        w = 2.0 * np.pi * c.frequency
        self.kp = Mii * w**2
        self.kd = 2.0 * c.damping_ratio * Mii * w
        for name, v in (c.kp or {}).items():
            self.kp[self.robot.joint_index(name)] = v
        for name, v in (c.kd or {}).items():
            self.kd[self.robot.joint_index(name)] = v

    def _noisy(self, x: Array, sigma: float) -> Array:
        return x + self.rng.normal(0.0, sigma, np.shape(x)) if sigma > 0 else x.copy()

    def run(self, progress: bool = False) -> dict[str, np.ndarray]:
        """Run the whole scenario; return the log (no base keys; truth as module docstring)."""
        m, d, sc = self.model, self.data, self.scenario
        T, n, nf = sc.n_samples, self.n, len(self._forces)
        nz = sc.noise
        out: dict[str, Any] = {
            "time": np.arange(T) * sc.dt,
            "q": np.zeros((T, n)),
            "dq": np.zeros((T, n)),
            "tau_motor": np.zeros((T, n)),
            "truth_tau_int": np.zeros((T, n)),
            "truth_contact_forces_world": np.zeros((T, nf, 3)),
        }
        visc, coul, vscale = self._friction
        zero3 = np.zeros(3)
        for k in range(T):
            t = k * sc.dt
            mujoco.mj_step1(m, d)  # state, kinematics, bias forces at t_k
            q, dq = d.qpos[self._ja].copy(), d.qvel[self._jv].copy()
            q_des = self.q_hold.copy()
            for j, mo in self._motions:
                q_des[j] += mo(t)
            tau = self.kp * (q_des - q) - self.kd * dq + d.qfrc_bias[self._jv]
            d.qfrc_applied[:] = 0.0
            tau_int = np.zeros(self.model.nv)
            for i, (body, point, profile) in enumerate(self._forces):
                f = profile(t)
                out["truth_contact_forces_world"][k, i] = f
                if f[0] != 0.0 or f[1] != 0.0 or f[2] != 0.0:
                    p = d.xpos[body] + d.xmat[body].reshape(3, 3) @ point
                    mujoco.mj_applyFT(m, d, f, zero3, p, body, d.qfrc_applied)
                    mujoco.mj_jac(m, d, self._jacp, None, p, body)
                    tau_int += self._jacp.T @ f
            d.ctrl[self._act] = tau - friction_torque(visc, coul, vscale, dq)
            mujoco.mj_step2(m, d)
            for _ in range(sc.sim.substeps - 1):
                mujoco.mj_step1(m, d)
                mujoco.mj_step2(m, d)
            out["q"][k] = self._noisy(q, nz.q)
            out["dq"][k] = self._noisy(dq, nz.dq)
            out["tau_motor"][k] = self._noisy(tau, nz.tau_motor)
            out["truth_tau_int"][k] = tau_int[self._jv]
            if not np.all(np.isfinite(q)):
                raise ContactResidualsError(f"simulation diverged at t = {t:.3f} s")
        out["joint_names"] = np.array(self.robot.joint_names, dtype=np.str_)
        out["ft_frames"] = np.zeros(0, dtype="<U1")
        out["ft_force"] = np.zeros((T, 0, 3))
        out["ft_moment"] = np.zeros((T, 0, 3))
        out["truth_contact_links"] = np.array(self._force_links, dtype=np.str_).reshape(-1)
        out["truth_contact_points_local"] = np.array(
            [p for _, p, _ in self._forces], dtype=float
        ).reshape(-1, 3)
        out["metadata"] = np.array(json.dumps(self.metadata()), dtype=np.str_)
        return out

    def metadata(self) -> dict[str, Any]:
        sc = self.scenario
        return {
            "robot": self.robot.name,
            "urdf": self.robot.urdf_path,
            "base": "fixed",
            "scenario": sc.name,
            "scenario_source": sc.source,
            "description": sc.description,
            "seed": sc.seed,
            "dt": sc.dt,
            "substeps": sc.sim.substeps,
            "noise": sc.noise.as_dict(),
            "tau_motor_hold": "previous",
            "conventions": {
                "tau_motor": "zero-order hold over [t_k, t_k+1)",
                "truth": "external forces acting at t_k; noise-free",
                "truth_tau_int": "sum of J^T f of the pushes (MuJoCo mj_jac, fixed base)",
            },
            "controller": {"kp": self.kp.tolist(), "kd": self.kd.tolist()},
        }
