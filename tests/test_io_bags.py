"""ROS 2 bags in (MCAP, sqlite3) and estimates out as MCAP, against the ``.npz`` path."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
import shutil
import warnings
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from bag_helpers import TS, write_bag
from helpers import make_estimate

from contact_residuals import ContactResidualsError, load_robot
from contact_residuals.cli import main
from contact_residuals.io.bag_export import export_estimate
from contact_residuals.io.bag_mapping import parse_mapping, read_mapping
from contact_residuals.io.bags import iter_bag, read_bag, read_bag_segments
from contact_residuals.io.estimate import read_estimate
from contact_residuals.io.log import log_from_dict, read_log
from contact_residuals.pipeline.estimation import estimate_chunks, estimate_log
from contact_residuals.sim import load_scenario, simulate

pytestmark = pytest.mark.filterwarnings("ignore:topic /joint_states. ignoring joint")
KEYS = ("r_int", "r_ext_force", "r_ext_moment", "r_classical")
MAPS = Path(__file__).parent.parent / "contact_residuals" / "maps"


@cache
def robot() -> Any:
    return load_robot("talos")


@cache
def sim_log() -> dict[str, np.ndarray]:
    """2 s of Talos with a sinusoidal push on the shoulder from t = 1 s (noise-free)."""
    sc = load_scenario("shoulder-sine").with_(duration=2.0)
    return simulate(sc, robot=robot())


@cache
def npz_estimate() -> dict[str, np.ndarray]:
    return estimate_log(robot(), log_from_dict(sim_log(), robot()), torque_hold="previous")


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    """Relative RMS error of ``b`` against ``a`` over the contact interval (t >= 1 s)."""
    c = sim_log()["time"] >= 1.0
    return float(np.sqrt(np.mean((a[c] - b[c]) ** 2)) / np.sqrt(np.mean(a[c] ** 2)))


def bag(tmp_path: Path, name: str = "bag", **kw: Any) -> tuple[Path, Any]:
    p = tmp_path / name
    m = write_bag(p, sim_log(), **kw)
    return p, parse_mapping(m)


def mapping_file(tmp_path: Path, m: dict[str, Any]) -> Path:
    lines = ["[topics]"]
    lines += [f'{k} = "{v}"' for k, v in m["topics"].items()]
    lines += ["[imu]", f'frame = "{m["imu"]["frame"]}"']
    for ft in m["ft"]:
        lines += ["[[ft]]", f'topic = "{ft["topic"]}"', f'frame = "{ft["frame"]}"']
    lines += ["[time]"] + [f"{k} = {v!r}".replace("'", '"') for k, v in m["time"].items()]
    p = tmp_path / "map.toml"
    p.write_text("\n".join(lines) + "\n")
    return p


# ---------------------------------------------------------------------------- equal to npz
@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_equal_rates_match_npz(tmp_path: Path, storage: str) -> None:
    p, m = bag(tmp_path, storage=storage)
    log = read_bag(p, robot(), m)
    ref = log_from_dict(sim_log(), robot())
    assert len(log) == len(ref)
    np.testing.assert_allclose(log.time, ref.time - ref.time[0], atol=1e-9)
    np.testing.assert_array_equal(log.q, ref.q)
    est = estimate_log(robot(), log, torque_hold="previous")
    for k in KEYS:
        assert rel_err(npz_estimate()[k], est[k]) <= 1e-3, k


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_mixed_rates_and_jitter_match_npz(tmp_path: Path, storage: str) -> None:
    """500 Hz IMU, 200 Hz odometry, 0.2 ms jitter on every non-joint topic: <= 1 %."""
    p, m = bag(tmp_path, storage=storage, imu_rate=500, odom_rate=200, jitter=2e-4, seed=3)
    log = read_bag(p, robot(), m)
    est = estimate_log(robot(), log, torque_hold="previous")
    errs = {k: rel_err(npz_estimate()[k], est[k]) for k in KEYS}
    assert max(errs.values()) <= 0.01, errs
    # the resampled IMU is the base angular velocity (published in the base frame)
    np.testing.assert_allclose(
        log.imu_angular_velocity, sim_log()["base_angular_velocity"], atol=2e-3
    )


@cache
def moving_log() -> dict[str, np.ndarray]:
    """The shoulder push of :func:`sim_log` while both arms swing (elbows 1 rad at 1.5 Hz,
    shoulders 0.6 rad at 1 Hz): momenta change fast, so a wrong dt shows."""
    from contact_residuals.sim.scenario import MotionSpec

    motions = tuple(
        MotionSpec(f"arm_{side}_{j}_joint", amp, f, start=0.1)
        for side in ("left", "right")
        for j, amp, f in ((4, -1.0, 1.5), (1, 0.6, 1.0))
    )
    sc = load_scenario("shoulder-sine").with_(duration=2.0, motions=motions)
    return simulate(sc, robot=robot())


def test_jittered_joint_stamps_clock_model(tmp_path: Path) -> None:
    """1 kHz joint states stamped off the loop (0.2 ms scatter), 500 Hz IMU, every other topic
    scattered by 0.2 ms too, 0.1 % of the joint states lost, arms swinging: the clock model
    gives the residuals of the ``.npz`` path within 1 %; the raw stamps as sampling instants
    do not (dt 20 % off: r_int 3.7 % off). (A 200 Hz odometry adds its own interpolation
    error on this motion, ≈ 3 % on r_ext with or without a clock: see the next test for the
    mixed rates of a standing robot.)"""
    sim = moving_log()
    ref = estimate_log(robot(), log_from_dict(sim, robot()), torque_hold="previous")
    ref_t = sim["time"]
    drop = tuple(int(k) for k in np.random.default_rng(5).choice(np.arange(100, ref_t.size), 2))
    kept = np.setdiff1d(np.arange(ref_t.size), drop)
    kw: dict[str, Any] = dict(imu_rate=500, jitter=2e-4, joint_jitter=2e-4)
    p = tmp_path / "bag"
    md = write_bag(p, sim, drop=drop, seed=7, **kw)
    errs = {}
    for clock in ("auto", "stamps"):
        mp = parse_mapping({**md, "time": {"clock": clock}})
        log = read_bag(p, robot(), mp)
        assert len(log) == kept.size
        meta = log.metadata["clock"]
        est = estimate_log(robot(), log, torque_hold="previous")
        c = ref_t[kept] >= 1.0
        errs[clock] = {
            k: float(
                np.sqrt(np.mean((ref[k][kept][c] - est[k][c]) ** 2))
                / np.sqrt(np.mean(ref[k][kept][c] ** 2))
            )
            for k in KEYS
        }
        if clock == "auto":
            assert meta["mode"] == "regular" and meta["reason"].startswith("stamps scatter")
            assert meta["rate_hz"] == pytest.approx(1000.0, rel=1e-4)
            assert 0.8e-4 < meta["jitter_rms_s"] < 1.5e-4  # uniform ±0.2 ms: 0.115 ms RMS
            assert meta["interval_autocorrelation"] < -0.4
            # the instants recovered: the lost samples stay holes of two periods
            dev = (log.time - log.time[0]) - (ref_t[kept] - ref_t[0])
            dev -= dev.mean()
            assert np.sqrt(np.mean(dev**2)) < 2e-5 and np.max(np.abs(dev)) < 6e-5  # vs ±0.2 ms
            assert np.max(np.diff(log.time)) == pytest.approx(2e-3, rel=0.05)  # a lost sample
        else:
            assert meta["mode"] == "stamps"
    assert max(errs["auto"].values()) <= 0.01, errs
    assert errs["stamps"]["r_int"] > 0.02, errs  # what the clock model removes


def test_jittered_joint_stamps_mixed_rates_standing(tmp_path: Path) -> None:
    """The mixed rates of :func:`test_mixed_rates_and_jitter_match_npz` (500 Hz IMU, 200 Hz
    odometry, 0.2 ms scatter) with the joint states scattered as well: ≤ 1 %."""
    p, m = bag(tmp_path, imu_rate=500, odom_rate=200, jitter=2e-4, joint_jitter=2e-4, seed=4)
    log = read_bag(p, robot(), m)
    assert log.metadata["clock"]["mode"] == "regular"
    est = estimate_log(robot(), log, torque_hold="previous")
    errs = {k: rel_err(npz_estimate()[k], est[k]) for k in KEYS}
    assert max(errs.values()) <= 0.01, errs


def test_clock_model_keeps_uneven_sampling(tmp_path: Path) -> None:
    """Stamps of a loop that truly samples unevenly (each period drawn anew) are kept."""
    log = dict(sim_log())
    rng = np.random.default_rng(2)
    dt = 1e-3 * (1.0 + 0.2 * rng.uniform(-1.0, 1.0, log["time"].size - 1))
    log["time"] = np.concatenate([[0.0], np.cumsum(dt)])
    p = tmp_path / "uneven"
    mp = parse_mapping(write_bag(p, log))
    got = read_bag(p, robot(), mp)
    assert got.metadata["clock"]["mode"] == "stamps"
    assert abs(got.metadata["clock"]["interval_autocorrelation"]) < 0.15
    np.testing.assert_allclose(got.time, log["time"] - log["time"][0], atol=1e-9)


def test_streaming_equals_in_memory(tmp_path: Path) -> None:
    p, m = bag(tmp_path, imu_rate=500, odom_rate=200, jitter=2e-4)
    full = read_bag(p, robot(), m)
    ref = estimate_log(robot(), full)
    for chunk in (97, 1000):
        parts = list(iter_bag(p, robot(), m, chunk=chunk))
        assert len(parts) > 1 and {s for s, _ in parts} == {0}
        assert max(len(c) for _, c in parts) <= chunk
        np.testing.assert_array_equal(np.concatenate([c.time for _, c in parts]), full.time)
        np.testing.assert_array_equal(np.concatenate([c.ft_force for _, c in parts]), full.ft_force)
        est = list(estimate_chunks(robot(), iter(parts)))
        for k in KEYS:
            np.testing.assert_array_equal(np.concatenate([e[k] for e in est]), ref[k])


def test_fixed_lag_streaming_equals_in_memory(tmp_path: Path) -> None:
    """``--smooth-lag``: chunks of any size give the in-memory fixed-lag estimate (released
    in blocks of the lag), causal rows the Kalman observer's; the lag smooths."""
    p, m = bag(tmp_path)
    full = read_bag(p, robot(), m)
    ref = estimate_log(robot(), full, noise="standard", smooth_lag=0.1, classical=False)
    keys = ("r_int", "r_ext_force", "r_ext_moment", "r_int_causal", "r_ext_force_causal")
    for chunk in (97, 1000):
        parts = list(iter_bag(p, robot(), m, chunk=chunk))
        est = list(estimate_chunks(robot(), iter(parts), classical=False, noise="standard",
                                   smooth_lag=0.1))  # fmt: skip
        np.testing.assert_array_equal(np.concatenate([e["time"] for e in est]), full.time)
        for k in keys:
            np.testing.assert_allclose(np.concatenate([e[k] for e in est]), ref[k], atol=1e-9)
    # the causal rows are the plain Kalman estimate's
    causal = estimate_log(robot(), full, noise="standard", classical=False)
    np.testing.assert_array_equal(ref["r_int_causal"], causal["r_int"])
    with pytest.raises(ContactResidualsError, match="GLR window"):
        list(estimate_chunks(robot(), iter(parts), noise="standard", smooth_lag=0.01))


