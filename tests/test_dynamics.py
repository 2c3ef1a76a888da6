"""Floating-base terms (Alg. 1, Alg. 2, eq. 9, 13) against Pinocchio, finite differences and
identities on random kinematic trees."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import robot_named
from dyn_helpers import pinocchio_reference, random_state, rel_err
from random_trees import random_tree

import contact_residuals as cr
from contact_residuals.dynamics.floating_base import (
    base_wrench_of_point_force,
    floating_base_terms,
    gravity_in_base,
)

ROBOTS = ["talos", "icub", "g1", "romeo"]
TOL = 1e-9


@pytest.mark.parametrize("name", ROBOTS)
def test_blocks_match_pinocchio(name: str) -> None:
    robot = robot_named(name)
    rng = np.random.default_rng(hash(name) % 2**32)
    for _ in range(3):
        state = random_state(robot, rng)
        T = floating_base_terms(robot, state)
        ref = pinocchio_reference(robot, state)
        M = ref["M"]
        assert rel_err(T.I0c, M[:6, :6]) < TOL
        assert rel_err(T.F, M[:6, 6:]) < TOL
        assert rel_err(T.H, M[6:, 6:]) < TOL
        assert rel_err(np.concatenate([T.p0c, T.C_hat]), ref["nle"]) < TOL
        Md = ref["Mdot"]
        assert rel_err(T.I0c_dot, Md[:6, :6]) < TOL
        assert rel_err(T.F_dot, Md[:6, 6:]) < TOL
        assert rel_err(T.H_dot, Md[6:, 6:]) < TOL


@pytest.mark.parametrize("name", ROBOTS)
def test_floating_jacobian_is_schur_projection(name: str) -> None:
    """J_fbᵀ f = τ_j − M_jb M_bb⁻¹ τ_b of the full generalized force from Pinocchio."""
    robot = robot_named(name)
    pm = robot.pinocchio_model
    pd = pm.createData()
    rng = np.random.default_rng(7)
    state = random_state(robot, rng)
    T = floating_base_terms(robot, state)
    ref = pinocchio_reference(robot, state)
    M = ref["M"]  # [angular; linear] base block
    pin.computeJointJacobians(pm, pd, ref["q"])
    pin.updateFramePlacements(pm, pd)
    links = [robot.link_names[i] for i in rng.choice(len(robot.link_names), 5, replace=False)]
    for link in links:
        fid = pm.getFrameId(link)
        point_local = rng.normal(size=3) * 0.1
        f_world = rng.normal(size=3) * 10
        oMf = pd.oMf[fid]
        p_world = oMf.act(point_local)
        # full generalized force of a world force at a world point (Pinocchio's Jacobian)
        J = pin.getFrameJacobian(pm, pd, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        # LOCAL_WORLD_ALIGNED: linear velocity of the frame origin; shift to the point
        r = p_world - oMf.translation
        Jp = J[:3] - pin.skew(r) @ J[3:]
        tau_full = Jp.T @ f_world
        tau_b = np.concatenate([tau_full[3:6], tau_full[:3]])  # to [angular; linear]
        tau_schur = tau_full[6:] - M[6:, :6] @ np.linalg.solve(M[:6, :6], tau_b)
        # ours, in F0
        world_R_base = pd.oMi[1].rotation
        p_F0 = pd.oMi[1].actInv(p_world)
        f_F0 = world_R_base.T @ f_world
        body = robot.frame(link).body
        ours = T.point_jacobian_transpose(body, p_F0) @ f_F0
        assert rel_err(ours, tau_schur) < TOL
        w = base_wrench_of_point_force(p_F0, f_F0)
        assert rel_err(T.wrench_jacobian_transpose(body) @ w, tau_schur) < TOL
        # body poses agree with Pinocchio's forward kinematics
        fr = robot.frame(link)
        p_ours = T.body_p[body] + T.body_R[body] @ fr.body_p_frame
        assert np.allclose(pd.oMi[1].act(p_ours), oMf.translation, atol=1e-12)


def _terms_at(robot: cr.RobotModel, state: cr.RobotState, s: float):  # type: ignore[no-untyped-def]
    """Terms after moving the joints by s·q̇ (F0-relative quantities depend on q only)."""
    moved = cr.RobotState(
        state.q + s * state.dq,
        state.dq,
        state.base_quaternion,
        state.base_angular_velocity,
        state.base_linear_velocity,
    )
    return floating_base_terms(robot, moved)


@pytest.mark.parametrize("name", ["talos", "icub"])
def test_time_derivatives_by_finite_differences(name: str) -> None:
    robot = robot_named(name)
    rng = np.random.default_rng(3)
    state = random_state(robot, rng)
    T = floating_base_terms(robot, state)
    h = 1e-6
    Tp, Tm = _terms_at(robot, state, h), _terms_at(robot, state, -h)
    for field, dfield in [("H", "H_dot"), ("F", "F_dot"), ("I0c", "I0c_dot"), ("H_fb", "H_fb_dot")]:
        fd = (getattr(Tp, field) - getattr(Tm, field)) / (2 * h)
        assert rel_err(getattr(T, dfield), fd) < 1e-6, field


def test_random_trees_identities(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """On random trees (1-40 bodies, mixed joints/axes): Pinocchio agreement, H and H_fb SPD,
    kinetic energy = Σ bodies."""
    rng = np.random.default_rng(11)
    sizes = [1, 2, 3, 5, 8, 13, 21, 40] + list(rng.integers(1, 41, 8))
    for seed, nb in enumerate(sizes):
        robot = random_tree(tmp_path, seed, int(nb))
        state = random_state(robot, rng)
        T = floating_base_terms(robot, state)
        ref = pinocchio_reference(robot, state)
        assert rel_err(T.mass_matrix, ref["M"]) < TOL
        assert rel_err(T.bias, ref["nle"]) < TOL
        assert rel_err(T.mass_matrix_dot, ref["Mdot"]) < TOL
        for A in (T.H, T.H_fb):
            assert rel_err(A, A.T) < 1e-12
            assert np.linalg.eigvalsh(0.5 * (A + A.T)).min() > 0
        # kinetic energy: ½ νᵀ M ν equals Σ ½ v_iᵀ I_i v_i with v_i from Pinocchio's FK
        pm = robot.pinocchio_model
        pd = pm.createData()
        pin.forwardKinematics(pm, pd, ref["q"], ref["v"])
        e_bodies = sum(
            0.5 * pd.v[j].vector @ pm.inertias[j].matrix() @ pd.v[j].vector
            for j in range(1, pm.njoints)
        )
        nu = np.concatenate([state.v0, state.dq])
        assert abs(0.5 * nu @ T.mass_matrix @ nu - e_bodies) < 1e-9 * max(1.0, e_bodies)
        # H_fb q̇ is the joint momentum with zero total momentum: Schur complement identity
        Minv = np.linalg.inv(T.mass_matrix)
        assert rel_err(np.linalg.inv(Minv[6:, 6:]), T.H_fb) < 1e-8


def test_romeo_massless_fingers_compute() -> None:
    """Romeo's fingers are jointed but massless: H is singular, the terms still compute."""
    robot = robot_named("romeo")
    state = random_state(robot, np.random.default_rng(0))
    T = floating_base_terms(robot, state)
    assert np.all(np.isfinite(T.H_fb)) and np.all(np.isfinite(T.C_fb))
    assert np.linalg.eigvalsh(T.H).min() < 1e-12  # singular: a fact of the model


