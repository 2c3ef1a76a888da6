"""Robots without foot F/T in MuJoCo (issue 22): quadrupeds standing on point feet, base
motions (sway, squat, crawl), the truth foot wrenches against Newton-Euler, no ``ft_*`` keys."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported (headless rendering)
from functools import cache
from pathlib import Path

import mujoco
import numpy as np
import pytest

from contact_residuals import ContactResidualsError, load_robot
from contact_residuals.io.log import read_log
from contact_residuals.sim import Simulator, build_mujoco_model, load_scenario, parse_scenario
from contact_residuals.sim.base_motion import BaseMotionSpec
from contact_residuals.sim.mjmodel import point_foot_radius

QUADRUPEDS = ["go2", "anymal-c", "solo12", "b1-z1"]
G = 9.81


@cache
def robot(name: str):
    return load_robot(name)


def weight(name: str) -> float:
    """m g from the robot model's link masses (not from MuJoCo)."""
    return float(robot(name).mass.sum()) * G


def run(data: dict, name: str) -> tuple[Simulator, dict[str, np.ndarray]]:
    sim = Simulator(parse_scenario(data), robot=robot(name))
    return sim, sim.run()


def tilt_deg(quat_xyzw: np.ndarray) -> np.ndarray:
    """Angle (deg) between the base z axis and the vertical."""
    x, y = quat_xyzw[:, 0], quat_xyzw[:, 1]
    return np.degrees(np.arccos(np.clip(1 - 2 * (x * x + y * y), -1, 1)))


# ---------------------------------------------------------------------------- robots
@pytest.mark.parametrize("name", QUADRUPEDS)
def test_bundled_quadruped(name: str) -> None:
    rb = robot(name)
    assert len(rb.feet) == 4 and rb.foot_kind == "point" and not rb.foot_ft
    assert np.any(rb.reference_posture() != 0)  # an SRDF standing posture
    for f in rb.feet:
        assert 0.01 < point_foot_radius(rb, f) < 0.05
    # the foot frames are the feet: the lowest frames of the robot at the standing posture
    mj = build_mujoco_model(rb)
    d = mujoco.MjData(mj.model)
    d.qpos[3] = 1.0
    d.qpos[mj.qpos_adr] = rb.reference_posture()
    mujoco.mj_kinematics(mj.model, d)
    z_feet = d.xpos[list(mj.foot_bodies), 2]
    assert np.ptp(z_feet) < 0.01
    assert z_feet.max() <= d.xpos[1:, 2].min() + 1e-9


@pytest.mark.parametrize("name", QUADRUPEDS)
def test_quadruped_stands(name: str) -> None:
    """1 s standing: no fall (height within 5 mm, tilt < 0.5 deg), weight on the 4 feet."""
    sim, log = run({"robot": name, "duration": 1.0}, name)
    p = log["truth_base_position"]
    assert np.abs(p[:, 2] - p[0, 2]).max() < 5e-3
    assert tilt_deg(log["truth_base_quaternion"]).max() < 0.5
    F = log["truth_foot_forces_world"]
    assert F.shape == (len(log["time"]), 4, 3)
    np.testing.assert_allclose(
        F[-200:].sum(axis=1).mean(axis=0), [0, 0, weight(name)], atol=5e-3 * weight(name)
    )
    assert np.all(F[:, :, 2] > 0.1 * weight(name))  # every foot carries ≥ 10 %
    assert not any(k.startswith("ft_") for k in log)  # no foot F/T sensors
    assert np.all(log["truth_foot_moments_world"] == 0.0)  # point feet
    assert list(log["truth_foot_frames"]) == list(robot(name).feet)


def test_push_and_feet_carry_the_weight() -> None:
    """Σ truth foot forces + push = m g (robot mass from the model), averaged over a quiet
    window of a constant 15 % push; the push moves the load to the feet it pushes towards."""
    name = "go2"
    W = weight(name)
    push = [0.0, 0.15 * W, -0.05 * W]
    data = {
        "robot": name,
        "duration": 1.1,
        "forces": [{"link": "base", "profile": "constant", "value": push, "start": 0.2}],
    }
    _, log = run(data, name)
    F = log["truth_foot_forces_world"]
    P = log["truth_contact_forces_world"][:, 0]
    quiet = slice(700, 1100)
    total = (F.sum(axis=1) + P)[quiet].mean(axis=0)
    np.testing.assert_allclose(total, [0.0, 0.0, W], atol=0.01 * W)
    # pushed to +y above the feet: the left feet (y > 0) carry more than the right ones
    left = F[quiet][:, [0, 2], 2].sum(axis=1).mean()
    right = F[quiet][:, [1, 3], 2].sum(axis=1).mean()
    assert left > right + 0.05 * W


