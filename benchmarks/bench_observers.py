"""One observer update and the batch throughput, next to Pinocchio (same run).

Usage: python benchmarks/bench_observers.py [robot]
"""

import sys

from contact_residuals.dynamics.model import load_robot
from contact_residuals.experiments.timing import bench_batch, bench_calls

robot = load_robot(sys.argv[1] if len(sys.argv) > 1 else "talos")
calls = bench_calls(robot)
print(f"robot {robot.name}, n = {robot.n} (median µs, median per-round ratio)")
for name, (t, ratio) in calls.items():
    if name.startswith("pin.crba") or "update" in name:
        print(f"{name:52s} {t * 1e6:9.2f} µs {ratio:7.2f} × (crba + nle)")
upd = calls["ResidualObserver.update (int + ext, 2 F/T)"][0]
cls = calls["ClassicalResidualObserver.update (O(n²))"][0]
print(f"internal/classical speed-up: {cls / upd:.1f}×")
print(f"batch (run_observers) throughput: {bench_batch(robot):,.0f} samples/s")
base = calls["BaseStateEstimator.update (InEKF, IMU + 2 feet)"]
print(
    f"base state update: {base[0] * 1e6:.2f} µs = {base[1]:.2f} × (crba + nle), goals 5 µs, 0.5 ×"
)