def test_joint_order_and_extra_joints(tmp_path: Path) -> None:
    """Joints matched by name, also when the order and the frame ids change mid-bag (a new
    byte layout: decoded by rosbags again, then read at its own offsets)."""

    def reorder(msg: Any, k: int) -> Any:
        if k >= 1000:
            msg.name, msg.position, msg.velocity, msg.effort = (
                list(msg.name)[::-1],
                msg.position[::-1].copy(),
                msg.velocity[::-1].copy(),
                msg.effort[::-1].copy(),
            )
        return msg

    def new_frame(msg: Any, k: int) -> Any:
        if k >= 700:
            msg.header.frame_id = "a_much_longer_frame_name"
        return msg

    ov = {"/joint_states": reorder, "/imu": new_frame}
    p, m = bag(tmp_path, extra_joint="finger_joint", seed=5, overrides=ov)
    with pytest.warns(UserWarning, match="finger_joint"):
        log = read_bag(p, robot(), m)
    assert log.joint_names == robot().joint_names
    np.testing.assert_array_equal(log.tau_motor, sim_log()["tau_motor"])
    np.testing.assert_array_equal(log.dq, sim_log()["dq"])
    # without an [imu] frame in the mapping, the header frame must be a robot frame
    m2 = parse_mapping({**_as_dict(m), "imu": {}})
    with pytest.raises(
        ContactResidualsError, match="'base_link' to 'a_much_longer_frame_name' at t = 0.700"
    ):
        read_bag(p, robot(), m2)