# ---------------------------------------------------------------------------- Newton-Euler
def newton_euler_residual(log: dict[str, np.ndarray], name: str, angular: bool) -> np.ndarray:
    """(T-1, 3 or 6) base rows of the equations of motion at each sample, rebuilt from the
    noise-free log with MuJoCo alone: ``M q̈ + c + g − Σ J_footᵀ w_foot − Σ J_pushᵀ f_push``
    (q̈ from the next sample's velocity; MuJoCo's Euler step is v_{k+1} = v_k + dt q̈_k).
    Zero when the truth foot wrenches are the ground's whole action on the robot."""
    rb = robot(name)
    mj = build_mujoco_model(rb)
    m, d = mj.model, mujoco.MjData(mj.model)
    dt = float(log["time"][1] - log["time"][0])
    T = len(log["time"])
    qpos = np.zeros((T, m.nq))
    qvel = np.zeros((T, m.nv))
    for k in range(T):
        x, y, z, w = log["truth_base_quaternion"][k]
        qpos[k, 0:3] = log["truth_base_position"][k]
        qpos[k, 3:7] = [w, x, y, z]
        qpos[k, mj.qpos_adr] = log["q"][k]
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, qpos[k, 3:7])
        qvel[k, 0:3] = R.reshape(3, 3) @ log["truth_base_linear_velocity"][k]
        qvel[k, 3:6] = log["truth_base_angular_velocity"][k]
        qvel[k, mj.dof_adr] = log["dq"][k]
    links = [str(s) for s in log["truth_contact_links"]]
    pts = log["truth_contact_points_local"]
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    rows = 6 if angular else 3
    out = np.zeros((T - 1, rows))
    for k in range(T - 1):
        d.qpos[:] = qpos[k]
        d.qvel[:] = qvel[k]
        d.qacc[:] = (qvel[k + 1] - qvel[k]) / dt
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        tau = np.zeros(m.nv)
        mujoco.mj_rne(m, d, 1, tau)  # M q̈ + c + g
        for i, b in enumerate(mj.foot_bodies):
            mujoco.mj_jac(m, d, jp, jr, d.xpos[b], b)
            tau -= jp.T @ log["truth_foot_forces_world"][k, i]
            tau -= jr.T @ log["truth_foot_moments_world"][k, i]
        for j, link in enumerate(links):
            b = mj.body_id(link)
            p = d.xpos[b] + d.xmat[b].reshape(3, 3) @ pts[j]
            mujoco.mj_jac(m, d, jp, None, p, b)
            tau -= jp.T @ log["truth_contact_forces_world"][k, j]
        out[k] = tau[:rows]
    return out


def test_truth_foot_forces_newton_euler_quadruped_crawl() -> None:
    """Crawling Solo12 pushed on the trunk: the whole robot's linear momentum balance
    (m × CoM acceleration = Σ external forces + m g) closes with the truth foot forces
    sample by sample, also at lift-off and touch-down."""
    name = "solo12"
    W = weight(name)
    data = {
        "robot": name,
        "duration": 1.4,  # one foot lifted at 0.8 s and put down at 1.2 s
        "base_motion": {"kind": "crawl", "start": 0.2, "shift_time": 0.6, "swing_time": 0.4},
        "forces": [
            {
                "link": "base_link",
                "profile": "poly",
                "peak": [0.1 * W, 0.05 * W, 0.0],
                "t0": 0.4,
                "t1": 0.9,
                "t2": 1.3,
            }  # fmt: skip
        ],
    }
    _, log = run(data, name)
    res = newton_euler_residual(log, name, angular=False)
    assert np.abs(res).max() < 1e-5 * W  # the contact solver's tolerance
    # the check can fail: without one foot's force it is off by that force
    F = log["truth_foot_forces_world"]
    assert np.abs(F[:-1, 0]).max() > 0.1 * W
    assert (F[:, :, 2] == 0).any(axis=1).sum() > 300  # a foot was in the air


def test_truth_foot_wrenches_newton_euler_g1_no_ft() -> None:
    """G1 shifting its weight, no F/T keys: the base's six rows (forces and moments about the
    sole frames) close with the truth sole wrenches."""
    sc = load_scenario("g1-noft-shift").with_(duration=1.6)
    sc = sc.with_(base_motion=BaseMotionSpec("sway", start=0.1, ramp=0.3, frequency=0.8))
    sc = sc.with_(noise=type(sc.noise)(), imu=type(sc.imu)())
    sim = Simulator(sc, robot=robot("g1"))
    log = sim.run()
    assert not any(k.startswith("ft_") for k in log)
    W = weight("g1")
    res = newton_euler_residual(log, "g1", angular=True)
    assert np.abs(res[:, 3:]).max() < 1e-5 * W  # forces (the contact solver's tolerance)
    assert np.abs(res[:, :3]).max() < 1e-5 * W  # moments (N m)
    M = log["truth_foot_moments_world"]
    assert np.abs(M).max() > 1.0  # soles carry moments