def test_gravity_in_base_frame() -> None:
    # base rotated 90° about x: world −z is base +y
    s = np.sqrt(0.5)
    a = gravity_in_base(np.array([s, 0, 0, s]))
    assert np.allclose(a, [0, 0, 0, 0, -9.81, 0], atol=1e-12)
    # at rest, p̂0c is the weight in F0: [m c × (−g) ...; −m g]
    robot = robot_named("talos")
    state = cr.RobotState.zero(robot.n)
    T = floating_base_terms(robot, state)
    assert np.allclose(T.p0c[3:], [0, 0, robot.total_mass * 9.81], rtol=1e-12)


def test_bad_input() -> None:
    robot = robot_named("talos")
    n = robot.n
    with pytest.raises(cr.ContactResidualsError, match="shape"):
        cr.RobotState(np.zeros(n), np.zeros(n - 1), [0, 0, 0, 1], np.zeros(3), np.zeros(3))
    with pytest.raises(cr.ContactResidualsError, match="NaN"):
        cr.RobotState(np.full(n, np.nan), np.zeros(n), [0, 0, 0, 1], np.zeros(3), np.zeros(3))
    with pytest.raises(cr.ContactResidualsError, match="unit norm"):
        cr.RobotState(np.zeros(n), np.zeros(n), [0, 0, 0, 2.0], np.zeros(3), np.zeros(3))
    with pytest.raises(cr.ContactResidualsError, match="joints"):
        floating_base_terms(robot, cr.RobotState.zero(n + 1))
