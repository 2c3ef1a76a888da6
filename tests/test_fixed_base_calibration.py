"""Fixed-base calibration (eq. 7 regressor on a fixed base, rotor inertia, friction, torque
bias) and the classical residual with the drive train, against Pinocchio."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from fixed_helpers import VSCALE, as_log, synthetic_log, ur10
from random_trees import random_tree

import contact_residuals as cr
from contact_residuals.calibration import calibrate, write_calibration
from contact_residuals.calibration.regressor import fixed_base_regressor, window_system
from contact_residuals.dynamics.calibrated import RobotCalibration
from contact_residuals.dynamics.model import load_robot
from contact_residuals.pipeline.estimation import run_on_log

ARM = np.array([0.9, 0.6, 0.3, 0.05, 0.04, 0.03])
VISC = np.array([8.0, 6.0, 4.0, 1.5, 1.2, 1.0])
COUL = np.array([6.0, 8.0, 4.0, 1.0, 1.0, 0.8])
BIAS = np.array([0.3, -0.5, 0.2, 0.05, -0.04, 0.02])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fixed_base_regressor_against_pinocchio(tmp_path: Path, seed: int) -> None:
    """d/dt(Y_p) − Y_β = Pinocchio's computeJointTorqueRegressor on random fixed-base trees
    (finite differences along q̇, q̈), Y_p π = M q̇ (crba) with random parameters, and the
    mount's columns are zero."""
    robot = random_tree(
        tmp_path, seed, n_bodies=int(np.random.default_rng(seed).integers(2, 8)), floating=False
    )
    pm = robot.pinocchio_model
    data = pm.createData()
    rng = np.random.default_rng(seed + 10)
    n = robot.n
    q, dq, ddq = rng.uniform(-1, 1, n), rng.normal(size=n), rng.normal(size=n)

    def pin_q(qq: np.ndarray) -> np.ndarray:
        st = cr.RobotState(qq, np.zeros(n), np.array([0.0, 0, 0, 1]), np.zeros(3), np.zeros(3))
        return robot.pinocchio_configuration(st)[0]

    e = 1e-6
    Yp1, _ = fixed_base_regressor(robot, q + e * dq, dq + e * ddq)
    Yp0, _ = fixed_base_regressor(robot, q - e * dq, dq - e * ddq)
    Yp, Yb = fixed_base_regressor(robot, q, dq)
    Y = (Yp1 - Yp0) / (2 * e) - Yb
    Y_pin = pin.computeJointTorqueRegressor(pm, data, pin_q(q), dq, ddq)
    assert np.abs(Y[:, :10]).max() == 0.0
    np.testing.assert_allclose(Y[:, 10:], Y_pin, atol=1e-6 * max(1.0, np.abs(Y_pin).max()))
    # random parameters: the momentum and the RNEA of a model carrying them
    for b in range(1, pm.njoints):
        pm.inertias[b] = pin.Inertia.Random()
    pi = np.concatenate(
        [np.zeros(10)] + [pm.inertias[b].toDynamicParameters() for b in range(1, pm.njoints)]
    )
    data = pm.createData()
    M = pin.crba(pm, data, pin_q(q))
    M = np.triu(M) + np.triu(M, 1).T
    np.testing.assert_allclose(Yp @ pi, M @ dq, atol=1e-9 * max(1.0, np.abs(M).max()))
    np.testing.assert_allclose(Y @ pi, pin.rnea(pm, data, pin_q(q), dq, ddq), rtol=1e-6, atol=1e-6)


def test_window_rows_of_a_fixed_base(tmp_path: Path) -> None:
    """On a fixed base the window system has the n joint rows, the drive columns, and its
    equations hold exactly for the true parameters (RNEA data, noise-free)."""
    robot = ur10()
    lg = synthetic_log(robot, duration=2.0, armature=ARM, viscous=VISC, coulomb=COUL, bias=BIAS)
    sys_ = window_system(
        robot, lg.time, lg.q, lg.dq, None, None, None, lg.tau_motor, (),
        lg.ft_force, lg.ft_moment, window=0.1, velocity_scale=VSCALE,
    )  # fmt: skip
    n, nw = robot.n, sys_.y.shape[0]
    assert sys_.W_inertia.shape == (nw, n, 10 * robot.nbodies)
    assert sys_.drive.shape == (nw, n, 2 * n)
    from contact_residuals.calibration.consistency import robot_parameters

    pi = robot_parameters(robot.mass, robot.com, robot.inertia_com).reshape(-1)
    theta = np.concatenate([VISC, COUL])
    pred = sys_.W_inertia @ pi + sys_.W_friction @ theta + sys_.drive @ np.concatenate([ARM, BIAS])
    scale = np.abs(sys_.y).max()
    assert np.abs(pred - sys_.y).max() < 1e-4 * scale


