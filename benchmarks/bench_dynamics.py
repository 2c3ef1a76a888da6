"""Median time of the floating-base terms on a robot next to Pinocchio (same run).

Usage: python benchmarks/bench_dynamics.py [robot]
"""

import sys

from contact_residuals.benchmarking import bench_dynamics
from contact_residuals.model import load_robot

robot = load_robot(sys.argv[1] if len(sys.argv) > 1 else "talos")
d = bench_dynamics(robot)
ref = d["pin_crba+nle"]
print(f"robot {robot.name}, n = {robot.n}")
for key, t in d.items():
    print(f"{key:28s} {t * 1e6:9.2f} µs   {t / ref:6.2f} × (crba + nle)")