# ---------------------------------------------------------------------------- motions
def test_crawl_lifts_each_foot_in_turn() -> None:
    """Go2's static crawl: every foot is lifted once per cycle (its truth force 0 while it is
    in the air, its frame above its place); the three others carry the weight then."""
    name = "go2"
    W = weight(name)
    Ts, Tw, t0 = 0.6, 0.4, 0.3
    data = {
        "robot": name,
        "duration": t0 + 4 * (Ts + Tw),
        "base_motion": {"kind": "crawl", "start": t0, "shift_time": Ts, "swing_time": Tw},
    }
    sim = Simulator(parse_scenario(data), robot=robot(name))
    feet = list(sim.mj.foot_bodies)
    places = sim.data.xpos[feet].copy()
    log = sim.run()
    t = log["time"]
    F = log["truth_foot_forces_world"]
    z_base = log["truth_base_position"][:, 2]
    assert np.abs(z_base - z_base[0]).max() < 0.01
    assert tilt_deg(log["truth_base_quaternion"]).max() < 2.0
    lifted = []
    for c in range(4):
        mid = np.abs(t - (t0 + c * (Ts + Tw) + Ts + Tw / 2)) < 0.1  # middle of a swing
        air = np.all(F[mid, :, 2] == 0.0, axis=0)
        assert air.sum() == 1, (c, F[mid, :, 2].min(axis=0))
        i = int(np.argmax(air))
        lifted.append(i)
        others = [j for j in range(4) if j != i]
        np.testing.assert_allclose(F[mid][:, others, 2].sum(axis=1).mean(), W, rtol=0.03)
        assert np.all(F[mid][:, others, 2] > 0.1 * W)
    assert sorted(lifted) == [0, 1, 2, 3]  # each foot once
    # the feet are put back down where they were (to the few mm their spheres roll while the
    # legs turn under the moving base)
    np.testing.assert_allclose(sim.data.xpos[feet], places, atol=0.01)


@pytest.mark.parametrize("kind", ["sway", "squat"])
def test_sway_and_squat_move_the_base(kind: str) -> None:
    name = "anymal-c"
    data = {
        "robot": name,
        "duration": 2.2,
        "base_motion": {"kind": kind, "start": 0.2, "ramp": 0.6, "frequency": 0.4},
    }
    _, log = run(data, name)
    p = log["truth_base_position"]
    span = np.ptp(p, axis=0)
    if kind == "sway":
        assert span[1] > 0.03 and span[0] > 0.02 and span[2] < 0.01
    else:
        assert span[2] > 0.04 and span[:2].max() < 0.01
    assert tilt_deg(log["truth_base_quaternion"]).max() < 1.0
    F = log["truth_foot_forces_world"]
    assert np.all(F[:, :, 2] > 0.0)  # all four feet stay down


def test_base_motion_errors() -> None:
    base = {"robot": "go2", "duration": 1.0}
    for bm, needle in [
        ({"kind": "walk"}, "base_motion.kind"),
        ({"kind": "sway", "amplitude": 0.1}, "base_motion.amplitude"),
        ({"kind": "crawl", "speed": 1.0}, "unknown key 'speed'"),
        ({"kind": "squat", "start": 2.0}, "base_motion.start"),
    ]:
        with pytest.raises(ContactResidualsError, match=needle):
            parse_scenario({**base, "base_motion": bm})
    with pytest.raises(ContactResidualsError, match="crawl needs four or more point feet"):
        Simulator(
            parse_scenario(
                {"robot": "g1", "duration": 0.01, "base_motion": {"kind": "crawl", "start": 0.0}}
            )
        ).run()
    with pytest.raises(ContactResidualsError, match="sim.foot_ft"):
        parse_scenario({**base, "sim": {"foot_ft": 1}})


def test_foot_ft_switch() -> None:
    """Humanoid soles keep their F/T keys unless ``[sim] foot_ft = false``; a quadruped can
    be given simulated foot sensors."""
    g1 = {"robot": "g1", "duration": 0.02}
    _, log = run(g1, "g1")
    assert "ft_force" in log and log["ft_force"].shape[1] == 2
    _, log = run({**g1, "sim": {"foot_ft": False}}, "g1")
    assert not any(k.startswith("ft_") for k in log)
    assert log["truth_foot_forces_world"].shape == (20, 2, 3)
    _, log = run({"robot": "go2", "duration": 0.02, "sim": {"foot_ft": True}}, "go2")
    assert log["ft_force"].shape == (20, 4, 3)
    # the sensor-frame force is the truth world force, rotated
    np.testing.assert_allclose(
        np.linalg.norm(log["ft_force"], axis=2),
        np.linalg.norm(log["truth_foot_forces_world"], axis=2),
        rtol=1e-9,
    )


