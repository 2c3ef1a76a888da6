"""Residual observers against an independent simulation (Pinocchio aba + RK4, tests/pinsim.py).

The truths come from Pinocchio (Jacobians, mass matrix), never from the observer's code:
r_int must follow J_fbᵀ f (= τ_j − M_jb M_bb⁻¹ τ_b) and r_ext the unknown wrench in F0, each
through the same first-order filter ṙ = K (truth − r).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import robot_named
from pinsim import PointForce, SensedWrench, first_order_filter, relative_rms, simulate
from random_trees import random_tree

import contact_residuals as cr
from contact_residuals.observers.batch import run_observers
from contact_residuals.observers.classical import ClassicalResidualObserver
from contact_residuals.observers.friction import JointFriction
from contact_residuals.observers.residual import ResidualObserver

K_INT, K_EXT = 50.0, 30.0
FEET = ("left_sole_link", "right_sole_link")


def _talos_case(jitter: float = 0.0, unknown_on: bool = True, duration: float = 1.0):  # type: ignore[no-untyped-def]
    robot = robot_named("talos")
    n = robot.n
    pm = robot.pinocchio_model
    qref = robot.reference_posture()
    q0 = pin.neutral(pm)
    q0[7:] = qref

    def torque(t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        return 50 * (qref - q[7:]) - 2 * v[6:] + 2 * np.sin(3 * t + np.arange(n))

    unknown = (
        PointForce(
            "arm_right_4_link",
            np.array([0.02, -0.01, -0.1]),
            lambda t: np.array([20 * np.sin(2 * np.pi * t), 10.0, -15 * np.cos(3 * t)]),
        ),
        PointForce("torso_2_link", np.array([0.1, 0.05, 0.2]), lambda t: np.array([0, 8 * t, 3.0])),
    )
    sensed = (
        SensedWrench(
            FEET[0],
            lambda t: (np.array([5, -3, 100 + 20 * np.sin(t)]), np.array([1, 2, -0.5])),
        ),
        SensedWrench(
            FEET[1], lambda t: (np.array([-5, 2, 90.0]), np.array([-1, 0.5, 0.3 * np.cos(4 * t)]))
        ),
    )
    log = simulate(
        robot,
        duration,
        unknown=unknown if unknown_on else (),
        sensed=sensed,
        torque=torque,
        q0=q0,
        time_jitter=jitter,
        seed=1,
    )
    return robot, log


@pytest.fixture(scope="module")
def talos_log():  # type: ignore[no-untyped-def]
    return _talos_case()


def _run(robot, log, hold="previous", frames=FEET, **kw):  # type: ignore[no-untyped-def]
    # pinsim holds the torques (ZOH) and lets the sensed wrenches act continuously
    obs = ResidualObserver(
        robot,
        1e-3,
        K_INT,
        K_EXT,
        ft_frames=frames,
        torque_hold=hold,
        wrench_hold="trapezoid",
        **kw,
    )
    return run_observers(
        obs,
        log.time,
        log.q,
        log.dq,
        log.quat,
        log.w0,
        log.vl0,
        log.tau,
        log.ft_force,
        log.ft_moment,
    )


def test_talos_internal_and_external_match_truth(talos_log) -> None:  # type: ignore[no-untyped-def]
    robot, log = talos_log
    n = robot.n
    R = _run(robot, log)
    e_int = relative_rms(R[:, :n], first_order_filter(log.time, log.truth_tau_int, K_INT))
    e_ext = relative_rms(R[:, n:], first_order_filter(log.time, log.truth_ext, K_EXT))
    assert e_int < 0.01 and e_ext < 0.01, (e_int, e_ext)


def test_streaming_equals_batch_and_reset(talos_log) -> None:  # type: ignore[no-untyped-def]
    robot, log = talos_log
    R = _run(robot, log)
    obs = ResidualObserver(
        robot, 1e-3, K_INT, K_EXT, ft_frames=FEET, torque_hold="previous", wrench_hold="trapezoid"
    )
    for _ in range(2):
        obs.reset()
        for k in range(300):
            st = cr.RobotState(log.q[k], log.dq[k], log.quat[k], log.w0[k], log.vl0[k])
            out = obs.update(st, log.tau[k], (log.ft_force[k], log.ft_moment[k]), t=log.time[k])
        assert np.allclose(out.r_int, R[299, : robot.n], atol=1e-12, rtol=1e-12)
        assert np.allclose(out.r_ext, R[299, robot.n :], atol=1e-12, rtol=1e-12)
        assert np.allclose(out.ext_force, out.r_ext[3:]) and np.allclose(
            out.ext_moment, out.r_ext[:3]
        )


def test_no_unknown_force_stays_at_numerical_floor() -> None:
    robot, log = _talos_case(unknown_on=False, duration=0.6)
    R = _run(robot, log)
    # the floor is the simulator's integration error: ≤ 1e-5 of the robot's weight
    floor = 1e-5 * robot.total_mass * 9.81
    assert np.abs(R[:, : robot.n]).max() < floor
    assert np.abs(R[:, robot.n :]).max() < floor


def test_timestamp_jitter_and_dropped_samples() -> None:
    robot, log = _talos_case(jitter=0.1, duration=0.8)
    n = robot.n
    R = _run(robot, log)
    e_int = relative_rms(R[:, :n], first_order_filter(log.time, log.truth_tau_int, K_INT))
    e_ext = relative_rms(R[:, n:], first_order_filter(log.time, log.truth_ext, K_EXT))
    assert e_int < 0.02 and e_ext < 0.02, (e_int, e_ext)
    # drop every 7th sample: dt doubles there, the estimate must not break
    keep = np.ones(len(log.time), bool)
    keep[::7] = False
    keep[0] = True
    sub = type(log)(
        **{
            k: (v[keep] if isinstance(v, np.ndarray) and len(v) == len(keep) else v)
            for k, v in log.__dict__.items()
        }
    )
    Rs = _run(robot, sub)
    e = relative_rms(Rs[:, :n], first_order_filter(sub.time, sub.truth_tau_int, K_INT))
    assert e < 0.03, e


def test_random_tree_with_per_joint_gains(tmp_path) -> None:  # type: ignore[no-untyped-def]
    robot = random_tree(tmp_path, 42, 12)
    n = robot.n
    rng = np.random.default_rng(0)
    link = robot.link_names[-3]
    unknown = (
        PointForce(
            link, np.array([0.05, 0.0, -0.02]), lambda t: np.array([3 * np.sin(5 * t), 2.0, 1.0])
        ),
    )
    sensed = (
        SensedWrench(
            robot.link_names[1], lambda t: (np.array([1.0, -2.0, 3.0]), np.array([0.1, 0.2, 0.0]))
        ),
    )
    Ka = rng.uniform(20, 80, n)
    Ke = rng.uniform(20, 80, 6)

    def torque(t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.sin(2 * t + np.arange(n)) - 0.5 * v[6:]

    log = simulate(robot, 0.8, unknown=unknown, sensed=sensed, torque=torque)
    obs = ResidualObserver(
        robot,
        1e-3,
        Ka,
        Ke,
        ft_frames=[robot.link_names[1]],
        torque_hold="previous",
        wrench_hold="trapezoid",
    )
    R = run_observers(
        obs,
        log.time,
        log.q,
        log.dq,
        log.quat,
        log.w0,
        log.vl0,
        log.tau,
        log.ft_force,
        log.ft_moment,
    )
    e_int = relative_rms(R[:, :n], first_order_filter(log.time, log.truth_tau_int, Ka))
    e_ext = relative_rms(R[:, n:], first_order_filter(log.time, log.truth_ext, Ke))
    assert e_int < 0.01 and e_ext < 0.01, (e_int, e_ext)


def test_friction_model_is_removed(talos_log) -> None:  # type: ignore[no-untyped-def]
    """Torques that include friction: the observer with the same friction model recovers the
    same residual as the friction-free case."""
    robot, log = talos_log
    n = robot.n
    fr = JointFriction(np.full(n, 0.3), np.full(n, 0.2), 0.05)
    log2 = type(log)(**{**log.__dict__, "tau": log.tau + fr.torque(log.dq)})
    R = _run(robot, log)
    R2 = _run(robot, log2, friction=fr)
    assert np.abs(R2 - R).max() < 1e-9
    cfg = JointFriction.from_mapping(robot, {robot.joint_names[0]: {"viscous": 0.1}})
    assert cfg.viscous[0] == 0.1 and cfg.coulomb.sum() == 0
    with pytest.raises(cr.ContactResidualsError, match="unknown joint"):
        JointFriction.from_mapping(robot, {"nope": {"viscous": 0.1}})


def test_classical_residual_reproduces_the_papers_finding(talos_log) -> None:  # type: ignore[no-untyped-def]
    """§II-C: on model (8) the classical residual follows J_0ᵀ f (forces grounded at the base):
    zero on the legs for an upper-body push, and far from the true internal torques."""
    robot, log = talos_log
    obs = ClassicalResidualObserver(
        robot, 1e-3, K_INT, ft_frames=FEET, torque_hold="previous", wrench_hold="trapezoid"
    )
    Rc = run_observers(
        obs,
        log.time,
        log.q,
        log.dq,
        log.quat,
        log.w0,
        log.vl0,
        log.tau,
        log.ft_force,
        log.ft_moment,
        base_position=log.pos,
    )
    grounded = first_order_filter(log.time, log.truth_tau_classical, K_INT)
    assert relative_rms(Rc[:, 6:], grounded) < 0.01
    legs = [i for i, j in enumerate(robot.joint_names) if j.startswith("leg")]
    assert np.abs(Rc[:, 6:][:, legs]).max() < 1e-4 * np.abs(Rc).max()  # numerical floor
    truth_int = first_order_filter(log.time, log.truth_tau_int, K_INT)
    assert np.abs(truth_int[:, legs]).max() > 1.0  # the legs do feel the push
    assert relative_rms(Rc[:, 6:], truth_int) > 0.3
    chest = robot.joint_index("torso_1_joint")
    assert relative_rms(Rc[:, 6 + chest], truth_int[:, chest]) > 0.05


def test_classical_on_fixed_base_robot() -> None:
    from contact_residuals.dynamics.robot_files import example_robot_data_dir

    robot = cr.RobotModel.from_urdf(
        example_robot_data_dir() / "ur_description/urdf/ur5_robot.urdf", floating=False
    )
    pm = robot.pinocchio_model
    pd = pm.createData()
    fid = pm.getFrameId("wrist_3_link")
    n = robot.n
    q, v = np.zeros(n) + 0.3, np.zeros(n)
    f_w = lambda t: np.array([5 * np.sin(4 * t), 3.0, -2.0])  # noqa: E731
    dt, hs = 1e-3, 2.5e-4
    log_q, log_v, log_tau, truth, times = [], [], [], [], []

    def acc(t, q, v, tau):  # type: ignore[no-untyped-def]
        pin.computeJointJacobians(pm, pd, q)
        pin.updateFramePlacements(pm, pd)
        J = pin.getFrameJacobian(pm, pd, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return pin.aba(pm, pd, q, v, tau + J[:3].T @ f_w(t)), J[:3].T @ f_w(t)

    t = 0.0
    for _ in range(600):
        tau = pin.computeGeneralizedGravity(pm, pd, q) + 20 * (0.3 - q) - 2 * v
        _, tr = acc(t, q, v, tau)
        times.append(t)
        log_q.append(q.copy())
        log_v.append(v.copy())
        log_tau.append(tau.copy())
        truth.append(tr)
        for _ in range(4):
            a1, _ = acc(t, q, v, tau)
            a2, _ = acc(t + hs / 2, q + v * hs / 2, v + a1 * hs / 2, tau)
            a3, _ = acc(t + hs / 2, q + (v + a1 * hs / 2) * hs / 2, v + a2 * hs / 2, tau)
            a4, _ = acc(t + hs, q + (v + a2 * hs / 2) * hs, v + a3 * hs, tau)
            q = q + hs / 6 * (v + 2 * (v + a1 * hs / 2) + 2 * (v + a2 * hs / 2) + (v + a3 * hs))
            v = v + hs / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
            t += hs
    T = len(times)
    obs = ClassicalResidualObserver(robot, dt, 40.0, torque_hold="previous")
    quat = np.tile([0, 0, 0, 1.0], (T, 1))
    zeros = np.zeros((T, 3))
    R = run_observers(
        obs,
        np.array(times),
        np.array(log_q),
        np.array(log_v),
        quat,
        zeros,
        zeros,
        np.array(log_tau),
        np.zeros((T, 0, 3)),
        np.zeros((T, 0, 3)),
    )
    assert relative_rms(R, first_order_filter(np.array(times), np.array(truth), 40.0)) < 0.01


def test_bad_input(talos_log) -> None:  # type: ignore[no-untyped-def]
    robot, log = talos_log
    n = robot.n
    obs = ResidualObserver(robot, 1e-3, ft_frames=FEET)
    st = cr.RobotState(log.q[0], log.dq[0], log.quat[0], log.w0[0], log.vl0[0])
    ft = (log.ft_force[0], log.ft_moment[0])
    obs.update(st, log.tau[0], ft, t=0.0)
    with pytest.raises(cr.ContactResidualsError, match="increase"):
        obs.update(st, log.tau[0], ft, t=0.0)
    with pytest.raises(cr.ContactResidualsError, match="non-finite"):
        obs.update(st, np.full(n, np.nan), ft, t=0.001)
    with pytest.raises(cr.ContactResidualsError, match="ft_wrenches"):
        obs.update(st, log.tau[0], (np.zeros((1, 3)), np.zeros((1, 3))), t=0.002)
    with pytest.raises(cr.ContactResidualsError, match="ft_wrenches must be two"):
        obs.update(st, log.tau[0], None, t=0.003)
    with pytest.raises(cr.ContactResidualsError, match="joints"):
        obs.update(st, np.zeros(n - 1), ft, t=0.004)
    with pytest.raises(cr.ContactResidualsError, match="gain_internal"):
        ResidualObserver(robot, 1e-3, gain_internal=-1.0)
    with pytest.raises(cr.ContactResidualsError, match="gain_external"):
        ResidualObserver(robot, 1e-3, gain_external=np.ones(5))
    with pytest.raises(cr.ContactResidualsError, match="unknown frame"):
        ResidualObserver(robot, 1e-3, ft_frames=["no_such_frame"])
    with pytest.raises(cr.ContactResidualsError, match="torque_hold"):
        ResidualObserver(robot, 1e-3, torque_hold="linear")


def test_list_inputs_and_tiny_tree(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Plain lists are accepted; a 1-joint tree (smallest scratch) works."""
    robot = random_tree(tmp_path, 5, 1)
    obs = ResidualObserver(robot, 1e-3)
    st = cr.RobotState([0.1], [0.2], [0, 0, 0, 1], [0, 0, 0], [0, 0, 0])
    out = obs.update(st, [0.0], None)
    assert out.r_int.shape == (1,) and out.time == pytest.approx(1e-3)
    out = obs.update(st, [0.0])
    assert out.time == pytest.approx(2e-3)
    with pytest.raises(cr.ContactResidualsError, match="numeric"):
        obs.update(st, ["a"])


def test_configuration_errors_are_one_line(talos_log) -> None:  # type: ignore[no-untyped-def]
    robot, _ = talos_log
    with pytest.raises(cr.ContactResidualsError, match="friction viscous must have 32"):
        ResidualObserver(robot, 1e-3, friction=JointFriction(np.zeros(3), np.zeros(32)))
    obs = ResidualObserver(robot, 1e-3, ft_frames="left_sole_link")  # one name, not a list
    assert obs.sensors.frames == ("left_sole_link",)
