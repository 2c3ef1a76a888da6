"""An independent floating-base simulator for tests: Pinocchio's ``aba`` + RK4.

Nothing here uses contact_residuals' dynamics: forward dynamics, Jacobians and the mass
matrix for the ground truth all come from Pinocchio. The truth of the internal residual is
the Schur projection ``τ_j − M_jb M_bb⁻¹ τ_b`` of the full generalized force ``Jᵀ f``
(which equals ``J_fbᵀ f`` of eq. 12), the truth of the external residual is the unknown
wrench expressed in F0 about F0's origin.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from contact_residuals import RobotModel


@dataclass
class PointForce:
    """A world-frame force ``force(t)`` at a point of a URDF link (link frame)."""

    link: str
    point: np.ndarray
    force: Callable[[float], np.ndarray]


@dataclass
class SensedWrench:
    """A wrench at a URDF frame measured by an F/T sensor: ``(force(t), moment(t))`` in the
    sensor frame, moment about its origin."""

    frame: str
    wrench: Callable[[float], tuple[np.ndarray, np.ndarray]]


@dataclass
class PinLog:
    time: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    quat: np.ndarray
    w0: np.ndarray
    vl0: np.ndarray
    pos: np.ndarray
    tau: np.ndarray
    ft_force: np.ndarray
    ft_moment: np.ndarray
    truth_tau_int: np.ndarray
    truth_ext: np.ndarray  # [moment; force] in F0
    truth_tau_classical: np.ndarray = field(default_factory=lambda: np.zeros(0))  # J_0ᵀ f


def _joint_ids(robot: RobotModel) -> list[int]:
    pm = robot.pinocchio_model
    return [pm.getJointId(name) for name in robot.joint_names]


def simulate(
    robot: RobotModel,
    duration: float,
    dt: float = 1e-3,
    substeps: int = 4,
    unknown: tuple[PointForce, ...] = (),
    sensed: tuple[SensedWrench, ...] = (),
    torque: Callable[[float, np.ndarray, np.ndarray], np.ndarray] | None = None,
    q0: np.ndarray | None = None,
    v0: np.ndarray | None = None,
    time_jitter: float = 0.0,
    seed: int = 0,
) -> PinLog:
    """Integrate the free-floating robot with RK4 (``substeps`` per sample).

    ``torque(t, q_pin, v_pin)`` is evaluated at each sample and held until the next one
    (zero-order hold, as a digital controller applies it). With ``time_jitter`` > 0 each
    sample period is drawn uniformly in dt·(1 ± jitter).
    """
    pm = robot.pinocchio_model
    pd = pm.createData()
    rng = np.random.default_rng(seed)
    q = pin.neutral(pm) if q0 is None else q0.copy()
    v = np.zeros(pm.nv) if v0 is None else v0.copy()
    first = 2
    jid = _joint_ids(robot)
    idx_v = [pm.joints[j].idx_v for j in jid]
    idx_q = [pm.joints[j].idx_q for j in jid]
    frames_u = [(pm.getFrameId(f.link), f) for f in unknown]
    frames_s = [(pm.getFrameId(s.frame), s) for s in sensed]

    def fext_of(t: float, q: np.ndarray) -> tuple[pin.StdVec_Force, np.ndarray, np.ndarray]:
        pin.forwardKinematics(pm, pd, q)
        pin.updateFramePlacements(pm, pd)
        fext = pin.StdVec_Force()
        for _ in range(pm.njoints):
            fext.append(pin.Force.Zero())
        tau_gen_unknown = np.zeros(pm.nv)
        ext_F0 = np.zeros(6)
        oMb = pd.oMi[1]
        for fid, pf in frames_u:
            fr = pm.frames[fid]
            j = fr.parentJoint
            oMi = pd.oMi[j]
            f_w = np.asarray(pf.force(t), dtype=float)
            p_i = fr.placement.act(pf.point)  # point in the joint frame
            f_i = oMi.rotation.T @ f_w
            F = pin.Force(f_i, np.cross(p_i, f_i))
            fext[j] = fext[j] + F
            p_w = oMi.act(p_i)
            p_b = oMb.actInv(p_w)
            f_b = oMb.rotation.T @ f_w
            ext_F0 += np.concatenate([np.cross(p_b, f_b), f_b])
        for fid, sw in frames_s:
            fr = pm.frames[fid]
            j = fr.parentJoint
            f_s, m_s = sw.wrench(t)
            # sensor frame → joint frame: R = iR_s, p = origin of s in i
            R, p = fr.placement.rotation, fr.placement.translation
            f_i = R @ f_s
            m_i = R @ m_s + np.cross(p, f_i)
            fext[j] = fext[j] + pin.Force(f_i, m_i)
        return fext, tau_gen_unknown, ext_F0

    def accel(t: float, q: np.ndarray, v: np.ndarray, tau_j: np.ndarray) -> np.ndarray:
        fext, _, _ = fext_of(t, q)
        tau_full = np.zeros(pm.nv)
        tau_full[idx_v] = tau_j
        return pin.aba(pm, pd, q, v, tau_full, fext).copy()

    def truth(t: float, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        fext, _, ext_F0 = fext_of(t, q)
        # generalized force of the unknown forces only
        tau_full = np.zeros(pm.nv)
        pin.computeJointJacobians(pm, pd, q)
        for fid, pf in frames_u:
            fr = pm.frames[fid]
            j = fr.parentJoint
            oMi = pd.oMi[j]
            f_w = np.asarray(pf.force(t), dtype=float)
            p_i = fr.placement.act(pf.point)
            f_i = oMi.rotation.T @ f_w
            J = pin.getJointJacobian(pm, pd, j, pin.ReferenceFrame.LOCAL)
            tau_full += J.T @ np.concatenate([f_i, np.cross(p_i, f_i)])
        M = pin.crba(pm, pd, q)
        M = np.triu(M) + np.triu(M, 1).T
        Mbb, Mjb = M[:6, :6], M[6:, :6]
        tau_int = tau_full[6:] - Mjb @ np.linalg.solve(Mbb, tau_full[:6])
        sel = np.array(idx_v)
        return tau_int[sel - 6], ext_F0, tau_full[sel]

    T = int(round(duration / dt)) + 1
    n = robot.n
    log = {
        k: []
        for k in (
            "time",
            "q",
            "dq",
            "quat",
            "w0",
            "vl0",
            "pos",
            "tau",
            "ftf",
            "ftm",
            "ti",
            "te",
            "tc",
        )
    }
    t = 0.0
    for k in range(T):
        tau_j = torque(t, q, v) if torque is not None else np.zeros(n)
        ti, te, tc = truth(t, q)
        log["time"].append(t)
        qq = np.array(
            [
                q[i] if not robot.continuous[b + 1] else np.arctan2(q[i + 1], q[i])
                for b, i in enumerate(idx_q)
            ]
        )
        log["q"].append(qq)
        log["dq"].append(v[idx_v].copy())
        log["quat"].append(q[3:7].copy())
        log["vl0"].append(v[:3].copy())
        log["w0"].append(v[3:6].copy())
        log["pos"].append(q[:3].copy())
        log["tau"].append(tau_j.copy())
        ff, mm = [], []
        for _, sw in frames_s:
            f_s, m_s = sw.wrench(t)
            ff.append(f_s)
            mm.append(m_s)
        log["ftf"].append(np.array(ff).reshape(len(frames_s), 3))
        log["ftm"].append(np.array(mm).reshape(len(frames_s), 3))
        log["ti"].append(ti)
        log["te"].append(te)
        log["tc"].append(tc)
        if k == T - 1:
            break
        h = dt * (1.0 + time_jitter * rng.uniform(-1, 1)) if time_jitter else dt
        hs = h / substeps
        for _ in range(substeps):
            a1 = accel(t, q, v, tau_j)
            q2 = pin.integrate(pm, q, v * hs / 2)
            v2 = v + a1 * hs / 2
            a2 = accel(t + hs / 2, q2, v2, tau_j)
            q3 = pin.integrate(pm, q, v2 * hs / 2)
            v3 = v + a2 * hs / 2
            a3 = accel(t + hs / 2, q3, v3, tau_j)
            q4 = pin.integrate(pm, q, v3 * hs)
            v4 = v + a3 * hs
            a4 = accel(t + hs, q4, v4, tau_j)
            q = pin.integrate(pm, q, (v + 2 * v2 + 2 * v3 + v4) * hs / 6)
            v = v + (a1 + 2 * a2 + 2 * a3 + a4) * hs / 6
            t += hs
        q[3:7] /= np.linalg.norm(q[3:7])
    _ = first
    return PinLog(
        time=np.array(log["time"]),
        q=np.array(log["q"]),
        dq=np.array(log["dq"]),
        quat=np.array(log["quat"]),
        w0=np.array(log["w0"]),
        vl0=np.array(log["vl0"]),
        pos=np.array(log["pos"]),
        tau=np.array(log["tau"]),
        ft_force=np.array(log["ftf"]),
        ft_moment=np.array(log["ftm"]),
        truth_tau_int=np.array(log["ti"]),
        truth_ext=np.array(log["te"]),
        truth_tau_classical=np.array(log["tc"]),
    )


def first_order_filter(time: np.ndarray, x: np.ndarray, gain: float | np.ndarray) -> np.ndarray:
    """ṙ = K (x − r), r(0) = 0, exactly for x linear between samples (reference filter)."""
    r = np.zeros_like(x)
    K = np.broadcast_to(np.asarray(gain, dtype=float), x.shape[1:])
    for k in range(1, len(time)):
        dt = time[k] - time[k - 1]
        a = np.exp(-K * dt)
        # exact response to a linear input ramp from x[k-1] to x[k]
        b = (1 - a) / (K * dt)
        r[k] = a * r[k - 1] + (1 - b) * x[k] + (b - a) * x[k - 1]
    return r


def relative_rms(estimate: np.ndarray, truth: np.ndarray) -> float:
    """‖e‖rms / ‖truth‖rms over all samples and channels."""
    return float(
        np.sqrt(np.mean((estimate - truth) ** 2)) / max(np.sqrt(np.mean(truth**2)), 1e-300)
    )