# ---------------------------------------------------------------------------- CLI
def test_simulate_cli_quadruped(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from contact_residuals.cli import main

    out = tmp_path / "crawl.npz"
    rc = main(["simulate", "go2-crawl", "--out", str(out), "--duration", "0.3"])
    assert rc == 0 and "300 samples" in capsys.readouterr().out
    with np.load(out) as f:
        keys = set(f.files)
    assert not any(k.startswith("ft_") for k in keys)
    assert {"truth_foot_frames", "truth_foot_forces_world", "truth_foot_moments_world"} <= keys
    log = read_log(out, robot("go2"))
    assert log.k == 0 and log.ft_force.shape == (300, 0, 3)
    assert log.truth["truth_foot_forces_world"].shape == (300, 4, 3)


def test_issue22_scenarios() -> None:
    """The bundled scenarios of robots without F/T: every quadruped stands, sways, squats and
    crawls, pushed by 3-20 % of its weight on links of the robot; the G1 ones drop the F/T."""
    from contact_residuals.sim import list_scenarios

    names = set(list_scenarios())
    for rb in QUADRUPEDS:
        for kind, motion in (("stand-push", None), ("sway", "sway"), ("squat", "squat"),
                             ("crawl", "crawl")):  # fmt: skip
            sc = load_scenario(f"{rb}-{kind}", check_robot=False)
            assert sc.robot == rb and sc.noise.q > 0  # the standard noise
            assert (sc.base_motion.kind if sc.base_motion else None) == motion
            assert len(sc.forces) >= 3
            for f in sc.forces:
                assert f.link in robot(rb).link_names
                peak = max(np.linalg.norm(f.profile(t)) for t in np.arange(0, sc.duration, 0.01))
                assert 0.03 * weight(rb) < peak <= 0.2 * weight(rb), (rb, kind, f.link)
    for kind in ("standing", "squat", "shift"):
        assert f"g1-noft-{kind}" in names
        sc = load_scenario(f"g1-noft-{kind}", check_robot=False)
        assert sc.sim.foot_ft is False and sc.forces


def test_base_state_without_ft_from_the_legs_torques(tmp_path: Path) -> None:
    """Go2 swaying, no F/T and no base keys: the base state from the IMU, the encoders and the
    feet's loads from their legs' joint torques (against MuJoCo's base), then the ground
    reactions from the residuals on that base state (against MuJoCo's contacts); the
    ``base-state`` command takes the same path."""
    import warnings

    from contact_residuals.cli import main
    from contact_residuals.io.log import BASE_KEYS, log_from_dict, write_log
    from contact_residuals.pipeline.estimation import estimate_log

    rb = robot("go2")
    raw = Simulator(load_scenario("go2-sway").with_(duration=3.0, seed=11), robot=rb).run()
    data = {k: v for k, v in raw.items() if k not in (*BASE_KEYS, "base_position")}
    assert not any(k.startswith("ft_") for k in data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        est = estimate_log(rb, log_from_dict(data, rb), noise="standard", base_state="imu")
    k0 = 500  # the estimator's first 0.5 s: converging from rest
    dv = est["base_linear_velocity"][k0:] - raw["truth_base_linear_velocity"][k0:]
    v_rms = float(np.sqrt(np.mean(np.sum(dv**2, axis=1))))
    assert v_rms < 0.02, v_rms

    def z_axis(q: np.ndarray) -> np.ndarray:  # the base's z axis in the world (x, y, z, w)
        x, y, z, w = q.T
        return np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], 1)

    cos = np.sum(z_axis(est["base_quaternion"][k0:]) * z_axis(raw["truth_base_quaternion"][k0:]), 1)
    tilt = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    # no sole lies flat on a point foot: the accelerometer's bias tilts the estimate (≈ 0.5°
    # with the standard IMU profile); the plane of three stance feet would level it
    assert tilt.max() < 1.0, tilt.max()
    F_true = raw["truth_foot_forces_world"][k0:]
    on = F_true[:, :, 2] > 0
    err = (est["foot_forces_world"][k0:] - F_true)[on]
    assert np.sqrt(np.mean(err**2, axis=0)).max() < 0.03 * weight("go2")
    assert est["foot_stance"][k0:][on].mean() > 0.99
    log = tmp_path / "go2.npz"
    write_log(log, data)
    out = tmp_path / "base.npz"
    assert main(["base-state", str(log), "--robot", "go2", "--out", str(out)]) == 0
    b = np.load(out)
    assert list(b["ft_frames"]) == list(rb.feet) and b["stance"][k0:].mean() > 0.99
    assert '"feet_loads": "joint_torques"' in str(b["metadata"][()])