def test_slerp_between_odometry_messages(tmp_path: Path) -> None:
    """Quaternions are slerped: unit norm, and within the chord of the two messages."""
    p, m = bag(tmp_path, odom_rate=100)
    log = read_bag(p, robot(), m)
    np.testing.assert_allclose(np.linalg.norm(log.base_quaternion, axis=1), 1.0, atol=1e-12)
    q_ref = sim_log()["base_quaternion"]
    err = np.abs(np.abs(np.einsum("ij,ij->i", log.base_quaternion, q_ref)) - 1.0)
    assert err.max() < 1e-6


def test_hold_and_gaps(tmp_path: Path) -> None:
    # a dropped F/T message is bridged (interpolation); the last one is held one period
    def drop_ft(msg: Any, k: int) -> Any:
        return None if k in (400, 401) or k == 1999 else msg

    p, m = bag(tmp_path, overrides={"/ft/left_sole_link": drop_ft})
    log = read_bag(p, robot(), m)
    assert len(log) == 2000
    np.testing.assert_allclose(log.ft_force[-1, 0], sim_log()["ft_force"][-2, 0], rtol=1e-12)

    # topics that start later / end earlier than the joint states: those samples are trimmed
    def late(msg: Any, k: int) -> Any:
        return None if k < 30 else msg

    def early(msg: Any, k: int) -> Any:
        return None if k >= 1980 else msg

    p, m = bag(tmp_path, "trim", overrides={"/imu": late, "/ft/right_sole_link": early})
    with pytest.warns(UserWarning) as rec:
        log = read_bag(p, robot(), m)
    texts = [str(w.message) for w in rec]
    assert any("dropping 29 " in w and "before the messages of topic(s) /imu" in w for w in texts)
    assert any(
        "dropping 19 " in w and "after the messages of topic(s) /ft/right" in w for w in texts
    )
    assert len(log) == 2000 - 29 - 19
    np.testing.assert_array_equal(log.q, sim_log()["q"][29:1981])
    # 100 ms without joint states: an error naming the topic and time, or two segments
    p, m = bag(tmp_path, "gap", drop=tuple(range(500, 600)))
    with pytest.raises(ContactResidualsError, match=r"/joint_states: gap of 0.101.*t = 0.600"):
        read_bag(p, robot(), m)
    split = parse_mapping({**_as_dict(m), "time": {"on_gap": "split"}})
    segs = read_bag_segments(p, robot(), split)
    assert [len(s) for s in segs] == [500, 1400]
    mp = mapping_file(tmp_path, {**write_bag_mapping(), "time": {"on_gap": "split"}})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        argv = ["import", str(p), "--robot", "talos", "--map", str(mp)]
        assert main([*argv, "--out", str(tmp_path / "log.npz")]) == 0
    assert [len(read_log(tmp_path / f"log-{i}.npz")) for i in (1, 2)] == [500, 1400]

    # 80 ms without odometry: its samples are dropped, the log split around them
    def drop_odom(msg: Any, k: int) -> Any:
        return None if 1200 <= k < 1280 else msg

    p, m = bag(tmp_path, "gap2", overrides={"/odom": drop_odom})
    with pytest.raises(ContactResidualsError, match=r"topic /odom: no message within 0.05 s"):
        read_bag(p, robot(), m)
    segs = read_bag_segments(
        p, robot(), parse_mapping({**_as_dict(m), "time": {"on_gap": "split"}})
    )
    assert len(segs) == 2 and sum(len(s) for s in segs) < 2000
    assert segs[1].time[0] - segs[0].time[-1] > 0.05


