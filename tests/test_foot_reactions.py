"""Feet without F/T: ground reactions, stance, the unknown contact beside them (issue 22).

A G1 log from the simulator with its ``ft_*`` keys removed is a robot without foot F/T; its
``ft_force`` / ``ft_moment`` (the sole wrenches, in the sole frames, from MuJoCo) are the
independent truth of the foot estimates.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import contact_residuals as cr
from contact_residuals.contacts.foot_localization import localize_with_feet
from contact_residuals.contacts.foot_reactions import FootReactionSolver, StanceSettings
from contact_residuals.contacts.known_contacts import known_contacts
from contact_residuals.contacts.localizer import contact_localizer
from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.log import log_from_dict
from contact_residuals.pipeline.estimation import estimate_log
from contact_residuals.sim.scenario import parse_scenario
from contact_residuals.sim.simulator import simulate

FT_KEYS = ("ft_frames", "ft_force", "ft_moment")
PUSH = (1.2, 1.7)  # torso push, s
ARM = (2.1, 2.6)  # forearm push, s


def _squat(joint: str, amplitude: float) -> dict[str, Any]:
    return {"joint": joint, "amplitude": amplitude, "frequency": 0.5, "start": 0.3}


@pytest.fixture(scope="module")
def g1() -> cr.RobotModel:
    return cr.load_robot("g1")


def _surface_point(g1: cr.RobotModel, link: str, normal: Any, near: Any) -> list[float]:
    """A point of the link's collision surface facing ``normal``, nearest to ``near`` (link
    frame): a contact the geometry can place (a point inside the mesh could not be)."""
    cloud = contact_localizer(g1).surface_cloud
    fr = g1.frame(link)
    sl = slice(int(cloud.start[fr.body]), int(cloud.start[fr.body + 1]))
    P = (cloud.points[sl] - fr.body_p_frame) @ fr.body_R_frame
    N = cloud.normals[sl] @ fr.body_R_frame
    ok = N @ np.asarray(normal, dtype=float) > 0.9
    i = int(np.argmin(np.linalg.norm(P[ok] - np.asarray(near), axis=1)))
    return [float(v) for v in P[ok][i]]


@pytest.fixture(scope="module")
def raw(g1: cr.RobotModel) -> dict[str, Any]:
    """G1 squatting, a torso push and a forearm push, noise-free, 3 s."""
    motions = []
    for side in ("left", "right"):
        motions += [
            _squat(f"{side}_hip_pitch_joint", -0.12),
            _squat(f"{side}_knee_joint", 0.24),
            _squat(f"{side}_ankle_pitch_joint", -0.12),
        ]
    chest = _surface_point(g1, "torso_link", (1, 0, 0), (0.1, 0.0, 0.2))
    forearm = _surface_point(g1, "right_elbow_link", (0, 0, 1), (0.07, 0.0, 0.03))
    sc = parse_scenario(
        {
            "robot": "g1",
            "duration": 3.0,
            "dt": 0.001,
            "motions": motions,
            "forces": [
                {
                    "link": "torso_link",
                    "point": chest,
                    "profile": "step",
                    "value": [-15.0, 4.0, 0.0],
                    "t0": PUSH[0],
                    "stop": PUSH[1],
                },
                {
                    "link": "right_elbow_link",
                    "point": forearm,
                    "profile": "step",
                    "value": [0.0, 5.0, -8.0],
                    "t0": ARM[0],
                    "stop": ARM[1],
                },
            ],  # fmt: skip
        },
        name="g1-feet",
    )
    return simulate(sc, robot=g1)


def _without_ft(raw: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in raw.items() if k not in FT_KEYS}


@pytest.fixture(scope="module")
def est(g1: cr.RobotModel, raw: dict[str, Any]) -> dict[str, Any]:
    log = log_from_dict(_without_ft(raw), g1)
    return estimate_log(g1, log, base_state="given", localize=True, gain_internal=200.0,
                        gain_external=200.0)  # fmt: skip


def _truth_world(g1: cr.RobotModel, raw: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """The MuJoCo sole wrenches (sole frames) rotated into the world."""
    loc = contact_localizer(g1)
    T = raw["q"].shape[0]
    f = np.zeros((T, 2, 3))
    m = np.zeros((T, 2, 3))
    log = log_from_dict(raw, g1)
    for k in range(T):
        posed = loc.pose_arrays(log.q[k], log.base_quaternion[k])
        for i, frame in enumerate(log.ft_frames):
            fr = g1.frame(frame)
            R = posed.world_R_base @ posed.body_R[fr.body] @ fr.body_R_frame
            f[k, i] = R @ log.ft_force[k, i]
            m[k, i] = R @ log.ft_moment[k, i]
    return f, m


def _free(time: np.ndarray) -> np.ndarray:
    free = time > 0.3
    for a, b in (PUSH, ARM):
        free &= ~((time > a - 0.01) & (time < b + 0.1))
    return free


def test_log_without_ft_keys_estimates_the_feet(est: dict[str, Any], g1: cr.RobotModel) -> None:
    T = est["time"].shape[0]
    assert list(est["foot_frames"]) == list(g1.feet)
    assert est["foot_stance"].shape == (T, 2) and est["foot_stance"].dtype == bool
    assert est["foot_forces_world"].shape == (T, 2, 3)
    assert est["foot_moments_world"].shape == (T, 2, 3)
    assert est["foot_stance"][100:].all()  # standing on both feet throughout


def test_foot_reactions_match_mujoco_noise_free(
    est: dict[str, Any], raw: dict[str, Any], g1: cr.RobotModel
) -> None:
    f_true, m_true = _truth_world(g1, raw)
    free = _free(est["time"])
    weight = float(np.sum(g1.mass)) * 9.81
    err = est["foot_forces_world"][free] - f_true[free]
    rms = np.sqrt(np.mean(err**2, axis=0)) / weight
    assert rms.max() < 0.01, rms  # ≤ 1 % of the weight, each foot and axis
    # the moment about the foot origin: CoP error = moment error / normal force (≈ half weight)
    errm = est["foot_moments_world"][free] - m_true[free]
    cop = np.sqrt(np.mean(errm[..., :2] ** 2, axis=0)) / (0.5 * weight)
    assert cop.max() < 0.005, cop  # < 5 mm


def test_pushes_beyond_the_feet_detected_and_localized(
    est: dict[str, Any], raw: dict[str, Any], g1: cr.RobotModel
) -> None:
    t = est["time"]
    det = est["contact_detected"]
    free = _free(t)
    assert not det[free].any()  # the squat alone is explained by the feet
    for (a, b), link, i in ((PUSH, "torso_link", 0), (ARM, "right_elbow_link", 1)):
        on = np.flatnonzero(det & (t >= a) & (t < b + 0.05))
        assert on.size and t[on[0]] - a < 0.03  # within 30 ms
        mid = (t > a + 0.1) & (t < b)
        assert det[mid].all() and est["contact_separable"][mid].all()
        body = est["contact_body"][mid]
        assert np.mean(body == g1.body_of(link)) > 0.9, set(est["contact_link"][mid])
        loc = contact_localizer(g1)
        fr = g1.frame(link)
        for k in np.flatnonzero(mid)[::50]:  # the point within 3 cm
            posed = loc.pose_arrays(raw["q"][k], raw["base_quaternion"][k], raw["base_position"][k])
            b = fr.body
            local = fr.body_R_frame @ raw["truth_contact_points_local"][i] + fr.body_p_frame
            p_true = posed.to_world(posed.body_R[b] @ local + posed.body_p[b])
            assert np.linalg.norm(est["contact_point_world"][k] - p_true) < 0.03
        f_true = raw["truth_contact_forces_world"][mid, i]
        f_err = np.linalg.norm(est["contact_force_world"][mid] - f_true, axis=1)
        assert np.sqrt(np.mean(f_err**2)) < 0.12 * np.linalg.norm(f_true[0])


def test_push_at_a_stance_sole_is_not_separable(g1: cr.RobotModel, raw: dict[str, Any]) -> None:
    """Residuals made of the feet's reactions plus a point force: at the sole of a stance foot
    the fit says "not separable"; on the trunk and the arm it finds the body."""
    solver = FootReactionSolver(g1, known_contacts(g1, ()).estimated)
    loc = contact_localizer(g1)
    k = 500
    posed = loc.pose_arrays(raw["q"][k], raw["base_quaternion"][k])
    from contact_residuals.contacts.foot_localization import _feet_columns

    A_E = _feet_columns(solver, posed, np.array([True, True]))
    rng = np.random.default_rng(0)
    feet = A_E @ rng.normal(size=A_E.shape[1]) * 20.0
    for body_name, point, sep in (
        ("left_ankle_roll_link", (0.05, 0.0, -0.035), False),  # the sole
        ("left_knee_link", (0.04, 0.0, -0.12), False),  # a stance humanoid shank
        ("torso_link", (0.1, 0.0, 0.25), True),
        ("right_elbow_link", (0.05, 0.0, 0.0), True),
    ):
        b = g1.body_of(body_name)
        p = posed.body_R[b] @ np.asarray(point) + posed.body_p[b]
        X = np.vstack([cr.dynamics.spatial.skew(p), np.eye(3)])
        JT = posed.joint_axes.T * g1.ancestors[b][:, None] - posed.G
        y = feet + np.vstack([JT @ X, X]) @ np.array([-8.0, 3.0, -2.0])
        res = localize_with_feet(solver, posed, y, np.ones(g1.n + 6), np.array([True, True]))
        assert res.separable is sep, body_name
        if sep:
            assert res.body == b
            assert np.linalg.norm(res.point_F0 - p) < 0.05


def test_robot_with_ft_keeps_its_path(g1: cr.RobotModel, raw: dict[str, Any]) -> None:
    log = log_from_dict(raw, g1)
    out = estimate_log(g1, log, base_state="given")
    assert "foot_stance" not in out and "foot_forces_world" not in out
    import json

    assert json.loads(str(out["metadata"][()]))["observer_warm_start_s"] == 0.0  # r = 0 at t_0


def test_half_the_ft_keys_is_an_error(g1: cr.RobotModel, raw: dict[str, Any]) -> None:
    d = _without_ft(raw)
    d["ft_force"] = raw["ft_force"]
    with pytest.raises(ContactResidualsError, match="ft_frames"):
        log_from_dict(d, g1)


def test_bad_foot_contact_shape_is_a_one_line_error(raw: dict[str, Any], tmp_path: Path) -> None:
    d = _without_ft(raw)
    d["foot_contact"] = np.ones((d["q"].shape[0], 3))
    path = tmp_path / "log.npz"
    np.savez(path, **d)
    out = tmp_path / "est.npz"
    r = subprocess.run(
        [sys.executable, "-m", "contact_residuals", "estimate", str(path), "--robot", "g1",
         "--out", str(out)],
        capture_output=True, text=True,
    )  # fmt: skip
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "foot_contact" in lines[0] and "(3000, 2)" in lines[0]
    assert not out.exists()


def test_stance_settings_checked(g1: cr.RobotModel) -> None:
    with pytest.raises(ContactResidualsError):
        FootReactionSolver(g1, known_contacts(g1, ()).estimated, StanceSettings(force_off=9.0))


def test_static_foot_wrenches_match_mujoco_soles(g1: cr.RobotModel, raw: dict[str, Any]) -> None:
    """The feet's loads from their legs' joint torques (the base-state estimator's, before any
    residual) against MuJoCo's sole wrenches, in the sole frames: force within 2 % of the
    weight RMS, the centre of pressure within 1 cm on 99 % of the samples while the sole carries
    ≥ 20 % (a step push's first milliseconds accelerate the legs: quasi-static no more)."""
    from contact_residuals.contacts.foot_reactions import static_foot_wrenches

    feet = known_contacts(g1, ()).estimated
    assert [f.frame for f in feet] == list(raw["ft_frames"])
    f, m = static_foot_wrenches(
        g1, feet, raw["q"], raw["tau_motor"], str(raw["imu_frame"]),
        raw["imu_linear_acceleration"],
    )  # fmt: skip
    weight = float(g1.mass.sum()) * 9.81
    err = np.linalg.norm(f - raw["ft_force"], axis=2)
    assert np.sqrt(np.mean(err**2)) < 0.02 * weight, np.sqrt(np.mean(err**2)) / weight
    fz = raw["ft_force"][:, :, 2]
    loaded = fz > 0.2 * weight
    assert loaded.mean() > 0.5

    def cop(force: np.ndarray, moment: np.ndarray) -> np.ndarray:  # sole plane z = 0
        return np.stack([-moment[..., 1] / force[..., 2], moment[..., 0] / force[..., 2]], -1)

    d = np.linalg.norm(cop(f, m) - cop(raw["ft_force"], raw["ft_moment"]), axis=-1)[loaded]
    assert np.quantile(d, 0.99) < 0.01 and np.median(d) < 0.002, np.quantile(d, [0.5, 0.99])
    with pytest.raises(ContactResidualsError, match="motor torques"):
        static_foot_wrenches(
            g1, feet, raw["q"], np.full_like(raw["tau_motor"], np.nan), str(raw["imu_frame"]),
            raw["imu_linear_acceleration"],
        )  # fmt: skip


def test_regressor_filtered_as_the_residuals_on_a_swaying_quadruped() -> None:
    """A Go2 swaying over its point feet (MuJoCo, noise-free, no push): the residuals are
    filtered estimates, the foot Jacobians change with the posture. Fitted with the
    unfiltered regressor, the feet leave 0.4-0.6 N of base force unexplained (∝ the base
    velocity); with the regressor through the residuals' own filters (first-order K = 50,
    and the default Kalman observer), at most half of that, and the ground reactions stay
    within 0.6 % of the weight of MuJoCo's."""
    from contact_residuals.observers import ResidualObserver
    from contact_residuals.observers.kalman import observer_filter_gains
    from contact_residuals.pipeline.estimation import run_on_log

    pytest.importorskip("mujoco")
    from contact_residuals.sim import load_scenario
    from contact_residuals.sim.scenario import NoiseSpec

    sc = load_scenario("go2-sway").with_(duration=4.5, seed=7, noise=NoiseSpec(), forces=())
    raw = simulate(sc)
    robot = cr.load_robot("go2")
    log = log_from_dict({k: v for k, v in raw.items() if k not in FT_KEYS}, robot)
    feet = known_contacts(robot, ()).estimated
    solver = FootReactionSolver(robot, feet)
    obs = ResidualObserver(robot, log.dt, 50.0, 50.0, torque_hold="previous")
    R = run_on_log(obs, log)
    fo = estimate_log(robot, log, noise="standard", observer="first-order", base_state="given")
    sigma = fo["residual_noise_std"]  # the pipeline's weights (1 / σ²)
    moving = log.time > 1.5
    plain = solver.run(log.q, log.base_quaternion, R, sigma)
    gains = observer_filter_gains(obs)
    filt = solver.run(log.q, log.base_quaternion, R, sigma, None, gains, obs.dt)
    rms = {k: np.sqrt(np.mean(v.unexplained[moving, -3:] ** 2)) for k, v in
           (("plain", plain), ("filtered", filt))}  # fmt: skip
    assert rms["plain"] > 0.25 and rms["filtered"] < 0.5 * rms["plain"], rms
    # K_int ≠ K_ext: each row through its own filter removes the Ȧ x term only; the feet's
    # own changes ẋ, delayed differently per channel, remain (0.45 → 0.29 N at 50 / 25 on a
    # longer log, against 0.09 N with one K)
    obs2 = ResidualObserver(robot, log.dt, 50.0, 25.0, torque_hold="previous")
    R2 = run_on_log(obs2, log)
    p2 = solver.run(log.q, log.base_quaternion, R2, sigma)
    f2 = solver.run(
        log.q, log.base_quaternion, R2, sigma, None, observer_filter_gains(obs2), obs2.dt
    )
    e2 = [np.sqrt(np.mean(v.unexplained[moving, -3:] ** 2)) for v in (p2, f2)]
    assert e2[1] < 0.85 * e2[0], e2
    weight = float(np.sum(robot.mass)) * 9.81
    on = raw["truth_foot_forces_world"][moving, :, 2] > 0
    err = (filt.forces_world[moving] - raw["truth_foot_forces_world"][moving])[on]
    assert np.sqrt(np.mean(err**2, axis=0)).max() / weight < 0.006
    est = estimate_log(robot, log, noise="standard", base_state="given", localize=True)
    assert not est["contact_detected"][moving].any()


def test_observers_start_at_rest_on_the_feet() -> None:
    """Feet without F/T carry the weight from the first sample on: the observers are warm
    started on a rest sample (the mean of the log's first 50 ms) held for their settling
    time before t_0, so that r_ext already holds the weight at t_0 and the feet their
    loads, instead of rising from r = 0 (a start-up transient the detector flagged on every
    quiet ANYmal log at 0.24-0.63 s)."""
    import json

    from contact_residuals.observers import ResidualObserver
    from contact_residuals.pipeline.estimation import observer_settle_time, warm_started
    from contact_residuals.sim import load_scenario
    from contact_residuals.sim.scenario import NoiseSpec

    pytest.importorskip("mujoco")
    sc = load_scenario("anymal-c-stand-push").with_(duration=1.0, seed=3, noise=NoiseSpec(),
                                                    forces=())  # fmt: skip
    raw = simulate(sc)
    robot = cr.load_robot("anymal-c")
    log = log_from_dict({k: v for k, v in raw.items() if k not in FT_KEYS}, robot)
    obs = ResidualObserver(robot, log.dt, 50.0, 50.0)
    settle = observer_settle_time(obs)
    assert settle == pytest.approx(np.log(1e3) / 50.0, abs=3e-3)  # first-order: e^{−K t}
    warm, W = warm_started(log, settle)
    assert W == int(np.ceil(settle / log.dt)) and len(warm) == len(log) + W
    np.testing.assert_allclose(np.diff(warm.time), log.dt, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(warm.q[W:], log.q)
    np.testing.assert_allclose(warm.q[0], log.q[:50].mean(axis=0))
    est = estimate_log(robot, log, observer="first-order", base_state="given", localize=True)
    weight = float(np.sum(robot.mass)) * 9.81
    meta = json.loads(str(est["metadata"][()]))
    assert meta["observer_warm_start_s"] == pytest.approx(W * log.dt)
    fz = est["r_ext_force"][:20, 2]  # the weight, in F0 (the base is level), from t_0 on
    assert np.all(np.abs(fz / weight - 1.0) < 0.01), fz[:5] / weight
    truth = raw["truth_foot_forces_world"][:20, :, 2]
    assert np.abs(est["foot_forces_world"][:20, :, 2] - truth).max() < 0.02 * weight
    assert not est["contact_detected"].any()
