"""The O(n) momentum kernel against the matrices of floating_base_terms (eq. 9, 13, 16)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import robot_named
from dyn_helpers import random_state, rel_err
from random_trees import random_tree

from contact_residuals.dynamics.floating_base import floating_base_terms
from contact_residuals.dynamics.momentum import WORK_COLUMNS, momentum_terms_kernel
from contact_residuals.observers.ft_sensors import FTSensors


def _check(robot, state, frames, rng) -> None:  # type: ignore[no-untyped-def]
    n = robot.n
    sensors = FTSensors.at(robot, frames)
    k = sensors.k
    ftf, ftm = rng.normal(size=(k, 3)) * 50, rng.normal(size=(k, 3)) * 5
    work = np.zeros((n + 1, WORK_COLUMNS))
    out = np.zeros(3 * n + 18)
    momentum_terms_kernel(
        robot.tree_int,
        robot.tree_float,
        state.q,
        state.dq,
        state.base_angular_velocity,
        state.base_linear_velocity,
        state.base_quaternion,
        sensors.bodies,
        sensors.body_X_sensor,
        ftf,
        ftm,
        work,
        out,
    )
    T = floating_base_terms(robot, state)
    v0, dq = state.v0, state.dq
    assert rel_err(out[:n], T.H_fb @ dq) < 1e-10
    assert rel_err(out[n : 2 * n], T.H_fb_dot @ dq - T.C_fb) < 1e-10
    assert rel_err(out[2 * n : 2 * n + 6], T.I0c @ v0 + T.F @ dq) < 1e-10
    assert rel_err(out[2 * n + 6 : 2 * n + 12], T.I0c_dot @ v0 + T.F_dot @ dq - T.p0c) < 1e-10
    # known wrenches: τ̄_c = Σ J_fbᵀ w (eq. 10) and f̄_sum = Σ w, with w in F0
    tau_c = np.zeros(n)
    f_sum = np.zeros(6)
    for s, name in enumerate(frames):
        fr = robot.frame(name)
        R0 = T.body_R[fr.body] @ fr.body_R_frame  # F0_R_sensor
        p0 = T.body_p[fr.body] + T.body_R[fr.body] @ fr.body_p_frame
        f0 = R0 @ ftf[s]
        m0 = R0 @ ftm[s] + np.cross(p0, f0)
        w = np.concatenate([m0, f0])
        tau_c += T.wrench_jacobian_transpose(fr.body) @ w
        f_sum += w
    assert rel_err(out[2 * n + 12 : 3 * n + 12], tau_c) < 1e-10
    assert rel_err(out[3 * n + 12 :], f_sum) < 1e-10


@pytest.mark.parametrize("name", ["talos", "icub", "g1", "romeo"])
def test_momentum_kernel_bundled(name: str) -> None:
    robot = robot_named(name)
    rng = np.random.default_rng(4)
    frames = [f for f in robot.feet if f] + [robot.link_names[len(robot.link_names) // 2]]
    for _ in range(3):
        _check(robot, random_state(robot, rng), frames, rng)


def test_momentum_kernel_random_trees(tmp_path) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(8)
    for seed in range(10):
        robot = random_tree(tmp_path, 200 + seed)
        frames = [robot.link_names[-1], robot.link_names[0]]
        _check(robot, random_state(robot, rng), frames, rng)
