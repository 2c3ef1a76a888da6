"""Median time of one observer update and batch throughput, next to Pinocchio (same run).

Usage: python benchmarks/bench_observers.py [robot]
"""

import sys

from contact_residuals.benchmarking import bench_observers
from contact_residuals.model import load_robot

robot = load_robot(sys.argv[1] if len(sys.argv) > 1 else "talos")
o = bench_observers(robot)
ref = o["pin_crba+nle"]
print(f"robot {robot.name}, n = {robot.n}")
for key in ("pin_crba", "pin_nle", "pin_crba+nle", "observer_update", "classical_update"):
    print(f"{key:28s} {o[key] * 1e6:9.2f} µs   {o[key] / ref:6.2f} × (crba + nle)")
print(f"internal/classical speed-up: {o['classical_update'] / o['observer_update']:.1f}×")
print(f"batch (run_observers) throughput: {o['batch_samples_per_s']:,.0f} samples/s")
