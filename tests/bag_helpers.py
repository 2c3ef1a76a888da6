"""Write simulated robot logs as ROS 2 bags with rosbags' own writer (test data).

Independent of ``contact_residuals.io.bags``: messages are built from the log arrays here, each
topic at its own rate, with stamp jitter, dropped messages, extra joints and a shuffled joint
order, the way a robot records them.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

TS = get_typestore(Stores.ROS2_HUMBLE)
T_ = TS.types


def _time(ns: int) -> Any:
    return T_["builtin_interfaces/msg/Time"](
        sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000)
    )


def _header(ns: int, frame: str) -> Any:
    return T_["std_msgs/msg/Header"](stamp=_time(ns), frame_id=frame)


def _vec(v: np.ndarray) -> Any:
    return T_["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _interp(t: np.ndarray, tq: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Linear interpolation of rows of ``a`` (times ``t``) at ``tq``, clamped at the ends."""
    flat = a.reshape(a.shape[0], -1)
    out = np.stack([np.interp(tq, t, flat[:, j]) for j in range(flat.shape[1])], axis=1)
    return out.reshape((tq.shape[0],) + a.shape[1:])


def quat_to_matrix(xyzw: np.ndarray) -> np.ndarray:
    x, y, z, w = xyzw
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def write_bag(
    path: Path,
    log: Mapping[str, np.ndarray],
    storage: str = "mcap",
    imu_rate: float | None = None,
    odom_rate: float | None = None,
    jitter: float = 0.0,
    joint_jitter: float = 0.0,
    drop: tuple[int, ...] = (),
    origin_ns: int = 1_700_000_000_123_456_789,
    seed: int = 0,
    base_link: str = "base_link",
    imu_frame: str = "base_link",
    extra_joint: str | None = "finger_joint",
    overrides: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Write ``log`` as a rosbag2 bag; return the mapping (as a dict for ``parse_mapping``).

    Joint states keep the log's clock (stamps = origin + time); IMU, odometry and F/T are
    published at their own rates (the log's rate when None), their stamps jittered by
    ``jitter`` s (uniform), values interpolated from the log at the jittered stamps.
    ``joint_jitter``: the joint-state stamps scatter uniformly by that much (s) about the
    samples' true instants (a stamp taken off the real-time loop; the values stay the
    log's). ``drop``: joint-state sample indices not written. ``overrides``: topic → callable(msg,
    k) → msg applied before serialization (bad-input tests).
    """
    rng = np.random.default_rng(seed)
    t = np.asarray(log["time"], dtype=float)
    dt = float(np.median(np.diff(t)))
    names = [str(s) for s in log["joint_names"]]
    perm = rng.permutation(len(names))
    ov = dict(overrides or {})
    ft_frames = [str(s) for s in log["ft_frames"]]
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3

    def stamps(rate: float | None) -> np.ndarray:
        period = dt if rate is None else 1.0 / rate
        ts = np.arange(t[0], t[-1] + 0.5 * dt, period)
        if jitter > 0:
            ts = ts + rng.uniform(-jitter, jitter, ts.shape)
            ts[0] = max(ts[0], t[0])
            ts = np.sort(ts)
        return ts

    def ns(x: float) -> int:
        return origin_ns + int(round(x * 1e9))

    msgs: list[tuple[int, str, str, Any]] = []
    JS = T_["sensor_msgs/msg/JointState"]
    js_jitter = rng.uniform(-joint_jitter, joint_jitter, t.shape[0]) if joint_jitter > 0 else None
    if js_jitter is not None:
        js_jitter[0] = abs(js_jitter[0])  # the first joint state starts the log
    for k in range(t.shape[0]):
        if k in drop:
            continue
        nm = [names[i] for i in perm]
        pos = log["q"][k][perm]
        vel = log["dq"][k][perm]
        eff = log["tau_motor"][k][perm]
        if extra_joint:
            nm = nm[:3] + [extra_joint] + nm[3:]
            pos, vel, eff = (np.insert(a, 3, 0.5) for a in (pos, vel, eff))
        tk = t[k] + (js_jitter[k] if joint_jitter > 0 else 0.0)
        m = JS(header=_header(ns(tk), ""), name=nm, position=pos, velocity=vel, effort=eff)
        msgs.append((ns(tk), "/joint_states", JS.__msgtype__, (m, k)))
    Odom = T_["nav_msgs/msg/Odometry"]
    P = T_["geometry_msgs/msg/Pose"]
    ts = stamps(odom_rate)
    pos = _interp(t, ts, log["base_position"])
    qu = _interp(t, ts, log["base_quaternion"])
    qu /= np.linalg.norm(qu, axis=1, keepdims=True)
    w0 = _interp(t, ts, log["base_angular_velocity"])
    v0 = _interp(t, ts, log["base_linear_velocity"])
    for k in range(ts.shape[0]):
        pose = P(
            position=T_["geometry_msgs/msg/Point"](x=pos[k, 0], y=pos[k, 1], z=pos[k, 2]),
            orientation=T_["geometry_msgs/msg/Quaternion"](
                x=qu[k, 0], y=qu[k, 1], z=qu[k, 2], w=qu[k, 3]
            ),
        )
        m = Odom(
            header=_header(ns(ts[k]), "odom"),
            child_frame_id=base_link,
            pose=T_["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=T_["geometry_msgs/msg/TwistWithCovariance"](
                twist=T_["geometry_msgs/msg/Twist"](linear=_vec(v0[k]), angular=_vec(w0[k])),
                covariance=np.zeros(36),
            ),
        )
        msgs.append((ns(ts[k]), "/odom", Odom.__msgtype__, (m, k)))
    Imu = T_["sensor_msgs/msg/Imu"]
    ts = stamps(imu_rate)
    w0 = _interp(t, ts, log["base_angular_velocity"])
    qu = _interp(t, ts, log["base_quaternion"])
    quats, vels = log["base_quaternion"], log["base_linear_velocity"]
    v_world = np.array([quat_to_matrix(q) @ v for q, v in zip(quats, vels, strict=True)])
    a_world = np.gradient(v_world, t, axis=0) + np.array([0.0, 0.0, 9.81])
    a_w = _interp(t, ts, a_world)
    for k in range(ts.shape[0]):
        acc = quat_to_matrix(qu[k] / np.linalg.norm(qu[k])).T @ a_w[k]
        m = Imu(
            header=_header(ns(ts[k]), imu_frame),
            orientation=T_["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            orientation_covariance=np.zeros(9),
            angular_velocity=_vec(w0[k]),
            angular_velocity_covariance=np.zeros(9),
            linear_acceleration=_vec(acc),
            linear_acceleration_covariance=np.zeros(9),
        )
        msgs.append((ns(ts[k]), "/imu", Imu.__msgtype__, (m, k)))
    W = T_["geometry_msgs/msg/WrenchStamped"]
    for i, frame in enumerate(ft_frames):
        ts = stamps(None)
        f = _interp(t, ts, log["ft_force"][:, i])
        mo = _interp(t, ts, log["ft_moment"][:, i])
        for k in range(ts.shape[0]):
            m = W(
                header=_header(ns(ts[k]), frame),
                wrench=T_["geometry_msgs/msg/Wrench"](force=_vec(f[k]), torque=_vec(mo[k])),
            )
            msgs.append((ns(ts[k]), f"/ft/{frame}", W.__msgtype__, (m, k)))
    msgs.sort(key=lambda x: x[0])
    with Writer(path, version=9, storage_plugin=plugin) as w:
        conns: dict[str, Any] = {}
        for topic, msgtype in dict((m[1], m[2]) for m in msgs).items():
            conns[topic] = w.add_connection(topic, msgtype, typestore=TS)
        for stamp, topic, msgtype, (m, k) in msgs:
            if topic in ov:
                m = ov[topic](m, k)
                if m is None:
                    continue
            w.write(conns[topic], stamp, TS.serialize_cdr(m, msgtype))
    return {
        "topics": {"joint_states": "/joint_states", "imu": "/imu", "odometry": "/odom"},
        "imu": {"frame": imu_frame},
        "ft": [{"topic": f"/ft/{f}", "frame": f} for f in ft_frames],
        "time": {"stamp": "header"},
    }