def _as_dict(m: Any) -> dict[str, Any]:
    return {
        "topics": {"joint_states": m.joint_states, "imu": m.imu, "odometry": m.odometry},
        "imu": {"frame": m.imu_frame},
        "ft": [{"topic": t, "frame": f} for t, f in m.ft],
    }


def test_example_maps() -> None:
    for name, robot_name in (("talos", "talos"), ("g1", "g1")):
        m = read_mapping(MAPS / f"{name}.toml")
        r = load_robot(robot_name)
        for _, frame in m.ft:
            assert frame in r.frames
        assert m.imu_frame in r.frames


# ---------------------------------------------------------------------------- command line
def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def test_cli_import_estimate_export(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p, _ = bag(tmp_path, imu_rate=500, odom_rate=200, jitter=2e-4)
    mp = mapping_file(tmp_path, write_bag(tmp_path / "unused", sim_log()))
    log_npz, est_a, est_b = tmp_path / "log.npz", tmp_path / "a.npz", tmp_path / "b.npz"
    rc, out, err = run(
        ["import", str(p), "--robot", "talos", "--map", str(mp), "--out", str(log_npz)], capsys
    )
    assert rc == 0, err
    log = read_log(log_npz, robot())
    assert log.imu_angular_velocity is not None and log.imu_frame == "base_link"
    args = ["--robot", "talos", "--no-classical"]
    assert run(["estimate", str(log_npz), *args, "--out", str(est_a)], capsys)[0] == 0
    rc, _, err = run(["estimate", str(p), "--map", str(mp), *args, "--out", str(est_b)], capsys)
    assert rc == 0, err
    a, b = read_estimate(est_a), read_estimate(est_b)
    for k in ("time", "r_int", "r_ext_force", "r_ext_moment"):
        np.testing.assert_array_equal(a[k], b[k])
    # estimate straight to MCAP, and export of the npz estimate: the same messages
    mcap_a, mcap_b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    rc, _, err = run(["estimate", str(p), "--map", str(mp), *args, "--out", str(mcap_a)], capsys)
    assert rc == 0, err
    assert run(["export", str(est_a), "--robot", "talos", "--out", str(mcap_b)], capsys)[0] == 0
    for f in (mcap_a, mcap_b):
        got = read_exported_rosbags(f)
        np.testing.assert_allclose(got["/contact_residuals/r_int"], a["r_int"], rtol=0, atol=0)
        assert got["frames"]["/contact_residuals/r_ext"] == robot().root_link
    assert not [f for f in tmp_path.iterdir() if f.name.startswith(".")]


def read_exported_rosbags(path: Path) -> dict[str, Any]:
    from rosbags.highlevel import AnyReader

    out: dict[str, Any] = {"frames": {}}
    with AnyReader([path]) as r:
        rows: dict[str, list[np.ndarray]] = {}
        for c, _, raw in r.messages():
            msg = r.deserialize(raw, c.msgtype)
            if c.msgtype == "sensor_msgs/msg/JointState":
                rows.setdefault(c.topic, []).append(np.asarray(msg.effort))
            elif c.msgtype == "geometry_msgs/msg/WrenchStamped":
                out["frames"][c.topic] = msg.header.frame_id
    out.update({k: np.array(v) for k, v in rows.items()})
    return out


def test_export_with_contact_reads_with_mcap_library(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    est = make_estimate(robot(), T=50)
    est["contact_detected"] = np.arange(50) >= 20
    est["contact_link"] = np.where(est["contact_detected"], "arm_right_1_link", "")
    pts = np.where(est["contact_detected"][:, None], 1.0, np.nan) * np.array([0.1, -0.2, 1.3])
    est["contact_point_world"] = pts
    est["contact_force_world"] = np.where(est["contact_detected"][:, None], 1.0, np.nan) * np.full(
        3, 20.0
    )
    est["metadata"] = '{"time_origin_ns": 1700000000000000000}'
    out = export_estimate(est, tmp_path / "e.mcap", robot().root_link)
    counts: dict[str, int] = {}
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        schemas = {s.name for s in summary.schemas.values()}
        assert {
            "sensor_msgs/msg/JointState",
            "geometry_msgs/msg/WrenchStamped",
            "geometry_msgs/msg/PointStamped",
            "visualization_msgs/msg/MarkerArray",
            "std_msgs/msg/Bool",
        } <= schemas
        assert all(s.encoding == "ros2msg" for s in summary.schemas.values())
        for schema, channel, message in reader.iter_messages():
            assert channel.message_encoding == "cdr"
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            msg = TS.deserialize_cdr(message.data, schema.name)  # validates the CDR payload
            assert message.log_time >= 1700000000000000000
            if channel.topic.endswith("/contact/marker"):
                mk = msg.markers[0]
                k = (message.log_time - 1700000000000000000) // 1_000_000
                assert mk.action == (0 if k >= 20 else 2)
                if k >= 20:
                    tip = mk.points[1]
                    assert (tip.x, tip.y, tip.z) == pytest.approx((0.1, -0.2, 1.3))
            if channel.topic.endswith("/contact/wrench"):
                k = (message.log_time - 1700000000000000000) // 1_000_000
                if k >= 20:
                    m_ = msg.wrench.torque
                    expect = np.cross([0.1, -0.2, 1.3], [20.0, 20.0, 20.0])
                    np.testing.assert_allclose([m_.x, m_.y, m_.z], expect)
    pre = "/contact_residuals"
    assert counts[f"{pre}/r_int"] == counts[f"{pre}/r_ext"] == counts[f"{pre}/contact/marker"] == 50
    assert counts[f"{pre}/contact/point"] == 30


# ---------------------------------------------------------------------------- bad input
def _bad_cli(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], p: Path, m: dict[str, Any], needle: str
) -> None:
    mp = mapping_file(tmp_path, m)
    for cmd, out in (("import", tmp_path / "o.npz"), ("estimate", tmp_path / "o.mcap")):
        rc, _, err = run(
            [cmd, str(p), "--robot", "talos", "--map", str(mp), "--out", str(out)], capsys
        )
        assert rc == 2, err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], err
        assert not out.exists()
    assert not [f for f in tmp_path.iterdir() if f.name.startswith(".")]


