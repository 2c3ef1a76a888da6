"""The virtual-joint model (8) and fixed-base terms: against a Pinocchio model with the same
6 virtual joints (a composite root joint), finite differences and Christoffel symbols."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import robot_named
from dyn_helpers import random_state, rel_err
from random_trees import random_tree

import contact_residuals as cr
from contact_residuals.dynamics.floating_base import algorithm2_kernel, joint_transforms_kernel
from contact_residuals.dynamics.virtual_model import (
    classical_terms_kernel,
    classical_work_shape,
    fixed_base_terms,
    virtual_coordinates,
    virtual_joint_model,
)


def _pin_virtual_model(robot: cr.RobotModel):  # type: ignore[no-untyped-def]
    jc = pin.JointModelComposite()
    for j in (
        pin.JointModelPX(),
        pin.JointModelPY(),
        pin.JointModelPZ(),
        pin.JointModelRZ(),
        pin.JointModelRY(),
        pin.JointModelRX(),
    ):
        jc.addJoint(j)
    return pin.buildModelFromUrdf(robot.urdf_path, jc)


def _H_of(ti, tf, q):  # type: ignore[no-untyped-def]
    nb = ti.shape[0]
    E, r = np.zeros((nb, 9)), np.zeros((nb, 3))
    joint_transforms_kernel(ti, tf, q, E, r)
    return algorithm2_kernel(ti, tf, E, r, np.zeros(nb - 1))[0]


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_virtual_model_matches_pinocchio(name: str) -> None:
    robot = robot_named(name)
    pm = _pin_virtual_model(robot)
    pd = pm.createData()
    rng = np.random.default_rng(5)
    for _ in range(3):
        state = random_state(robot, rng)
        T = fixed_base_terms(virtual_joint_model(robot), state)
        qp = np.concatenate([T.q[:6], state.q])
        M = pin.crba(pm, pd, qp)
        M = np.triu(M) + np.triu(M, 1).T
        assert rel_err(T.H, M) < 1e-9
        assert rel_err(T.C @ T.dq + T.g, pin.nonLinearEffects(pm, pd, qp, T.dq)) < 1e-9
        assert rel_err(T.g, pin.computeGeneralizedGravity(pm, pd, qp)) < 1e-9


def test_virtual_coordinates_reproduce_base_motion() -> None:
    robot = robot_named("talos")
    rng = np.random.default_rng(2)
    state = random_state(robot, rng)
    qv, dqv = virtual_coordinates(state)
    psi, theta, phi = qv[3:6]
    Rz = pin.utils.rotate("z", psi)
    Ry = pin.utils.rotate("y", theta)
    Rx = pin.utils.rotate("x", phi)
    R = Rz @ Ry @ Rx
    assert np.allclose(R, pin.Quaternion(state.base_quaternion).matrix(), atol=1e-12)
    # the kinetic energy of both parametrizations is the same
    from contact_residuals.dynamics.floating_base import floating_base_terms

    Tfb = floating_base_terms(robot, state)
    T = fixed_base_terms(virtual_joint_model(robot), state)
    nu = np.concatenate([state.v0, state.dq])
    assert np.isclose(dqv @ T.H @ dqv, nu @ Tfb.mass_matrix @ nu, rtol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_coriolis_christoffel_and_skew(tmp_path, seed: int) -> None:  # type: ignore[no-untyped-def]
    """Ḣ = C + Cᵀ, Ḣ − 2C skew-symmetric, C equal to the Christoffel form (finite differences),
    on the virtual-joint model of random trees."""
    robot = random_tree(tmp_path, 100 + seed, [3, 9, 17][seed])
    vm = virtual_joint_model(robot)
    rng = np.random.default_rng(seed)
    state = random_state(robot, rng)
    T = fixed_base_terms(vm, state)
    q, dq = T.q, T.dq
    h = 1e-6
    Hfd = (
        _H_of(vm.tree_int, vm.tree_float, q + h * dq)
        - _H_of(vm.tree_int, vm.tree_float, q - h * dq)
    ) / (2 * h)
    assert rel_err(T.H_dot, Hfd) < 1e-6
    assert rel_err(T.H_dot, T.C + T.C.T) < 1e-12
    N = T.H_dot - 2 * T.C
    assert rel_err(N, -N.T) < 1e-12
    # Christoffel: C x = ½ [Ḣ(q̇) x + Ḣ(x) q̇ − ∇_q (xᵀ H q̇)]
    x = rng.normal(size=dq.size)
    Hx = (
        _H_of(vm.tree_int, vm.tree_float, q + h * x) - _H_of(vm.tree_int, vm.tree_float, q - h * x)
    ) / (2 * h)
    grad = np.array(
        [
            (
                x @ _H_of(vm.tree_int, vm.tree_float, q + h * e) @ dq
                - x @ _H_of(vm.tree_int, vm.tree_float, q - h * e) @ dq
            )
            / (2 * h)
            for e in np.eye(dq.size)
        ]
    )
    assert rel_err(T.C @ x, 0.5 * (Hfd @ x + Hx @ dq - grad)) < 1e-6


def test_compact_classical_kernel_matches_matrices() -> None:
    robot = robot_named("icub")
    vm = virtual_joint_model(robot)
    state = random_state(robot, np.random.default_rng(9))
    T = fixed_base_terms(vm, state)
    nv = robot.n + 6
    work = np.zeros(classical_work_shape(nv))
    out = np.zeros(3 * nv)
    classical_terms_kernel(
        vm.tree_int, vm.tree_float, T.q, T.dq, np.array([0, 0, -9.81]), work, out
    )
    assert rel_err(out[:nv], T.H @ T.dq) < 1e-12
    assert rel_err(out[nv : 2 * nv], T.C.T @ T.dq) < 1e-12
    assert rel_err(out[2 * nv :], T.g) < 1e-12


def test_fixed_base_robot_against_pinocchio() -> None:
    from contact_residuals.dynamics.robot_files import example_robot_data_dir

    urdf = example_robot_data_dir() / "ur_description/urdf/ur5_robot.urdf"
    robot = cr.RobotModel.from_urdf(urdf, floating=False)
    pm = robot.pinocchio_model
    pd = pm.createData()
    rng = np.random.default_rng(1)
    q, dq = rng.uniform(-2, 2, robot.n), rng.normal(size=robot.n)
    state = cr.RobotState(q, dq, [0, 0, 0, 1], np.zeros(3), np.zeros(3))
    T = fixed_base_terms(robot, state)
    M = pin.crba(pm, pd, q)
    M = np.triu(M) + np.triu(M, 1).T
    assert rel_err(T.H, M) < 1e-9
    assert rel_err(T.C @ dq + T.g, pin.nonLinearEffects(pm, pd, q, dq)) < 1e-9
    assert rel_err(T.H_dot, T.C + T.C.T) < 1e-12
    with pytest.raises(cr.ContactResidualsError, match="fixed-base"):
        virtual_joint_model(robot)