@pytest.mark.parametrize("seed", [0, 3])
def test_calibration_recovers_the_drive_train(seed: int) -> None:
    """A UR10 whose URDF is 20 % off, with rotor inertia, viscous + Coulomb friction and a
    torque bias (torques from Pinocchio's RNEA of the true arm): the calibration identifies
    friction and the drive train, and the calibrated residual of a held-out trajectory is a
    few percent of the nominal one on every joint."""
    true = ur10()
    rng = np.random.default_rng(seed)
    nominal = replace(
        true,
        mass=true.mass * rng.uniform(0.8, 1.2, true.mass.shape),
    )
    from contact_residuals.dynamics.spatial import spatial_inertia

    nominal = replace(
        nominal,
        inertia=np.array(
            [
                spatial_inertia(float(m), c, I)
                for m, c, I in zip(nominal.mass, nominal.com, nominal.inertia_com, strict=True)
            ]
        ),
    )
    kw = dict(armature=ARM, viscous=VISC, coulomb=COUL, bias=BIAS)
    logs = [synthetic_log(true, duration=10.0, dt=2e-3, seed=s, **kw) for s in (seed, seed + 1)]
    res = calibrate(nominal, logs, window=0.1, velocity_scale=VSCALE)
    assert res.armature is not None and res.torque_bias is not None
    np.testing.assert_allclose(res.viscous, VISC, rtol=0.02, atol=0.02)
    np.testing.assert_allclose(res.coulomb, COUL, rtol=0.02, atol=0.02)
    # the rotor inertia of the wrist and elbow joints is separate from the links' inertias
    # (that of the first joints adds to their child's inertia about the axis: a combination)
    np.testing.assert_allclose(res.armature[2:], ARM[2:], rtol=0.05, atol=0.01)
    held = as_log(synthetic_log(true, duration=6.0, dt=2e-3, seed=seed + 7, **kw))
    cal = res.calibrated_robot()
    r_cal = run_on_log(cr.ClassicalResidualObserver(cal, held.dt, 20.0), held)
    r_nom = run_on_log(cr.ClassicalResidualObserver(nominal, held.dt, 20.0), held)
    ratio = np.sqrt(np.mean(r_cal[500:] ** 2, 0)) / np.sqrt(np.mean(r_nom[500:] ** 2, 0))
    assert ratio.max() < 0.03, ratio


def test_classical_residual_with_rotor_inertia_and_bias() -> None:
    """The momentum (M + diag(I_a)) q̇ and τ − τ_0 in the fixed-base residual: on RNEA data
    with a drive train, r ≈ 0 with the drive parameters in the model, not without."""
    robot = ur10()
    lg = as_log(
        synthetic_log(robot, duration=3.0, armature=ARM, viscous=VISC, coulomb=COUL, bias=BIAS)
    )
    cal = RobotCalibration(VISC, COUL, VSCALE, {}, armature=ARM, torque_bias=BIAS)
    with_drive = replace(robot, calibration=cal)
    without = replace(robot, calibration=RobotCalibration(VISC, COUL, VSCALE, {}))
    r1 = run_on_log(cr.ClassicalResidualObserver(with_drive, lg.dt, 50.0), lg)
    r0 = run_on_log(cr.ClassicalResidualObserver(without, lg.dt, 50.0), lg)
    assert np.abs(r1[100:]).max() < 2e-3 * np.abs(r0[100:]).max()


