"""Spatial algebra (eq. 1-3) against Pinocchio's SE3/Motion/Force/Inertia, and the one
[linear; angular] ↔ [angular; linear] conversion."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from contact_residuals.dynamics import spatial as sp


def _random_pose(rng: np.random.Generator) -> pin.SE3:
    return pin.SE3(pin.Quaternion(*rng.normal(size=4)).normalized().matrix(), rng.normal(size=3))


def test_motion_and_force_transforms_match_pinocchio() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        A_M_B = _random_pose(rng)  # pose of B in A
        E, r = sp.transform_from_pose(A_M_B.rotation, A_M_B.translation)
        X = sp.motion_transform(E, r)  # B_X_A
        v_A = rng.normal(size=6)  # [ω; v] in A
        v_B_pin = A_M_B.actInv(pin.Motion(v_A[3:], v_A[:3])).vector
        assert np.allclose(X @ v_A, sp.from_pinocchio_order(v_B_pin))
        assert np.allclose(sp.apply_motion(E, r, v_A), X @ v_A)
        f_B = rng.normal(size=6)  # [n; f] in B
        f_A_pin = A_M_B.act(pin.Force(f_B[3:], f_B[:3])).vector
        assert np.allclose(X.T @ f_B, sp.from_pinocchio_order(f_A_pin))
        assert np.allclose(sp.apply_force_transpose(E, r, f_B), X.T @ f_B)
        # duality: B_X_A^* = B_X_A^{-T}
        Xf = sp.force_transform(E, r)
        assert np.allclose(Xf, np.linalg.inv(X).T)


def test_cross_products() -> None:
    rng = np.random.default_rng(1)
    v, u, f = rng.normal(size=6), rng.normal(size=6), rng.normal(size=6)
    vm = pin.Motion(v[3:], v[:3])
    um = pin.Motion(u[3:], u[:3])
    fm = pin.Force(f[3:], f[:3])
    assert np.allclose(sp.crm(v) @ u, sp.from_pinocchio_order(vm.cross(um).vector))
    assert np.allclose(sp.crf(v) @ f, sp.from_pinocchio_order(vm.cross(fm).vector))
    assert np.allclose(sp.crf(v), -sp.crm(v).T)
    # power conservation: (v×u)·f + u·(v×* f) = 0
    assert abs((sp.crm(v) @ u) @ f + u @ (sp.crf(v) @ f)) < 1e-12


def test_inertia_and_its_transform() -> None:
    rng = np.random.default_rng(2)
    m, c = 2.5, rng.normal(size=3) * 0.1
    L = rng.normal(size=(3, 3))
    Ic = L @ L.T + np.eye(3) * 0.1
    I = sp.spatial_inertia(m, c, Ic)
    Y = pin.Inertia(m, c, Ic)
    assert np.allclose(I, sp.matrix_from_pinocchio_order(Y.matrix()))
    A_M_B = _random_pose(rng)
    E, r = sp.transform_from_pose(A_M_B.rotation, A_M_B.translation)
    X_B_A = sp.motion_transform(E, r)
    # inertia given in A, expressed in B (eq. 3)
    I_B = sp.transform_inertia(X_B_A, I)
    Y_B = A_M_B.actInv(Y)
    assert np.allclose(I_B, sp.matrix_from_pinocchio_order(Y_B.matrix()))
    # composite inertia: the sum of inertias in a common frame
    Y2 = pin.Inertia.Random()
    I2 = sp.matrix_from_pinocchio_order(Y2.matrix())
    assert np.allclose(I + I2, sp.matrix_from_pinocchio_order((Y + Y2).matrix()))


def test_order_conversion_is_an_involution_and_matches_pinocchio() -> None:
    x = np.arange(6.0)
    assert np.array_equal(sp.to_pinocchio_order(sp.from_pinocchio_order(x)), x)
    m = pin.Motion(np.array([1.0, 2, 3]), np.array([4.0, 5, 6]))  # linear, angular
    assert np.array_equal(sp.from_pinocchio_order(m.vector), [4, 5, 6, 1, 2, 3])
    M = np.arange(64.0).reshape(8, 8)
    Mr = sp.matrix_from_pinocchio_order(M)
    assert np.array_equal(Mr[:3, :3], M[3:6, 3:6]) and np.array_equal(Mr[6:, 6:], M[6:, 6:])


def test_quaternion_convention_xyzw() -> None:
    rng = np.random.default_rng(3)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    R = sp.quaternion_to_rotation(q)
    assert np.allclose(R, pin.Quaternion(q).matrix())  # pin.Quaternion(array) is (x, y, z, w)
    q2 = sp.rotation_to_quaternion(R)
    assert np.allclose(q2, q if q[3] >= 0 else -q)
    assert np.allclose(
        sp.rotation_about_axis(np.array([0, 0, 1.0]), 0.3), pin.utils.rotate("z", 0.3)
    )
