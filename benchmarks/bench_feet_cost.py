"""Cost of the observer update with foot estimation (no F/T) against the F/T robot's update,
beside Pinocchio's ``crba`` + ``nonLinearEffects`` (same run, interleaved rounds).

Per sample, in the batch path: ``run_observers`` with the robot's F/T sensors; ``run_observers``
with k = 0 plus :func:`~contact_residuals.contacts.foot_reactions.foot_reactions_kernel`
(all-feet fit, stance, the explaining feet's fit, the unexplained residual).

Usage: python benchmarks/bench_feet_cost.py [robot] [samples]
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

import contact_residuals as cr
from contact_residuals.contacts.foot_reactions import FootReactionSolver
from contact_residuals.contacts.known_contacts import known_contacts
from contact_residuals.experiments.timing import interleaved_times
from contact_residuals.observers.batch import run_observers
from contact_residuals.observers.kalman import observer_filter_gains
from contact_residuals.observers.residual import ResidualObserver

robot = cr.load_robot(sys.argv[1] if len(sys.argv) > 1 else "g1")
T = int(sys.argv[2]) if len(sys.argv) > 2 else 2000
n = robot.n
rng = np.random.default_rng(1)
q0 = robot.reference_posture()
arrays: dict[str, Any] = dict(
    time=np.arange(T) * 1e-3,
    q=q0 + 0.01 * rng.normal(size=(T, n)),
    dq=rng.normal(size=(T, n)),
    base_quaternion=np.tile([0.0, 0.0, 0.0, 1.0], (T, 1)),
    base_angular_velocity=rng.normal(size=(T, 3)),
    base_linear_velocity=rng.normal(size=(T, 3)),
    tau_motor=rng.normal(size=(T, n)),
)
frames = [f for f in robot.feet if f]
k = len(frames)
ft = dict(ft_force=rng.normal(size=(T, k, 3)), ft_moment=rng.normal(size=(T, k, 3)))
no_ft = dict(ft_force=np.zeros((T, 0, 3)), ft_moment=np.zeros((T, 0, 3)))
obs_ft = ResidualObserver(robot, 1e-3, 50.0, 50.0, ft_frames=frames)
obs_0 = ResidualObserver(robot, 1e-3, 50.0, 50.0)
solver = FootReactionSolver(robot, known_contacts(robot, ()).estimated)
Y = rng.normal(size=(T, n + 6))
sigma = np.full(n + 6, 0.1)
gains = observer_filter_gains(obs_0)  # the regressor through the residuals' filters


def with_ft() -> None:
    obs_ft.reset()
    run_observers(obs_ft, **arrays, **ft)


def with_feet() -> None:
    obs_0.reset()
    R = run_observers(obs_0, **arrays, **no_ft)
    solver.run(arrays["q"], arrays["base_quaternion"], R, sigma, None, gains, obs_0.dt)


def feet_only() -> None:
    solver.run(arrays["q"], arrays["base_quaternion"], Y, sigma, None, gains, obs_0.dt)


import pinocchio as pin  # noqa: E402

pm = robot.pinocchio_model
pd = pm.createData()
state = cr.RobotState(q0, np.zeros(n), np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3), np.zeros(3))
qp, vp = robot.pinocchio_configuration(state)


def crba_nle() -> None:
    for _ in range(T):
        pin.crba(pm, pd, qp)
        pin.nonLinearEffects(pm, pd, qp, vp)


for fn in (with_ft, with_feet, feet_only, crba_nle):
    fn()  # compile / warm
times = interleaved_times(
    {"ft": with_ft, "feet": with_feet, "feet_only": feet_only, "pin": crba_nle},
    rounds=7, min_time=0.0,
)  # fmt: skip
ref = times["pin"]
print(f"robot {robot.name}, n = {n}, {len(solver.frames)} {robot.foot_kind} feet; per sample "
      f"(median of rounds), × (crba + nle) and × the F/T update")  # fmt: skip
for name, label in (
    ("pin", "pin.crba + pin.nonLinearEffects"),
    ("ft", f"observer update, {k} F/T sensors"),
    ("feet", "observer update (k = 0) + foot estimation"),
    ("feet_only", "foot estimation alone"),
):
    t = times[name]
    print(f"{label:44s} {np.median(t) / T * 1e6:8.2f} µs {np.median(t / ref):6.2f} × "
          f"{np.median(t / times['ft']):6.2f} × F/T")  # fmt: skip