def test_calibrated_directory_is_fixed_and_reads_back(tmp_path: Path) -> None:
    """calibration.toml says base = "fixed" and carries [drive]; load_robot(DIR) gives a
    fixed-base robot with the same rotor inertia, bias and the same residual."""
    robot = ur10()
    kw = dict(armature=ARM, viscous=VISC, coulomb=COUL, bias=BIAS)
    logs = [synthetic_log(robot, duration=6.0, dt=2e-3, seed=s, **kw) for s in (0, 1)]
    res = calibrate(robot, logs, window=0.1, velocity_scale=VSCALE)
    res.extra["drive_gains"] = np.arange(1.0, 7.0)
    write_calibration(res, tmp_path / "cal", ["a.csv"])
    text = (tmp_path / "cal" / "calibration.toml").read_text()
    assert 'base = "fixed"' in text and "[drive]" in text
    back = load_robot(str(tmp_path / "cal"))
    assert not back.floating and back.calibration is not None
    np.testing.assert_allclose(back.calibration.armature, res.armature, rtol=1e-9)
    np.testing.assert_allclose(back.calibration.torque_bias, res.torque_bias, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(back.calibration.drive_gains, np.arange(1.0, 7.0))
    held = as_log(synthetic_log(robot, duration=2.0, seed=5, **kw))
    r_mem = run_on_log(cr.ClassicalResidualObserver(res.calibrated_robot(), held.dt, 20.0), held)
    r_dir = run_on_log(cr.ClassicalResidualObserver(back, held.dt, 20.0), held)
    np.testing.assert_allclose(r_dir, r_mem, atol=1e-6 * np.abs(r_mem).max() + 1e-9)


def test_every_observer_has_the_drive_train() -> None:
    """The first-order and Kalman observers of a fixed-base estimate (the shared observer
    kernel) use the rotor inertia and torque bias as the classical residual does."""
    robot = ur10()
    lg = as_log(
        synthetic_log(robot, duration=3.0, armature=ARM, viscous=VISC, coulomb=COUL, bias=BIAS)
    )
    cal = RobotCalibration(VISC, COUL, VSCALE, {}, armature=ARM, torque_bias=BIAS)
    with_drive = replace(robot, calibration=cal)
    without = replace(robot, calibration=RobotCalibration(VISC, COUL, VSCALE, {}))
    r1 = run_on_log(cr.ResidualObserver(with_drive, lg.dt, 50.0, 50.0), lg)[:, : robot.n]
    r0 = run_on_log(cr.ResidualObserver(without, lg.dt, 50.0, 50.0), lg)[:, : robot.n]
    rc = run_on_log(cr.ClassicalResidualObserver(with_drive, lg.dt, 50.0), lg)
    assert np.abs(r1[100:]).max() < 2e-3 * np.abs(r0[100:]).max()
    np.testing.assert_allclose(r1, rc, atol=1e-6 * np.abs(r0).max())


def test_residual_floor_reads_back_and_raises_the_detection_noise(tmp_path: Path) -> None:
    """calibration.toml's fit report floor, in the estimator's channel order, is added in
    quadrature to the detector's noise; an unknown channel is a one-line error."""
    from contact_residuals.dynamics.calibrated import read_calibration
    from contact_residuals.pipeline.estimation import detection_noise_std

    robot = ur10()
    kw = dict(armature=ARM, viscous=VISC, coulomb=COUL, bias=BIAS)
    logs = [synthetic_log(robot, duration=6.0, dt=2e-3, seed=s, **kw) for s in (0, 1)]
    res = calibrate(robot, logs, window=0.1, velocity_scale=VSCALE)
    write_calibration(res, tmp_path / "cal", ["a.csv"])
    back = load_robot(str(tmp_path / "cal"))
    assert back.calibration is not None and back.calibration.residual_floor is not None
    floor = back.calibration.residual_floor
    n = robot.n
    np.testing.assert_allclose(floor[:n], res.floor_after, rtol=1e-9)
    np.testing.assert_array_equal(floor[n:], 0.0)
    sigma = np.full(n + 6, 0.5)
    np.testing.assert_allclose(detection_noise_std(back, sigma), np.hypot(sigma, floor))
    np.testing.assert_array_equal(detection_noise_std(robot, sigma), sigma)  # uncalibrated
    toml = tmp_path / "cal" / "calibration.toml"
    toml.write_text(toml.read_text().replace('channels = ["shoulder_pan_joint"', 'channels = ["x"'))
    with pytest.raises(cr.ContactResidualsError, match="unknown channel 'x'"):
        read_calibration(toml, robot.joint_names)