def _m() -> dict[str, Any]:
    return write_bag_mapping()


@cache
def write_bag_mapping() -> dict[str, Any]:
    import tempfile

    d = Path(tempfile.mkdtemp())
    m = write_bag(d / "b", sim_log())
    shutil.rmtree(d)
    return m


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_truncated_bag(tmp_path: Path, capsys: pytest.CaptureFixture[str], storage: str) -> None:
    p, _ = bag(tmp_path, storage=storage)
    f = next(p.glob("*.mcap" if storage == "mcap" else "*.db3"))
    data = f.read_bytes()
    f.write_bytes(data[: len(data) * 6 // 10])
    _bad_cli(tmp_path, capsys, p, _m(), "truncated or corrupt")
    if storage == "mcap":  # the bare .mcap file too (no metadata.yaml)
        _bad_cli(tmp_path, capsys, f, _m(), "truncated or corrupt")


def test_wrong_type_and_missing_topic(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p, _ = bag(tmp_path)
    m = _m()
    wrong = {**m, "topics": {**m["topics"], "imu": "/odom", "odometry": "/imu"}}
    _bad_cli(tmp_path, capsys, p, wrong, "topic /odom has type nav_msgs/msg/Odometry, expected")
    missing = {**m, "topics": {**m["topics"], "imu": "/imu/data"}}
    _bad_cli(tmp_path, capsys, p, missing, "topic /imu/data is missing")


def test_nan_in_message(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def nan(msg: Any, k: int) -> Any:
        if k == 700:
            msg.wrench.force.y = float("nan")
        return msg

    p, _ = bag(tmp_path, overrides={"/ft/right_sole_link": nan})
    _bad_cli(
        tmp_path,
        capsys,
        p,
        _m(),
        "topic /ft/right_sole_link: NaN in wrench.force at t = 0.700000 s",
    )


def test_joints_robot_lacks_or_misses(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p, _ = bag(tmp_path)
    m = {**_m(), "joints": {"extra": "error"}}
    mp = mapping_file(tmp_path, _m())
    mp.write_text(mp.read_text() + '[joints]\nextra = "error"\n')
    rc, _, err = run(
        ["import", str(p), "--robot", "talos", "--map", str(mp), "--out", "x.npz"], capsys
    )
    assert rc == 2 and "lacks at t = 0.000000 s" in err and "finger_joint" in err
    del m

    def no_head(msg: Any, k: int) -> Any:
        i = list(msg.name).index("head_2_joint")
        keep = [j for j in range(len(msg.name)) if j != i]
        msg.name = [msg.name[j] for j in keep]
        msg.position, msg.velocity, msg.effort = (
            a[keep] for a in (msg.position, msg.velocity, msg.effort)
        )
        return msg

    p, _ = bag(tmp_path, "b2", overrides={"/joint_states": no_head})
    _bad_cli(tmp_path, capsys, p, _m(), "joint(s) of robot 'talos' missing at t = 0.000000 s")
    bad_frame = {**_m(), "imu": {"frame": "no_such_link"}}
    _bad_cli(tmp_path, capsys, p, bad_frame, "imu.frame 'no_such_link' is not a frame")


def test_stamps_going_backwards(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def back(msg: Any, k: int) -> Any:
        if k == 800:
            msg.header.stamp.nanosec -= 3_000_000
        return msg

    p, _ = bag(tmp_path, overrides={"/joint_states": back})
    _bad_cli(tmp_path, capsys, p, _m(), "topic /joint_states: stamp t = 0.797000 s")
    _bad_cli(tmp_path, capsys, p, _m(), "goes backwards")


def test_mapping_errors(tmp_path: Path) -> None:
    for data, needle in (
        ({}, "joint_states is required"),
        ({"topics": {"joint_states": "/js", "bogus": 1}}, "unknown key 'bogus'"),
        ({"topics": {"joint_states": "/js"}, "time": {"stamp": "wall"}}, "time.stamp"),
        ({"topics": {"joint_states": "/js"}, "time": {"max_gap": -1}}, "max_gap"),
        ({"topics": {"joint_states": "/js"}, "ft": [{"frame": "x"}]}, "needs a topic"),
        ({"topics": {"joint_states": "/js", "imu": "/js"}}, "mapped twice"),
    ):
        with pytest.raises(ContactResidualsError, match=needle):
            parse_mapping(data)
    p = tmp_path / "m.toml"
    p.write_text("[topics\n")
    with pytest.raises(ContactResidualsError, match="invalid TOML"):
        read_mapping(p)
