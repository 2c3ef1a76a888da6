"""Timing of the dynamics and observers next to Pinocchio calls made in the same run.

The machine is shared and noisy: absolute times drift, ratios hold. Every figure is the
median over several repeats of a loop; the Pinocchio reference (``pin.crba`` +
``pin.nonLinearEffects``) is timed in the same run.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.base_state.estimator import BaseStateEstimator
from contact_residuals.dynamics.floating_base import floating_base_terms
from contact_residuals.dynamics.model import RobotModel, load_robot
from contact_residuals.dynamics.momentum import WORK_COLUMNS, momentum_terms_kernel
from contact_residuals.dynamics.state import RobotState
from contact_residuals.dynamics.virtual_model import (
    classical_terms_kernel,
    classical_work_shape,
    fixed_base_terms,
    virtual_coordinates,
    virtual_joint_model,
)
from contact_residuals.observers.batch import run_observers
from contact_residuals.observers.classical import ClassicalResidualObserver
from contact_residuals.observers.residual import ResidualObserver

__all__ = ["median_time", "interleaved_times", "bench_calls", "bench_batch", "run"]


def _loop_count(fn: Callable[[], Any], min_time: float, growth: int) -> int:
    """Calls per timed loop: grown by ``growth`` until a loop lasts ``min_time`` (after one
    warm-up call, which also compiles numba code)."""
    fn()
    n = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        if time.perf_counter() - t0 >= min_time or n > 1_000_000:
            return n
        n *= growth


def median_time(fn: Callable[[], Any], repeats: int = 7, min_time: float = 0.05) -> float:
    """Median seconds per call of ``fn`` over ``repeats`` loops of ≥ ``min_time`` each."""
    n = _loop_count(fn, min_time / 4, 4)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        times.append((time.perf_counter() - t0) / n)
    return float(np.median(times))


def interleaved_times(
    fns: dict[str, Callable[[], Any]], rounds: int = 15, min_time: float = 0.02
) -> dict[str, NDArray[np.float64]]:
    """Seconds per call of each function, measured in interleaved rounds.

    Every round times every function once (a loop of ≥ ``min_time``), so a load change on
    a shared machine hits all of them alike; ratios are then taken round by round.
    """
    loops = {name: _loop_count(fn, min_time, 2) for name, fn in fns.items()}
    out: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            n = loops[name]
            t0 = time.perf_counter()
            for _ in range(n):
                fn()
            out[name].append((time.perf_counter() - t0) / n)
    return {name: np.array(v) for name, v in out.items()}


def _random_state(robot: RobotModel, seed: int = 0) -> RobotState:
    rng = np.random.default_rng(seed)
    quat = rng.normal(size=4)
    quat /= np.linalg.norm(quat)
    return RobotState(
        robot.reference_posture() + 0.1 * rng.normal(size=robot.n),
        rng.normal(size=robot.n),
        quat,
        rng.normal(size=3),
        rng.normal(size=3),
        np.array([0.0, 0.0, 1.0]),
    )


def _functions(robot: RobotModel) -> dict[str, Callable[[], Any]]:
    """The timed calls, all on the same random state of ``robot``."""
    import pinocchio as pin

    state = _random_state(robot)
    pm = robot.pinocchio_model
    pd = pm.createData()
    q, v = robot.pinocchio_configuration(state)
    n = robot.n
    work = np.zeros((n + 1, WORK_COLUMNS))
    out = np.zeros(3 * n + 18)
    frames = [f for f in robot.feet if f]
    k = len(frames)
    obs = ResidualObserver(robot, 1e-3, 50.0, 50.0, ft_frames=frames)
    obs_c = ClassicalResidualObserver(robot, 1e-3, 50.0, ft_frames=frames)
    sensors = obs.sensors
    ft = (np.zeros((k, 3)), np.zeros((k, 3)))
    tau = np.zeros(n)
    args = (
        robot.tree_int, robot.tree_float, state.q, state.dq, state.base_angular_velocity,
        state.base_linear_velocity, state.base_quaternion, sensors.bodies,
        sensors.body_X_sensor, ft[0], ft[1], work, out,
    )  # fmt: skip
    vm = virtual_joint_model(robot)
    qv, dqv = virtual_coordinates(state)
    cwork = np.zeros(classical_work_shape(n + 6))
    cout = np.zeros(3 * (n + 6))
    ag = np.array([0.0, 0.0, -9.81])
    clock = [0.0, 0.0, 0.0]

    def update() -> None:
        clock[0] += 1e-3
        obs.update(state, tau, ft, t=clock[0])

    def update_classical() -> None:
        clock[1] += 1e-3
        obs_c.update(state, tau, ft, t=clock[1])

    # the base state estimator on a consistent standing sample (level base, reference
    # posture, the accelerometer reading gravity in the IMU frame), so that every
    # measurement is fused: the expensive path
    imu = next((f for f in ("imu_link", "imu_in_pelvis") if f in robot.frames), robot.root_link)
    base_est = BaseStateEstimator(robot, imu, feet=frames)
    q_stand = robot.reference_posture()
    pd_imu = pm.createData()
    pin.framesForwardKinematics(pm, pd_imu, robot.pinocchio_configuration(RobotState(
        q_stand, np.zeros(n), np.array([0, 0, 0, 1.0]), np.zeros(3), np.zeros(3)))[0])  # fmt: skip
    accel = pd_imu.oMf[pm.getFrameId(imu)].rotation.T @ np.array([0.0, 0.0, 9.81])
    gyro, dq_stand = np.zeros(3), np.zeros(n)
    ft_load = np.tile([0.0, 0.0, robot.total_mass * 9.81 / max(k, 1)], (k, 1))
    ft_mom = np.tile([0.5, -1.0, 0.0], (k, 1))

    def update_base_state() -> None:
        clock[2] += 1e-3
        base_est.update(q_stand, dq_stand, gyro, accel, ft_load, t=clock[2], ft_moment=ft_mom)

    def crba_nle() -> None:
        pin.crba(pm, pd, q)
        pin.nonLinearEffects(pm, pd, q, v)

    return {
        "pin.crba": lambda: pin.crba(pm, pd, q),
        "pin.nonLinearEffects": lambda: pin.nonLinearEffects(pm, pd, q, v),
        "pin.crba + pin.nonLinearEffects": crba_nle,
        "pin.computeCoriolisMatrix": lambda: pin.computeCoriolisMatrix(pm, pd, q, v),
        "floating_base_terms (matrices, Alg. 1+2, eq. 9, 13)": lambda: floating_base_terms(
            robot, state
        ),
        "O(n) momentum kernel (observer terms, 2 F/T)": lambda: momentum_terms_kernel(*args),
        "ResidualObserver.update (int + ext, 2 F/T)": update,
        "C_vᵀ q̇_v: n+6 modified NE calls (kernel)": lambda: classical_terms_kernel(
            vm.tree_int, vm.tree_float, qv, dqv, ag, cwork, cout
        ),
        "ClassicalResidualObserver.update (O(n²))": update_classical,
        "BaseStateEstimator.update (InEKF, IMU + 2 feet)": update_base_state,
        "virtual model H_v, Ḣ_v, C_v, g_v (matrices)": lambda: fixed_base_terms(vm, state),
    }


REFERENCE = "pin.crba + pin.nonLinearEffects"


def bench_calls(robot: RobotModel, rounds: int = 15) -> dict[str, tuple[float, float]]:
    """Median seconds per call and median per-round ratio to crba + nle, for every call."""
    times = interleaved_times(_functions(robot), rounds=rounds)
    ref = times[REFERENCE]
    return {name: (float(np.median(t)), float(np.median(t / ref))) for name, t in times.items()}


def bench_batch(robot: RobotModel, samples: int = 20_000, repeats: int = 3) -> float:
    """Samples per second of :func:`run_observers` on a synthetic log (median of repeats)."""
    state = _random_state(robot)
    frames = [f for f in robot.feet if f]
    k = len(frames)
    obs = ResidualObserver(robot, 1e-3, 50.0, 50.0, ft_frames=frames)
    T = samples
    rng = np.random.default_rng(1)
    arrays: dict[str, Any] = dict(
        time=np.arange(T) * 1e-3,
        q=state.q + 0.01 * rng.normal(size=(T, robot.n)),
        dq=rng.normal(size=(T, robot.n)),
        base_quaternion=np.tile(state.base_quaternion, (T, 1)),
        base_angular_velocity=rng.normal(size=(T, 3)),
        base_linear_velocity=rng.normal(size=(T, 3)),
        tau_motor=rng.normal(size=(T, robot.n)),
        ft_force=rng.normal(size=(T, k, 3)),
        ft_moment=rng.normal(size=(T, k, 3)),
    )
    run_observers(obs, **{key: val[:10] for key, val in arrays.items()})
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_observers(obs, **arrays)
        rates.append(T / (time.perf_counter() - t0))
    return float(np.median(rates))


def run(robot_name: str = "talos") -> dict[str, Any]:
    """Print and return the benchmark table (``contact-residuals benchmark``)."""
    robot = load_robot(robot_name)
    calls = bench_calls(robot)
    rate = bench_batch(robot)
    print(f"robot {robot.name}: n = {robot.n} joints, free-flyer base (interleaved rounds)")
    print(f"{'call':52s} {'median µs':>10s} {'× crba+nle':>11s}")
    for name, (t, ratio) in calls.items():
        print(f"{name:52s} {t * 1e6:10.2f} {ratio:11.2f}")
    upd = calls["ResidualObserver.update (int + ext, 2 F/T)"][0]
    cls = calls["ClassicalResidualObserver.update (O(n²))"][0]
    print(f"classical / (internal + external) update: {cls / upd:.1f}×")
    print(f"run_observers batch throughput: {rate:,.0f} samples/s")
    return {"calls": calls, "batch_samples_per_s": rate}
