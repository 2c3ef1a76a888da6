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

from .dynamics import floating_base_terms
from .model import RobotModel, load_robot
from .momentum import WORK_COLUMNS, momentum_terms_kernel
from .observers import ClassicalResidualObserver, ResidualObserver, run_observers
from .state import RobotState
from .virtual_model import fixed_base_terms, virtual_joint_model

__all__ = ["median_time", "bench_dynamics", "bench_observers", "run"]


def median_time(fn: Callable[[], Any], repeats: int = 7, min_time: float = 0.05) -> float:
    """Median seconds per call of ``fn`` over ``repeats`` loops of ≥ ``min_time`` each."""
    fn()
    n = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        if time.perf_counter() - t0 >= min_time / 4 or n > 1_000_000:
            break
        n *= 4
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        times.append((time.perf_counter() - t0) / n)
    return float(np.median(times))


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


def _pinocchio_reference(robot: RobotModel, state: RobotState) -> dict[str, float]:
    import pinocchio as pin

    pm = robot.pinocchio_model
    pd = pm.createData()
    q, v = robot.pinocchio_configuration(state)
    t_crba = median_time(lambda: pin.crba(pm, pd, q))
    t_nle = median_time(lambda: pin.nonLinearEffects(pm, pd, q, v))
    t_cor = median_time(lambda: pin.computeCoriolisMatrix(pm, pd, q, v))
    return {"crba": t_crba, "nle": t_nle, "crba+nle": t_crba + t_nle, "coriolis": t_cor}


def bench_dynamics(robot: RobotModel) -> dict[str, float]:
    """Seconds per call: floating_base_terms, the O(n) momentum kernel, C_v (O(n²))."""
    state = _random_state(robot)
    ref = _pinocchio_reference(robot, state)
    n = robot.n
    work = np.zeros((n + 1, WORK_COLUMNS))
    out = np.zeros(2 * n + 12)
    ftb = np.zeros(0, dtype=np.int64)
    ftX = np.zeros((0, 36))
    ft = np.zeros((0, 3))
    args = (
        robot.tree_int,
        robot.tree_float,
        state.q,
        state.dq,
        state.base_angular_velocity,
        state.base_linear_velocity,
        state.base_quaternion,
        ftb,
        ftX,
        ft,
        ft,
        work,
        out,
    )
    vm = virtual_joint_model(robot)
    return {
        **{f"pin_{k}": v for k, v in ref.items()},
        "floating_base_terms": median_time(lambda: floating_base_terms(robot, state), repeats=5),
        "momentum_kernel": median_time(lambda: momentum_terms_kernel(*args)),
        "virtual_C_v_terms": median_time(lambda: fixed_base_terms(vm, state), repeats=3),
    }


def bench_observers(robot: RobotModel, samples: int = 20_000) -> dict[str, float]:
    """Seconds per ResidualObserver / ClassicalResidualObserver update; batch throughput."""
    state = _random_state(robot)
    ref = _pinocchio_reference(robot, state)
    frames = [f for f in robot.feet if f]
    k = len(frames)
    obs = ResidualObserver(robot, 1e-3, 50.0, 50.0, ft_frames=frames)
    tau = np.zeros(robot.n)
    ft = (np.zeros((k, 3)), np.zeros((k, 3)))
    clock = [0.0]

    def step() -> None:
        clock[0] += 1e-3
        obs.update(state, tau, ft, t=clock[0])

    t_update = median_time(step)
    obs_c = ClassicalResidualObserver(robot, 1e-3, 50.0, ft_frames=frames)
    clock_c = [0.0]

    def step_c() -> None:
        clock_c[0] += 1e-3
        obs_c.update(state, tau, ft, t=clock_c[0])

    t_classical = median_time(step_c, repeats=3)
    T = samples
    rng = np.random.default_rng(1)
    quat = np.tile(state.base_quaternion, (T, 1))
    arrays: dict[str, Any] = dict(
        time=np.arange(T) * 1e-3,
        q=state.q + 0.01 * rng.normal(size=(T, robot.n)),
        dq=rng.normal(size=(T, robot.n)),
        base_quaternion=quat,
        base_angular_velocity=rng.normal(size=(T, 3)),
        base_linear_velocity=rng.normal(size=(T, 3)),
        tau_motor=rng.normal(size=(T, robot.n)),
        ft_force=rng.normal(size=(T, k, 3)),
        ft_moment=rng.normal(size=(T, k, 3)),
    )
    run_observers(obs, **{key: v[:10] for key, v in arrays.items()})
    t0 = time.perf_counter()
    run_observers(obs, **arrays)
    t_batch = time.perf_counter() - t0
    return {
        **{f"pin_{key}": v for key, v in ref.items()},
        "observer_update": t_update,
        "classical_update": t_classical,
        "batch_samples_per_s": T / t_batch,
    }


def run(robot_name: str = "talos") -> dict[str, dict[str, float]]:
    """Print and return both benchmark tables (``contact-residuals benchmark``)."""
    robot = load_robot(robot_name)
    d = bench_dynamics(robot)
    o = bench_observers(robot)
    ref = d["pin_crba+nle"]
    print(f"robot {robot.name}: n = {robot.n} joints, free-flyer base")
    print(f"{'quantity':44s} {'median µs':>10s} {'× crba+nle':>11s}")
    rows = [
        ("pin.crba", d["pin_crba"]),
        ("pin.nonLinearEffects", d["pin_nle"]),
        ("pin.crba + pin.nonLinearEffects", ref),
        ("pin.computeCoriolisMatrix", d["pin_coriolis"]),
        ("floating_base_terms (all matrices, Alg. 1+2)", d["floating_base_terms"]),
        ("O(n) momentum kernel (observer terms)", d["momentum_kernel"]),
        ("virtual model H_v, C_v (n+6 NE calls), g_v", d["virtual_C_v_terms"]),
        ("ResidualObserver.update (int + ext, 2 F/T)", o["observer_update"]),
        ("ClassicalResidualObserver.update (C_v O(n²))", o["classical_update"]),
    ]
    for name, t in rows:
        print(f"{name:44s} {t * 1e6:10.2f} {t / ref:11.2f}")
    ratio_obs = o["observer_update"] / o["pin_crba+nle"]
    print(f"observer update / (crba + nle), same run: {ratio_obs:.2f}")
    print(
        f"classical / internal+external update: {o['classical_update'] / o['observer_update']:.1f}×"
    )
    print(f"run_observers batch throughput: {o['batch_samples_per_s']:,.0f} samples/s")
    return {"dynamics": d, "observers": o}
