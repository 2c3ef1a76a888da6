"""Base state estimator: kinematics vs Pinocchio, stance hysteresis, the simulated IMU vs
MuJoCo truth, and the estimate vs the simulator's ``truth_base_*`` keys (Talos with the IMU on
``imu_link``, G1 on ``imu_in_pelvis``; standing, squatting, pushed; a lifted and a slipping
foot), the ``--base-state`` wiring of ``estimate`` and bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import robot_named

import contact_residuals as cr
from contact_residuals.base_state import (
    BaseStateEstimator,
    StanceThresholds,
    detect_stance,
    estimate_base_state,
)
from contact_residuals.base_state.kinematics import chain_bodies, frame_kinematics
from contact_residuals.cli import main
from contact_residuals.dynamics.spatial import quaternion_to_rotation
from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.estimate import read_estimate
from contact_residuals.io.files import write_npz
from contact_residuals.io.log import log_from_dict
from contact_residuals.pipeline.estimated_base import with_base_state
from contact_residuals.pipeline.estimation import estimate_log
from contact_residuals.sim import load_scenario, simulate
from contact_residuals.sim.scenario import ImuSpec, NoiseSpec

LOGS: dict[tuple[str, float, int], dict[str, np.ndarray]] = {}


def sim_log(name: str, duration: float, seed: int = 3) -> dict[str, np.ndarray]:
    """A bundled IMU scenario, shortened, with a held-out seed (tuning used seed 0)."""
    key = (name, duration, seed)
    if key not in LOGS:
        LOGS[key] = simulate(load_scenario(name).with_(duration=duration, seed=seed))
    return LOGS[key]


def run_estimator(log: dict[str, np.ndarray], **options: object) -> dict[str, np.ndarray]:
    robot = robot_named(_robot_of(log))
    return estimate_base_state(
        robot,
        log["time"],
        log["q"],
        log["dq"],
        str(log["imu_frame"]),
        log["imu_angular_velocity"],
        log["imu_linear_acceleration"],
        list(log["ft_frames"]),
        log["ft_force"],
        initial_quaternion=log["truth_base_quaternion"][0],
        initial_position=log["truth_base_position"][0],
        **options,
    )


def _robot_of(log: dict[str, np.ndarray]) -> str:
    import json

    return str(json.loads(str(log["metadata"]))["robot"])


def errors(log: dict[str, np.ndarray], est: dict[str, np.ndarray]) -> dict[str, float]:
    """Velocity RMS (norm, m/s), tilt RMS and max (deg), angular velocity RMS (rad/s)."""
    up_e = np.array([quaternion_to_rotation(q)[2] for q in est["base_quaternion"][::10]])
    up_t = np.array([quaternion_to_rotation(q)[2] for q in log["truth_base_quaternion"][::10]])
    tilt = np.degrees(np.arccos(np.clip(np.sum(up_e * up_t, axis=1), -1.0, 1.0)))
    dv = est["base_linear_velocity"] - log["truth_base_linear_velocity"]
    dw = est["base_angular_velocity"] - log["truth_base_angular_velocity"]
    return {
        "v": float(np.sqrt(np.mean(np.sum(dv**2, axis=1)))),
        "tilt": float(np.sqrt(np.mean(tilt**2))),
        "tilt_max": float(tilt.max()),
        "w": float(np.sqrt(np.mean(np.sum(dw**2, axis=1)))),
        "p": float(np.abs(est["base_position"] - log["truth_base_position"]).max()),
    }


# ---------------------------------------------------------------------------- kinematics
@pytest.mark.parametrize("name", ["talos", "g1", "icub"])
def test_frame_kinematics_against_pinocchio(name: str) -> None:
    """Pose and base-relative velocity of the IMU and foot frames = Pinocchio's (base fixed
    at the origin), for random joint states."""
    robot = robot_named(name)
    names = [f for f in ("imu_link", "imu_in_pelvis", *robot.feet) if f in robot.frames]
    frames = [robot.frame(f) for f in names]
    fb = np.array([f.body for f in frames], dtype=np.int64)
    fR = np.array([f.body_R_frame.reshape(9) for f in frames])
    fp = np.array([f.body_p_frame for f in frames])
    chain = chain_bodies(robot, list(fb))
    work = np.zeros((robot.nbodies, 30))
    out = np.zeros((len(frames), 18))
    pm = robot.pinocchio_model
    pd = pm.createData()
    rng = np.random.default_rng(1)
    for _ in range(3):
        state = cr.RobotState(
            robot.reference_posture() + 0.3 * rng.normal(size=robot.n),
            rng.normal(size=robot.n),
            np.array([0, 0, 0, 1.0]),
            np.zeros(3),
            np.zeros(3),
            np.zeros(3),
        )
        frame_kinematics(
            robot.tree_int, robot.tree_float, chain, fb, fR, fp, state.q, state.dq, work, out
        )
        qp, vp = robot.pinocchio_configuration(state)
        pin.forwardKinematics(pm, pd, qp, vp)
        pin.updateFramePlacements(pm, pd)
        for i, f in enumerate(names):
            fid = pm.getFrameId(f)
            M = pd.oMf[fid]
            v = pin.getFrameVelocity(pm, pd, fid, pin.LOCAL_WORLD_ALIGNED)
            np.testing.assert_allclose(out[i, 0:9].reshape(3, 3), M.rotation, atol=1e-10)
            np.testing.assert_allclose(out[i, 9:12], M.translation, atol=1e-10)
            np.testing.assert_allclose(out[i, 12:15], v.angular, atol=1e-9)
            np.testing.assert_allclose(out[i, 15:18], v.linear, atol=1e-9)


# ---------------------------------------------------------------------------- stance
def test_stance_hysteresis_and_friction_cone() -> None:
    th = StanceThresholds(on=100.0, off=40.0, friction=0.5)
    fz = np.array([0, 50, 120, 80, 50, 30, 60, 90, 110, 110, 110])
    ft = np.zeros((len(fz), 1, 3))
    ft[:, 0, 2] = fz
    ft[9, 0, 0] = 60.0  # |f_t| > μ f_n: leaves stance (slipping)
    s = detect_stance(ft, th)[:, 0]
    assert s.tolist() == [0, 0, 1, 1, 1, 0, 0, 0, 1, 0, 1]
    with pytest.raises(ContactResidualsError, match="off < on"):
        StanceThresholds(on=10.0, off=20.0)
    with pytest.raises(ContactResidualsError, match="shape"):
        detect_stance(np.zeros((3, 2)), th)


# ---------------------------------------------------------------------------- simulated IMU
def test_simulated_imu_is_the_imu_frame_motion() -> None:
    """Noise-free MuJoCo gyro/accelerometer at imu_link = the frame's angular velocity and
    specific force computed from the truth base state and Pinocchio (finite differences of
    the IMU origin's world velocity)."""
    robot = robot_named("talos")
    sc = load_scenario("talos-imu-push").with_(duration=1.5, seed=0)
    sc = sc.with_(noise=NoiseSpec(), imu=ImuSpec(frame="imu_link"))
    log = simulate(sc)
    assert str(log["imu_frame"]) == "imu_link" and "base_quaternion" in log
    pm = robot.pinocchio_model
    pd = pm.createData()
    fid = pm.getFrameId("imu_link")
    ks = np.arange(1000, 1300)
    w_sim, v_world, R_imu = [], [], []
    for k in range(ks[0], ks[-1] + 2):
        st = cr.RobotState(
            log["q"][k],
            log["dq"][k],
            log["truth_base_quaternion"][k],
            log["truth_base_angular_velocity"][k],
            log["truth_base_linear_velocity"][k],
            log["truth_base_position"][k],
        )
        qp, vp = robot.pinocchio_configuration(st)
        pin.forwardKinematics(pm, pd, qp, vp)
        pin.updateFramePlacements(pm, pd)
        w_sim.append(pin.getFrameVelocity(pm, pd, fid, pin.LOCAL).angular)
        v_world.append(pin.getFrameVelocity(pm, pd, fid, pin.LOCAL_WORLD_ALIGNED).linear)
        R_imu.append(pd.oMf[fid].rotation.copy())
    w_sim_a, v_w, R = np.array(w_sim), np.array(v_world), np.array(R_imu)
    np.testing.assert_allclose(log["imu_angular_velocity"][ks], w_sim_a[:-1], atol=1e-7)
    a_world = (v_w[1:] - v_w[:-1]) / 1e-3  # semi-implicit Euler: a_k = (v_k+1 − v_k) / dt
    f_pred = np.einsum("tji,tj->ti", R[:-1], a_world + [0.0, 0.0, 9.81])
    err = np.abs(log["imu_linear_acceleration"][ks] - f_pred).max()
    assert err < 0.02, err  # O(dt) from the rotation of the IMU's lever during the step


def test_imu_noise_profile_and_no_base_state() -> None:
    log = sim_log("talos-imu-standing", 2.0)
    assert not any(k.startswith("base_") for k in log)
    import json

    meta = json.loads(str(log["metadata"]))
    assert meta["imu"]["noise"]["gyro_noise"] == 2e-3 and meta["imu"]["frame"] == "imu_link"
    sc = load_scenario("talos-imu-standing").with_(duration=2.0, seed=3, noise=NoiseSpec())
    clean = simulate(sc.with_(imu=ImuSpec(frame="imu_link", base_state=False)))
    # same motion (the IMU draws from its own random stream), noise = bias + white + walk
    e = log["imu_angular_velocity"] - clean["imu_angular_velocity"]
    bias = np.array(meta["imu"]["bias_initial"][:3])
    np.testing.assert_allclose(e.mean(axis=0), bias, atol=5e-4)
    assert 1.5e-3 < float(np.std(np.diff(e, axis=0)) / np.sqrt(2)) < 2.5e-3


# ---------------------------------------------------------------------------- estimator vs truth
@pytest.mark.parametrize(
    "scenario, duration",
    [
        ("talos-imu-standing", 6.0),
        ("talos-imu-push", 9.5),
        ("g1-imu-squat", 6.0),
        ("g1-imu-push", 6.0),
    ],
)
def test_base_state_against_truth(scenario: str, duration: float) -> None:
    """Standard IMU + standard q/dq/τ/F/T noise, no base state given, held-out seed: the
    goals of issue 12 (velocity ≤ 3 mm/s RMS, roll/pitch ≤ 0.2°)."""
    log = sim_log(scenario, duration)
    est = run_estimator(log)
    e = errors(log, est)
    assert e["v"] < 3e-3, e
    assert e["tilt"] < 0.2, e
    assert e["w"] < 3e-3, e
    assert e["p"] < 0.01, e
    assert est["stance"].all(axis=1).mean() > 0.95


def test_level_ground_makes_tilt_observable() -> None:
    """Without the level-sole measurement the accelerometer bias is an unobservable tilt
    (here ≈ its size over g), with it the tilt is within the goal."""
    log = sim_log("talos-imu-standing", 6.0)
    e_on = errors(log, run_estimator(log))
    e_off = errors(log, run_estimator(log, level_ground=False))
    assert e_on["tilt"] < 0.1 < e_off["tilt"]


def _with_foot_events(log: dict[str, np.ndarray], kind: str) -> dict[str, np.ndarray]:
    """The left foot lifted (its F/T reads nothing while its encoders swing the leg) or
    slipping (F/T loaded while the leg's encoders move the foot 3 cm), 2 s → 3.5 s."""
    out = dict(log)
    robot = robot_named(_robot_of(log))
    t = log["time"]
    sel = (t >= 2.0) & (t < 3.5)
    ph = np.where(sel, np.sin(np.pi * (t - 2.0) / 1.5), 0.0)
    q = log["q"].copy()
    hip, knee = (robot.joint_index(n) for n in ("leg_left_3_joint", "leg_left_4_joint"))
    if kind == "lifted":
        q[:, hip] -= 0.4 * ph
        q[:, knee] += 0.8 * ph
        ft = log["ft_force"].copy()
        ft[sel, 0] = np.random.default_rng(0).normal(0.0, 0.5, (int(sel.sum()), 3))
        out["ft_force"] = ft
    else:
        q[:, hip] += 0.05 * ph  # ≈ 3 cm at the sole
    out["q"] = q
    out["dq"] = log["dq"] + np.gradient(q - log["q"], t, axis=0)
    return out


@pytest.mark.parametrize("kind", ["lifted", "slipping"])
def test_lifted_or_slipping_foot_does_not_corrupt(kind: str) -> None:
    log = sim_log("talos-imu-standing", 6.0)
    ref = errors(log, run_estimator(log))
    est = run_estimator(_with_foot_events(log, kind))
    e = errors(log, est)
    assert e["v"] < 3e-3 and e["tilt"] < 0.2 and e["p"] < 0.01, (e, ref)
    t = log["time"]
    # the left foot was not fused while lifted or slipping fast (only re-anchored between
    # detections), the right one throughout
    mid = (t > 2.5) & (t < 3.0) if kind == "lifted" else (t > 2.05) & (t < 2.35)
    assert est["stance"][mid, 0].mean() < (0.01 if kind == "lifted" else 0.5)
    assert est["stance"][mid, 1].all()


# ---------------------------------------------------------------------------- wiring, errors
def test_estimate_log_auto_given_imu(tmp_path: Path) -> None:
    robot = robot_named("talos")
    raw = sim_log("talos-imu-standing", 2.0)
    log = log_from_dict(raw, robot)
    assert not log.base_given and log.imu_frame == "imu_link"
    with pytest.raises(ContactResidualsError, match="no base state"):
        log.state(0)
    with pytest.raises(ContactResidualsError, match="no base state"):
        with_base_state(robot, log, "given")
    est = estimate_log(robot, log, classical=False)
    for key, width in (("base_quaternion", 4), ("base_position", 3), ("base_linear_velocity", 3)):
        assert est[key].shape == (len(log), width)
    path = tmp_path / "log.npz"
    write_npz(path, raw)
    out = tmp_path / "est.npz"
    assert (
        main(["estimate", str(path), "--robot", "talos", "--out", str(out), "--no-classical"]) == 0
    )
    e = read_estimate(out, robot)
    np.testing.assert_allclose(e["base_angular_velocity"], est["base_angular_velocity"])
    np.testing.assert_allclose(e["r_ext_force"], est["r_ext_force"])
    # a log with a base state: auto uses it (no base keys written), imu estimates it
    given = dict(raw, **{k[6:]: v for k, v in raw.items() if k.startswith("truth_base_")})
    glog = log_from_dict(given, robot)
    assert "base_quaternion" not in estimate_log(robot, glog, classical=False)
    assert "base_quaternion" in estimate_log(robot, glog, classical=False, base_state="imu")
    # no IMU and no base state
    bad = {k: v for k, v in raw.items() if not k.startswith("imu_")}
    with pytest.raises(ContactResidualsError, match="missing key 'base_quaternion'"):
        log_from_dict(bad, robot)
    partial = {k: v for k, v in raw.items() if k != "imu_linear_acceleration"}
    with pytest.raises(ContactResidualsError, match="imu_linear_acceleration"):
        log_from_dict(partial, robot)
    unknown = dict(raw, imu_frame=np.array("no_such_link"))
    with pytest.raises(ContactResidualsError, match="no_such_link"):
        log_from_dict(unknown, robot)


def test_bad_input() -> None:
    robot = robot_named("g1")
    est = BaseStateEstimator(robot, "imu_in_pelvis")
    q, dq = robot.reference_posture(), np.zeros(robot.n)
    ft = np.tile([0.0, 0.0, 150.0], (2, 1))
    out = est.update(q, dq, np.zeros(3), np.array([0, 0, 9.81]), ft, t=0.0)
    assert np.isclose(np.linalg.norm(out.base_quaternion), 1.0)
    with pytest.raises(ContactResidualsError, match="NaN"):
        est.update(q, dq, np.array([np.nan, 0, 0]), np.zeros(3), ft, t=0.001)
    with pytest.raises(ContactResidualsError, match="wrong size"):
        est.update(q[:-1], dq, np.zeros(3), np.zeros(3), ft, t=0.001)
    with pytest.raises(ContactResidualsError, match="increase"):
        est.update(q, dq, np.zeros(3), np.zeros(3), ft, t=0.0)
    with pytest.raises(ContactResidualsError, match="numeric"):
        est.update(q, dq, "x", np.zeros(3), ft, t=0.002)  # type: ignore[arg-type]
    with pytest.raises(ContactResidualsError, match="unknown frame"):
        BaseStateEstimator(robot, "no_frame")
    with pytest.raises(ContactResidualsError, match="shape"):
        est.run(np.arange(3.0), q[None], dq[None], np.zeros((3, 3)), np.zeros((3, 3)), ft[None])


def test_detection_waits_for_the_estimated_base_to_settle(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """With an estimated base state the estimator's accelerometer-bias convergence moves r_ext
    by several N / N·m over its first ≈ 0.5 s: without the thresholds that follow the
    estimator's covariance (``base_state_transient``) and the motion term (``LAG_MARGIN``)
    the standing robot is flagged in contact
    (from the first samples, and again at the settle floor's end); with them and the settle
    floor (the default) nothing is flagged, and a push present from the first sample is still
    reported as starting in contact."""
    import dataclasses

    from contact_residuals.pipeline import estimated_base

    robot = robot_named("talos")
    standing = load_scenario("talos-imu-standing").with_(duration=0.8, seed=1)
    log = log_from_dict(simulate(standing, robot=robot), robot)
    opts = dict(localize=True, noise="standard", classical=False)
    with monkeypatch.context() as mp:
        mp.setattr(estimated_base, "base_state_transient", lambda r, c, s: np.zeros((1, r.n + 6)))
        mp.setattr(estimated_base, "LAG_MARGIN", 0.0)  # the motion term would also hide it
        for settle in (0.0, None):
            with pytest.warns(UserWarning, match="starts in contact"):
                raw = estimate_log(robot, log, settle_s=settle, **opts)  # type: ignore[arg-type]
            assert raw["contact_detected"].any()  # the transient the thresholds are for
    est = estimate_log(robot, log, **opts)  # type: ignore[arg-type]
    assert not est["contact_detected"].any() and not bool(est["starts_in_contact"])
    from contact_residuals.pipeline.estimated_base import BASE_STATE_SETTLE_S

    assert f'"detection_settle_s": {BASE_STATE_SETTLE_S}' in str(est["metadata"][()])

    push = load_scenario("talos-imu-push")
    f0 = push.forces[0]
    first = dataclasses.replace(f0, profile=dataclasses.replace(f0.profile, start=0.0))
    pushed = push.with_(duration=0.8, seed=1, forces=(first,))
    log_p = log_from_dict(simulate(pushed, robot=robot), robot)
    with pytest.warns(UserWarning, match="starts in contact"):
        est_p = estimate_log(robot, log_p, **opts)  # type: ignore[arg-type]
    assert bool(est_p["starts_in_contact"]) and est_p["contact_detected"][-1]


def test_a_log_that_starts_with_no_foot_loaded_is_anchored_at_the_first_stance() -> None:
    """Position is unobservable: the filter anchors it at the first stance. A log whose first
    samples carry no foot load (a robot lowered onto the floor, a recording starting in the
    air) used to leave the base at z ≈ 0 for the whole log; it is now re-anchored at the first
    stance sample, so it matches the MuJoCo truth as a log with loaded feet does."""
    robot = robot_named("talos")
    raw = simulate(load_scenario("talos-imu-standing").with_(duration=0.6, seed=4), robot=robot)
    ftf, ftm = raw["ft_force"].copy(), raw["ft_moment"].copy()
    ftf[:200], ftm[:200] = 0.0, 0.0
    args = (robot, raw["time"], raw["q"], raw["dq"], str(raw["imu_frame"]))
    imu = (raw["imu_angular_velocity"], raw["imu_linear_acceleration"], list(raw["ft_frames"]))
    est = cr.estimate_base_state(*args, *imu, ftf, ft_moment=ftm)
    assert not est["stance"][0].any() and est["stance"][250:].all()
    err = est["base_position"][250:] - raw["truth_base_position"][250:]
    assert np.all(np.abs(err[:, 2]) < 0.01), np.abs(err[:, 2]).max()
    # no foot loaded anywhere: said, not silently anchored
    with pytest.warns(UserWarning, match="no foot is loaded"):
        cr.estimate_base_state(*args, *imu, np.zeros_like(ftf), ft_moment=ftm)


def test_100_hz_with_27_ms_gaps_stays_finite_and_accurate() -> None:
    """A real robot's logger (the iCub recordings of ``benchmarks/bench_icub.py``): ≈ 100 Hz
    with gaps up to 27 ms. The pushed Talos' log resampled so, at the default settings (8 Hz
    output tracker, 3× while a foot rolls: its old α-β form diverged once 2ω dt > 2): every
    output finite, the goals of issue 12 loosened for the 10 × coarser IMU sampling, the
    feet fused."""
    log = sim_log("talos-imu-push", 9.5)
    t = log["time"]
    rng = np.random.default_rng(5)
    steps = np.where(rng.random(len(t) // 10) < 0.1, 27, 10)  # ms; 1 in 10 steps a gap
    idx = np.cumsum(np.r_[0, steps])
    idx = idx[idx < len(t)]
    sub = {k: (v[idx] if isinstance(v, np.ndarray) and v.shape[:1] == t.shape else v)
           for k, v in log.items()}  # fmt: skip
    assert np.diff(sub["time"]).max() > 0.026
    est = run_estimator(sub)
    for key in ("base_quaternion", "base_angular_velocity", "base_linear_velocity",
                "base_position"):  # fmt: skip
        assert np.all(np.isfinite(est[key])), key
    e = errors(sub, est)
    assert e["v"] < 6e-3 and e["tilt"] < 0.2 and e["p"] < 0.01, e
    assert est["stance"].all(axis=1).mean() > 0.95


def test_base_state_command_on_a_log_without_torques(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    """``contact-residuals base-state``: a log with no ``tau_motor`` and no base state (a
    robot that logs no torques) gets its base state alone, the same as
    :func:`estimate_base_state`; ``estimate`` still needs the torques; bad input is one line."""
    raw = sim_log("talos-imu-standing", 2.0)
    raw = {k: v for k, v in raw.items() if k != "tau_motor"}
    path = tmp_path / "log.npz"
    write_npz(path, raw)
    out = tmp_path / "base.npz"
    q0 = raw["truth_base_quaternion"][0]
    R0 = quaternion_to_rotation(q0)
    yaw = float(np.arctan2(R0[1, 0], R0[0, 0]))
    p0 = [str(x) for x in raw["truth_base_position"][0]]
    args = ["base-state", str(path), "--robot", "talos", "--out", str(out)]
    assert main([*args, "--initial-yaw", repr(yaw), "--initial-position", *p0]) == 0
    robot = robot_named("talos")
    ref = estimate_base_state(
        robot, raw["time"], raw["q"], raw["dq"], str(raw["imu_frame"]),
        raw["imu_angular_velocity"], raw["imu_linear_acceleration"], list(raw["ft_frames"]),
        raw["ft_force"], initial_quaternion=[0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)],
        initial_position=raw["truth_base_position"][0], ft_moment=raw["ft_moment"],
    )  # fmt: skip
    with np.load(out) as z:
        for key in ("base_quaternion", "base_angular_velocity", "base_linear_velocity",
                    "base_position", "stance"):  # fmt: skip
            np.testing.assert_allclose(z[key], ref[key], atol=1e-12, err_msg=key)
        assert list(z["ft_frames"]) == list(raw["ft_frames"])
        np.testing.assert_array_equal(z["time"], raw["time"])
    capsys.readouterr()
    assert main(["estimate", str(path), "--robot", "talos", "--out", str(tmp_path / "e.npz")]) == 2
    assert "tau_motor" in capsys.readouterr().err
    no_imu = {k: v for k, v in raw.items() if not k.startswith("imu_")}
    no_imu["base_quaternion"] = raw["truth_base_quaternion"]
    no_imu["base_angular_velocity"] = raw["truth_base_angular_velocity"]
    no_imu["base_linear_velocity"] = raw["truth_base_linear_velocity"]
    write_npz(path, no_imu)
    assert main([*args[:-1], str(tmp_path / "b2.npz")]) == 2
    err = capsys.readouterr().err
    assert "no IMU" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "b2.npz").exists()
    assert main([*args, "--initial-yaw", "nan"]) == 2


def test_a_lift_off_ends_a_slip_hold() -> None:
    """A foot that slips (3 cm in 0.3 s: slip detections, each holding it out for 0.1 s) and
    is lifted while it slips, for 0.25 s, is a new contact at its next touch-down: fused from
    the sample after it is anchored (a hold that froze in the air used to skip its first
    0.1 s)."""
    log = sim_log("talos-imu-standing", 4.0)
    robot = robot_named(_robot_of(log))
    t = log["time"]
    hip = robot.joint_index("leg_left_3_joint")
    q = log["q"].copy()
    q[:, hip] += 0.05 * np.clip((t - 2.0) / 0.3, 0.0, 1.0)  # slips, then stays where it is
    ft = log["ft_force"].copy()
    air = (t >= 2.25) & (t < 2.5)  # lifted while it slips
    ft[air, 0] = 0.0
    est = run_estimator({**log, "q": q, "dq": log["dq"] + np.gradient(q - log["q"], t, axis=0),
                         "ft_force": ft})  # fmt: skip
    assert not est["stance"][(t > 2.05) & (t < 2.25), 0].all()  # the slip was seen
    assert not est["stance"][air, 0].any()
    after = (t >= 2.5 + 2.5e-3) & (t < 2.7)
    assert est["stance"][after, 0].all()


def test_100_hz_single_support_is_fused() -> None:
    """At 100 Hz a lone stance foot's innovation moves with the base's prediction error
    between samples by more than the 1.5 mm slip threshold: the drift limit takes the
    innovation's own covariance, so the foot stays fused (one foot's F/T read, the pushed
    Talos resampled to 100 Hz)."""
    log = sim_log("talos-imu-push", 9.5)
    idx = np.arange(0, len(log["time"]), 10)
    sub = {k: (v[idx] if isinstance(v, np.ndarray) and v.shape[:1] == log["time"].shape else v)
           for k, v in log.items()}  # fmt: skip
    sub["ft_force"] = sub["ft_force"].copy()
    sub["ft_force"][:, 0] = 0.0  # the left sole reads nothing: the right one alone
    est = run_estimator(sub)
    assert est["stance"][:, 1].mean() > 0.99
    e = errors(sub, est)
    assert e["v"] < 8e-3 and e["tilt"] < 0.3, e
