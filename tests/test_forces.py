"""Force estimation at known points: eq. 19, eq. 20 (point forces and wrenches), eq. 15.

The residuals are built from Pinocchio's Jacobians and mass matrix (independent of the
project's dynamics): ``r_int = τ_j − M_jb M_bb⁻¹ τ_b`` with ``τ = Jᵀ f`` (the floating
projection of eq. 12), ``r_ext = [p × f; f]`` in F0 (eq. 17).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import contact_residuals as cr
from contact_residuals.contacts.forces import (
    classical_contact_forces,
    contact_forces,
    single_contact_force,
)
from contact_residuals.dynamics.floating_base import floating_base_terms
from contact_residuals.dynamics.spatial import quaternion_to_rotation
from contact_residuals.dynamics.virtual_model import fixed_base_terms, virtual_joint_model
from contact_residuals.errors import ContactResidualsError


def make_state(robot: cr.RobotModel, seed: int = 0) -> cr.RobotState:
    rng = np.random.default_rng(seed)
    quat = rng.normal(size=4) * np.array([0.1, 0.1, 0.3, 1.0])
    quat[3] = abs(quat[3]) + 1.0
    quat /= np.linalg.norm(quat)
    return cr.RobotState(
        robot.reference_posture() + rng.normal(0, 0.1, robot.n),
        rng.normal(0, 0.2, robot.n),
        quat,
        rng.normal(0, 0.1, 3),
        rng.normal(0, 0.1, 3),
        np.array([0.1, -0.2, 1.0]),
    )


def pin_point_residuals(
    robot: cr.RobotModel,
    state: cr.RobotState,
    contacts: list[tuple[str, np.ndarray, np.ndarray]],
) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """(r_int, r_ext, world points) of point forces (frame, point in frame, force in world)."""
    pm = robot.pinocchio_model
    data = pm.createData()
    qp, _ = robot.pinocchio_configuration(state)
    pin.computeJointJacobians(pm, data, qp)
    pin.framesForwardKinematics(pm, data, qp)
    M = pin.crba(pm, data, qp)
    M = np.triu(M) + np.triu(M, 1).T
    tau = np.zeros(pm.nv)
    w_sum = np.zeros(6)
    base = data.oMi[1]
    pts = []
    for frame, p_f, f_w in contacts:
        fid = pm.getFrameId(frame)
        oMf = data.oMf[fid]
        p_w = oMf.act(np.asarray(p_f, dtype=float))
        pts.append(p_w)
        jid = pm.frames[fid].parentJoint
        J = pin.getJointJacobian(pm, data, jid, pin.WORLD)  # spatial, world origin
        # linear velocity of the world point: v + ω × p  (WORLD convention)
        Jp = J[:3] - pin.skew(p_w) @ J[3:]
        tau += Jp.T @ f_w
        R = base.rotation
        p_b = R.T @ (p_w - base.translation)
        f_b = R.T @ f_w
        w_sum += np.concatenate([np.cross(p_b, f_b), f_b])
    tau_int = tau[6:] - M[6:, :6] @ np.linalg.solve(M[:6, :6], tau[:6])
    return tau_int, w_sum, pts


def test_eq19_single_force_rotated_to_world(talos: cr.RobotModel) -> None:
    quat = np.array([0.2, -0.1, 0.3, 0.9])
    quat /= np.linalg.norm(quat)
    r_ext = np.array([1.0, 2.0, 3.0, 10.0, -5.0, 2.0])
    res = single_contact_force(r_ext, quat)
    R = quaternion_to_rotation(quat)
    np.testing.assert_allclose(res.force_base, r_ext[3:])
    np.testing.assert_allclose(res.force_world, R @ r_ext[3:])
    np.testing.assert_allclose(res.moment_base, r_ext[:3])
    assert res.magnitude == pytest.approx(np.linalg.norm(r_ext[3:]))
    with pytest.raises(ContactResidualsError, match="r_ext"):
        single_contact_force(np.zeros(5), quat)


def test_eq20_recovers_two_known_forces(talos: cr.RobotModel) -> None:
    state = make_state(talos, 1)
    f1 = np.array([5.0, -20.0, 7.0])
    f2 = np.array([-12.0, 3.0, 30.0])
    c1 = ("arm_left_7_link", np.array([0.02, 0.01, -0.05]))
    c2 = ("arm_right_4_link", np.array([-0.01, 0.03, 0.0]))
    r_int, r_ext, pts = pin_point_residuals(talos, state, [(c1[0], c1[1], f1), (c2[0], c2[1], f2)])
    terms = floating_base_terms(talos, state)
    res = contact_forces(
        talos,
        terms,
        r_int,
        r_ext,
        [c1, c2],
        state.base_quaternion,
        base_position=state.base_position,
    )
    np.testing.assert_allclose(res.forces_world, np.array([f1, f2]), atol=1e-8)
    np.testing.assert_allclose(res.points_world, np.array(pts), atol=1e-10)
    assert res.residual_norm < 1e-8
    assert res.rank == 6 and np.isfinite(res.condition_number) and res.condition_number > 1
    assert res.smallest_singular_value > 1e-3
    # 6-D wrenches at the same points: the moments come out zero
    resw = contact_forces(
        talos, terms, r_int, r_ext, [c1, c2], state.base_quaternion, wrenches=True
    )
    np.testing.assert_allclose(resw.forces_world, np.array([f1, f2]), atol=1e-7)
    np.testing.assert_allclose(resw.moments_base, 0.0, atol=1e-7)
    # weights do not change an exact solution
    w = np.concatenate([np.full(6, 0.1), np.full(talos.n, 10.0)])
    resn = contact_forces(talos, terms, r_int, r_ext, [c1, c2], state.base_quaternion, weights=w)
    np.testing.assert_allclose(resn.forces_world, np.array([f1, f2]), atol=1e-7)


def test_eq20_single_contact_matches_eq19(talos: cr.RobotModel) -> None:
    state = make_state(talos, 2)
    f = np.array([3.0, 4.0, -12.0])
    c = ("head_2_link", np.array([0.1, 0.0, 0.05]))
    r_int, r_ext, _ = pin_point_residuals(talos, state, [(c[0], c[1], f)])
    terms = floating_base_terms(talos, state)
    res = contact_forces(talos, terms, r_int, r_ext, [c], state.base_quaternion)
    eq19 = single_contact_force(r_ext, state.base_quaternion)
    np.testing.assert_allclose(res.forces_world[0], f, atol=1e-8)
    np.testing.assert_allclose(eq19.force_world, f, atol=1e-8)


def test_singular_setups_are_refused(talos: cr.RobotModel) -> None:
    state = make_state(talos, 3)
    terms = floating_base_terms(talos, state)
    r_int, r_ext = np.zeros(talos.n), np.zeros(6)
    same = ("arm_left_7_link", np.zeros(3))
    with pytest.raises(ContactResidualsError, match="singular"):
        contact_forces(talos, terms, r_int, r_ext, [same, same])
    # r_ext alone cannot separate two forces (a force pair along the joining line cancels)
    other = ("arm_right_7_link", np.zeros(3))
    with pytest.raises(ContactResidualsError, match="singular"):
        contact_forces(talos, terms, r_int, r_ext, [same, other], use_internal=False)
    many = [(f"arm_left_{i}_link", np.zeros(3)) for i in range(1, 8)] * 2
    with pytest.raises(ContactResidualsError, match="unknowns"):
        contact_forces(talos, terms, r_int, r_ext, many, wrenches=True)
    with pytest.raises(ContactResidualsError, match="unknown frame"):
        contact_forces(talos, terms, r_int, r_ext, [("no_such_link", np.zeros(3))])
    with pytest.raises(ContactResidualsError, match="at least one"):
        contact_forces(talos, terms, r_int, r_ext, [])
    with pytest.raises(ContactResidualsError, match="r_int"):
        contact_forces(talos, terms, np.zeros(3), r_ext, [same])


def test_eq15_classical_recovers_force(talos: cr.RobotModel) -> None:
    """r_classical = J_vᵀ f: joint rows from Pinocchio, virtual rows from finite differences
    of the contact point's world position in x, y, z, yaw, pitch, roll."""
    state = make_state(talos, 4)
    state = cr.RobotState(
        state.q,
        np.zeros(talos.n),
        state.base_quaternion,
        np.zeros(3),
        np.zeros(3),
        state.base_position,
    )
    f = np.array([10.0, -4.0, 6.0])
    frame, p_f = "arm_left_5_link", np.array([0.0, 0.02, -0.03])
    pm = talos.pinocchio_model
    data = pm.createData()
    qp, _ = talos.pinocchio_configuration(state)
    pin.computeJointJacobians(pm, data, qp)
    pin.framesForwardKinematics(pm, data, qp)
    fid = pm.getFrameId(frame)
    p_w = data.oMf[fid].act(p_f)
    J = pin.getJointJacobian(pm, data, pm.frames[fid].parentJoint, pin.WORLD)
    Jp = J[:3] - pin.skew(p_w) @ J[3:]
    r = np.zeros(talos.n + 6)
    r[6:] = Jp[:, 6:].T @ f
    r[:3] = f
    # rotational virtual rows: d p_w / d(ψ, θ, φ) with world_R_base = Rz Ry Rx
    R = quaternion_to_rotation(state.base_quaternion)
    p_b = R.T @ (p_w - state.base_position)
    th = np.arcsin(-R[2, 0])
    ps, ph = np.arctan2(R[1, 0], R[0, 0]), np.arctan2(R[2, 1], R[2, 2])

    def rot(a: float, b: float, c: float) -> np.ndarray:
        return pin.utils.rotate("z", a) @ pin.utils.rotate("y", b) @ pin.utils.rotate("x", c)

    eps = 1e-6
    for i in range(3):
        d = np.zeros(3)
        d[i] = eps
        e = np.array([ps, th, ph])
        dp = (rot(*(e + d)) - rot(*(e - d))) @ p_b / (2 * eps)
        r[3 + i] = dp @ f
    terms = fixed_base_terms(virtual_joint_model(talos), state)
    res = classical_contact_forces(talos, terms, r, [(frame, p_f)])
    np.testing.assert_allclose(res.points_world[0], p_w, atol=1e-9)
    np.testing.assert_allclose(res.forces_world[0], f, atol=1e-5)
    assert res.rank == 3 and res.condition_number >= 1
    with pytest.raises(ContactResidualsError, match="singular"):
        classical_contact_forces(talos, terms, r, [(frame, p_f), (frame, p_f)])
