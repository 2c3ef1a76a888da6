"""Floating-base terms and C_v next to Pinocchio's crba + nonLinearEffects, same run.

Usage: python benchmarks/bench_dynamics.py [robot]
"""

import sys

from contact_residuals.dynamics.model import load_robot
from contact_residuals.experiments.timing import bench_calls

robot = load_robot(sys.argv[1] if len(sys.argv) > 1 else "talos")
calls = bench_calls(robot)
print(f"robot {robot.name}, n = {robot.n} (median µs, median per-round ratio)")
for name, (t, ratio) in calls.items():
    if "update" not in name:
        print(f"{name:52s} {t * 1e6:9.2f} µs {ratio:7.2f} × (crba + nle)")
