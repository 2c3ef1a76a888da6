"""End-to-end bag benchmark: ``contact-residuals estimate BAG --map MAP`` on a long recording.

Writes an MCAP bag of ``--duration`` seconds (default 3600) of Talos data, the way a robot
records it: 1 kHz sensor_msgs/JointState (32 joints + 2 finger joints the model lacks),
1 kHz sensor_msgs/Imu, two 1 kHz geometry_msgs/WrenchStamped (feet) and 200 Hz
nav_msgs/Odometry (the base state, which this version needs), ≈ 4.2 messages per ms.
Signals are smooth synthetic motions (sines around the reference posture), not a simulation:
the benchmark measures throughput, not accuracy (tests/test_io_bags.py does that).

Then runs the estimate command in a child process (streamed: chunks of 10 s) and prints the
wall time, messages/s, samples/s and the child's peak RSS; with ``--duration`` shorter than
an hour it also prints the extrapolation to one hour (throughput is constant: the reader and
observers keep one chunk in memory).

    .venv/bin/python benchmarks/bench_bags.py --duration 600 [--no-classical] [--keep DIR]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

import contact_residuals as cr

MAP = """[topics]
joint_states = "/joint_states"
imu = "/imu"
odometry = "/odom"
[imu]
frame = "imu_link"
[[ft]]
topic = "/ft/left"
frame = "left_sole_link"
[[ft]]
topic = "/ft/right"
frame = "right_sole_link"
"""


def write_bag(path: Path, robot: cr.RobotModel, duration: float) -> int:
    """Write the benchmark bag; returns the number of messages."""
    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    Header, Time, Vec = (
        T["std_msgs/msg/Header"],
        T["builtin_interfaces/msg/Time"],
        T["geometry_msgs/msg/Vector3"],
    )
    names = [*robot.joint_names, "gripper_finger_a", "gripper_finger_b"]
    n = len(names)
    q0 = np.concatenate([robot.reference_posture(), np.zeros(2)])
    rng = np.random.default_rng(0)
    freq = rng.uniform(0.1, 1.0, n)
    phase = rng.uniform(0, 2 * np.pi, n)
    js = T["sensor_msgs/msg/JointState"](
        header=Header(stamp=Time(sec=0, nanosec=0), frame_id=""),
        name=names,
        position=np.zeros(n),
        velocity=np.zeros(n),
        effort=np.zeros(n),
    )
    z9 = np.zeros(9)
    quat = T["geometry_msgs/msg/Quaternion"]
    imu = T["sensor_msgs/msg/Imu"](
        header=Header(stamp=Time(sec=0, nanosec=0), frame_id="imu_link"),
        orientation=quat(x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=z9,
        angular_velocity=Vec(0.0, 0.0, 0.0),
        angular_velocity_covariance=z9,
        linear_acceleration=Vec(0.0, 0.0, 9.81),
        linear_acceleration_covariance=z9,
    )
    ws = [
        T["geometry_msgs/msg/WrenchStamped"](
            header=Header(stamp=Time(sec=0, nanosec=0), frame_id=f),
            wrench=T["geometry_msgs/msg/Wrench"](force=Vec(0.0, 0.0, 0.0), torque=Vec(0, 0, 0)),
        )
        for f in ("left_sole_link", "right_sole_link")
    ]
    odom = T["nav_msgs/msg/Odometry"](
        header=Header(stamp=Time(sec=0, nanosec=0), frame_id="odom"),
        child_frame_id=robot.root_link,
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=1.0),
                orientation=quat(x=0.0, y=0.0, z=0.0, w=1.0),
            ),
            covariance=np.zeros(36),
        ),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=Vec(0.0, 0.0, 0.0), angular=Vec(0, 0, 0)),
            covariance=np.zeros(36),
        ),
    )
    ser = ts.serialize_cdr
    origin = 1_700_000_000_000_000_000
    count = 0
    steps = int(round(duration * 1000))
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c_js = w.add_connection("/joint_states", js.__msgtype__, typestore=ts)
        c_imu = w.add_connection("/imu", imu.__msgtype__, typestore=ts)
        c_ft = [
            w.add_connection(f"/ft/{s}", ws[0].__msgtype__, typestore=ts) for s in ("left", "right")
        ]
        c_od = w.add_connection("/odom", odom.__msgtype__, typestore=ts)
        for k in range(steps):
            t = k * 1e-3
            stamp = origin + k * 1_000_000
            st = Time(sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000)
            s = np.sin(2 * np.pi * freq * t + phase)
            js.header.stamp = st
            js.position = q0 + 0.05 * s
            js.velocity = 0.1 * np.pi * freq * np.cos(2 * np.pi * freq * t + phase)
            js.effort = 20.0 * s
            w.write(c_js, stamp, ser(js, js.__msgtype__))
            imu.header.stamp = st
            imu.angular_velocity = Vec(0.01 * s[0], 0.01 * s[1], 0.01 * s[2])
            w.write(c_imu, stamp, ser(imu, imu.__msgtype__))
            for i, (c, m) in enumerate(zip(c_ft, ws, strict=True)):
                m.header.stamp = st
                m.wrench.force = Vec(5.0 * s[3 + i], 2.0 * s[5 + i], 450.0 + 30.0 * s[7 + i])
                w.write(c, stamp, ser(m, m.__msgtype__))
            count += 4
            if k % 5 == 0:
                odom.header.stamp = st
                yaw = 0.1 * np.sin(0.2 * t)
                odom.pose.pose.orientation = quat(
                    x=0.0, y=0.0, z=np.sin(yaw / 2), w=np.cos(yaw / 2)
                )
                odom.twist.twist.angular = Vec(0.0, 0.0, 0.02 * np.cos(0.2 * t))
                w.write(c_od, stamp, ser(odom, odom.__msgtype__))
                count += 1
    return count


def run_estimate(
    work: Path, bag: Path, args: argparse.Namespace, count: int, classical: bool
) -> None:
    """``contact-residuals estimate BAG`` in a child process; print time, rates, peak RSS."""
    out = work / "est.npz"
    cmd = [sys.executable, "-m", "contact_residuals", "estimate", str(bag)]
    cmd += ["--robot", args.robot, "--map", str(work / "map.toml"), "--out", str(out)]
    cmd += ["--no-progress"]
    if not classical:
        cmd.append("--no-classical")
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _, _, rusage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    err = proc.stderr.read() if proc.stderr else ""
    if rusage.ru_maxrss == 0 or not out.exists():
        sys.exit(f"estimate failed: {err.strip()}")
    rss_mb = rusage.ru_maxrss / 1024
    cpu = rusage.ru_utime + rusage.ru_stime
    samples = int(round(args.duration * 1000))
    what = "internal + external + classical" if classical else "internal + external"
    print(f"estimate ({what}): {wall:.1f} s wall ({cpu:.1f} s CPU), {count / wall:.0f} messages/s, "
          f"{samples / wall:.0f} samples/s, peak RSS {rss_mb:.0f} MB")  # fmt: skip
    if args.duration < 3600:
        print(f"  extrapolated to 1 h ({count * 3600 / args.duration / 1e6:.1f} M messages): "
              f"{wall * 3600 / args.duration / 60:.1f} min wall, "
              f"{cpu * 3600 / args.duration / 60:.1f} min CPU")  # fmt: skip
    out.unlink()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=3600.0, help="recording length, s")
    ap.add_argument("--robot", default="talos")
    ap.add_argument(
        "--classical", action="store_true", help="also run with the (O(n²)) classical residual"
    )
    ap.add_argument("--keep", default="", help="folder to keep the bag and estimate in")
    args = ap.parse_args()
    robot = cr.load_robot(args.robot)
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_bags."))
    work.mkdir(parents=True, exist_ok=True)
    bag = work / "bench"
    try:
        if bag.exists():
            shutil.rmtree(bag)
        t0 = time.perf_counter()
        count = write_bag(bag, robot, args.duration)
        t_write = time.perf_counter() - t0
        size = sum(f.stat().st_size for f in bag.iterdir())
        rate = count / t_write
        print(f"bag: {args.duration:g} s, {count} messages, {size / 1e6:.0f} MB, "
              f"written in {t_write:.0f} s ({rate:.0f} msg/s, rosbags writer)")  # fmt: skip
        (work / "map.toml").write_text(MAP)
        for classical in (False, True) if args.classical else (False,):
            run_estimate(work, bag, args, count, classical)
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
