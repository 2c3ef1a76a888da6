"""MuJoCo simulation: model agreement with Pinocchio, standing, truth, sensors, scenarios."""

from __future__ import annotations

import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported (headless rendering)
from functools import cache
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from contact_residuals import ContactResidualsError, RobotState, load_robot
from contact_residuals.sim import (
    Simulator,
    build_mujoco_model,
    list_scenarios,
    load_scenario,
    parse_scenario,
    simulate,
)
from contact_residuals.sim.profiles import ForceProfile

ROBOTS = ["talos", "icub", "g1"]


@cache
def robot(name: str):
    return load_robot(name)


@cache
def standing_log(name: str, duration: float = 2.0) -> dict[str, np.ndarray]:
    sc = load_scenario("standing").with_(robot=name, duration=duration)
    return simulate(sc, robot=robot(name))


def quat_to_matrix(xyzw: np.ndarray) -> np.ndarray:
    x, y, z, w = xyzw
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


# ---------------------------------------------------------------------------- scenarios
def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


BASE = 'robot = "talos"\nduration = 1.0\n'
FORCE = '[[forces]]\nlink = "arm_right_1_link"\nprofile = "constant"\nvalue = [1.0, 0.0, 0.0]\n'


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        (BASE + "bogus = 1\n", "unknown key 'bogus'"),
        ('robot = "talos"\nduration = -1.0\n', "duration: must be > 0"),
        ('robot = "talos"\nduration = 0\n', "duration: must be > 0"),
        (BASE + "dt = 0.0\n", "dt: must be > 0"),
        (BASE + FORCE.replace("arm_right_1_link", "no_such_link"), "unknown link 'no_such_link'"),
        (BASE + FORCE.replace('"constant"', '"square"'), "profile must be one of"),
        (BASE + FORCE.replace("[1.0, 0.0, 0.0]", "[1.0, 0.0]"), "must be a list of 3 numbers"),
        (BASE + FORCE + "point = [0.0, 1.0]\n", "point: must be a list of 3 numbers"),
        (BASE + FORCE + "frequency = 2.0\n", "unknown key 'frequency'"),
        (BASE + "[controller]\nkp = { nope = 1.0 }\n", "unknown joint 'nope'"),
        (BASE + "[noise]\nq = -1.0\n", "noise.q: must be >= 0"),
        (BASE + "[sim]\nsubsteps = 0\n", "sim.substeps"),
        ('robot = "talos"\nduration = = 1\n', "invalid TOML"),
        ('robot = "nobot"\nduration = 1.0\n', "unknown robot 'nobot'"),
    ],
)
def test_scenario_errors_are_one_line(tmp_path: Path, text: str, needle: str) -> None:
    with pytest.raises(ContactResidualsError) as exc:
        load_scenario(write(tmp_path, text))
    msg = str(exc.value)
    assert needle in msg
    assert "\n" not in msg


def test_bundled_scenarios_load() -> None:
    assert {"shoulder-sine", "shoulders-press", "standing"} <= set(list_scenarios())
    sine = load_scenario("shoulder-sine")
    assert sine.robot == "talos" and sine.forces[0].profile.kind == "sine"
    press = load_scenario("shoulders-press")
    assert press.duration == 15.0 and len(press.forces) == 2
    f = press.forces[0].profile
    assert np.allclose(f(5.0), 0) and np.allclose(f(12.0), 0) and f(8.5)[2] < 0
    assert load_scenario("standing").forces == ()
    with pytest.raises(ContactResidualsError, match="scenario not found"):
        load_scenario("no-such-scenario")


def test_profiles() -> None:
    z = np.zeros(3)
    v = np.array([0.0, 0.0, -10.0])
    poly = ForceProfile("poly", v, z, t0=1.0, t1=2.0, t2=4.0)
    assert np.allclose(poly(1.5), 0.5 * v) and np.allclose(poly(2.0), v)
    assert np.allclose(poly(3.0), 0.5 * v) and np.allclose(poly(0.5), 0)
    sine = ForceProfile("sine", v, z + 1, frequency=0.5, start=1.0)
    assert np.allclose(sine(0.5), 0) and np.allclose(sine(1.5), v + 1)
    step = ForceProfile("step", v, z, t0=1.0)
    assert np.allclose(step(0.99), 0) and np.allclose(step(1.0), v)
    mag = parse_scenario(
        {
            "robot": "talos",
            "duration": 1.0,
            "forces": [
                {
                    "link": "base_link",
                    "profile": "step",
                    "magnitude": 5.0,
                    "direction": [0, 3, 4],
                    "t0": 0.5,
                }
            ],
        }
    )
    assert np.allclose(mag.forces[0].profile.vector, [0, 3, 4])


# ---------------------------------------------------------------------------- model
@pytest.mark.parametrize("name", ROBOTS)
def test_mass_matrix_matches_pinocchio(name: str) -> None:
    rb = robot(name)
    mj = build_mujoco_model(rb)
    m = mj.model
    assert m.nv == rb.n + 6
    assert np.isclose(m.body_subtreemass[mj.root_body], rb.total_mass, rtol=1e-9)
    rng = np.random.default_rng(1)
    q = rng.uniform(-0.6, 0.6, rb.n)
    quat = rng.normal(size=4)
    quat /= np.linalg.norm(quat)
    p = np.array([0.1, -0.2, 0.8])
    d = mujoco.MjData(m)
    d.qpos[:3] = p
    d.qpos[3:7] = [quat[3], *quat[:3]]
    d.qpos[mj.qpos_adr] = q
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    state = RobotState(q, np.zeros(rb.n), quat, np.zeros(3), np.zeros(3), p)
    pm = rb.pinocchio_model
    pd = pm.createData()
    qp, _ = rb.pinocchio_configuration(state)
    Mp = pin.crba(pm, pd, qp)
    Mp = np.triu(Mp) + np.triu(Mp, 1).T
    vj = [pm.joints[2 + i].idx_v for i in range(rb.n)]
    scale = np.abs(M).max()
    # joint-joint block: independent of the base velocity parametrization
    Mjj = M[np.ix_(mj.dof_adr, mj.dof_adr)]
    assert np.abs(Mjj - Mp[np.ix_(vj, vj)]).max() < 1e-7 * scale
    # whole matrix after mapping Pinocchio's [local linear; local angular] base velocity to
    # MuJoCo's [world linear; local angular]: v_mj = T v_pin
    T = np.zeros((m.nv, pm.nv))
    T[:3, :3] = d.xmat[mj.root_body].reshape(3, 3)
    T[3:6, 3:6] = np.eye(3)
    T[mj.dof_adr, vj] = 1.0
    Tinv = np.linalg.inv(T)
    assert np.abs(Tinv.T @ Mp @ Tinv - M).max() < 1e-7 * scale
    # link placements are the URDF's (fixed links are not fused away)
    pin.framesForwardKinematics(pm, pd, qp)
    for f in rb.frames.values():
        if f.kind != "link":
            continue
        b = mj.body_id(f.name)
        oMf = pd.oMf[pm.getFrameId(f.name)]
        assert np.allclose(d.xpos[b], oMf.translation, atol=1e-9)
        assert np.allclose(d.xmat[b].reshape(3, 3), oMf.rotation, atol=1e-9)


def test_icub_feet_follow_collada_up_axis() -> None:
    shapes = build_mujoco_model(robot("icub")).info["foot_shapes"]
    half = np.array(shapes[0]["size"])
    assert half[0] > 2 * half[1]  # long along the sole's x axis, not rotated by 90°


# ---------------------------------------------------------------------------- standing
@pytest.mark.parametrize("name", ROBOTS)
def test_standing_still(name: str) -> None:
    log = standing_log(name)
    p = log["base_position"]
    assert np.linalg.norm(p - p[0], axis=1).max() < 3e-3
    assert np.abs(log["dq"][-200:]).max() < 0.02
    # the feet carry the weight: F/T forces rotated to world sum to the weight
    mass = robot(name).total_mass
    fz = np.zeros(len(p))
    mj = build_mujoco_model(robot(name))
    d = mujoco.MjData(mj.model)
    for k in range(0, len(p), 100):
        d.qpos[:3] = p[k]
        x, y, z, w = log["base_quaternion"][k]
        d.qpos[3:7] = [w, x, y, z]
        d.qpos[mj.qpos_adr] = log["q"][k]
        mujoco.mj_kinematics(mj.model, d)
        f_world = sum(
            d.xmat[b].reshape(3, 3) @ log["ft_force"][k, i] for i, b in enumerate(mj.foot_bodies)
        )
        fz[k] = f_world[2]
        if k >= 500:  # MuJoCo's soft friction takes a few ms to catch the initial state
            assert np.allclose(f_world[:2], 0, atol=0.01 * mass * 9.81)
    assert np.allclose(fz[::100], mass * 9.81, rtol=0.01)


def test_log_keys_and_frames() -> None:
    log = standing_log("talos")
    rb = robot("talos")
    T = len(log["time"])
    assert list(log["joint_names"]) == list(rb.joint_names)
    assert list(log["ft_frames"]) == list(rb.feet)
    for key in ("joint_names", "ft_frames", "truth_contact_links", "metadata"):
        assert log[key].dtype.kind == "U"
    assert log["q"].shape == (T, rb.n) and log["ft_force"].shape == (T, 2, 3)
    assert log["truth_contact_forces_world"].shape == (T, 0, 3)
    assert np.all(np.diff(log["time"]) > 0)
    meta = json.loads(str(log["metadata"]))
    assert meta["robot"] == "talos" and meta["sim_timestep"] == 1e-3
    # round trip through npz without pickle
    import io

    buf = io.BytesIO()
    np.savez(buf, **log)
    buf.seek(0)
    with np.load(buf, allow_pickle=False) as f:
        assert str(f["metadata"]) == str(log["metadata"])
    # quaternion (x, y, z, w) unit, near identity, w last
    quat = log["base_quaternion"]
    assert np.allclose(np.linalg.norm(quat, axis=1), 1)
    assert np.all(quat[:, 3] > 0.99)


def test_base_velocity_frames() -> None:
    """base_linear_velocity is in the base frame: compare with finite differences of
    base_position rotated into the base frame (robot pushed so that it moves)."""
    sc = load_scenario("shoulder-sine").with_(duration=1.6)
    log = simulate(sc, robot=robot("talos"))
    p, dt = log["base_position"], sc.dt
    k = np.arange(1100, 1590)
    v_world = (p[k + 1] - p[k - 1]) / (2 * dt)
    R = np.array([quat_to_matrix(log["base_quaternion"][i]) for i in k])
    v_base = np.einsum("kji,kj->ki", R, v_world)
    v_log = log["base_linear_velocity"][k]
    assert np.abs(v_log).max() > 1e-3
    assert np.abs(v_base - v_log).max() < 0.02 * np.abs(v_log).max() + 1e-5
    # angular velocity in the base frame: R_{k+1} ≈ R_k exp(ω dt)
    Rn = np.array([quat_to_matrix(log["base_quaternion"][i + 1]) for i in k])
    dR = np.einsum("kji,kjl->kil", R, Rn)  # R_kᵀ R_{k+1}
    w_fd = np.stack(
        [dR[:, 2, 1] - dR[:, 1, 2], dR[:, 0, 2] - dR[:, 2, 0], dR[:, 1, 0] - dR[:, 0, 1]], axis=1
    ) / (2 * dt)
    w_log = log["base_angular_velocity"][k]
    assert np.abs(w_log).max() > 1e-3
    assert np.abs(w_fd - w_log).max() < 0.05 * np.abs(w_log).max() + 1e-5


# ---------------------------------------------------------------------------- truth
def test_truth_force_on_base_link() -> None:
    """A force on the root link: the external wrench is the force in F0 and its moment about
    F0's origin. (Its internal torque is -Fᵀ I0c⁻¹ f0 of eq. 9, not zero: the limbs lag.)"""
    point = [0.05, -0.1, 0.08]
    force = [12.0, -7.0, 5.0]
    sc = parse_scenario(
        {
            "robot": "talos",
            "duration": 0.3,
            "forces": [
                {"link": "base_link", "point": point, "profile": "constant", "value": force}
            ],
        }
    )
    log = simulate(sc, robot=robot("talos"))
    for k in (0, 150, 299):
        base_R = quat_to_matrix(log["base_quaternion"][k]).T
        assert np.allclose(log["truth_ext_force_base"][k], base_R @ force, atol=1e-9)
        assert np.allclose(
            log["truth_ext_moment_base"][k], np.cross(point, base_R @ force), atol=1e-9
        )
    assert list(log["truth_contact_links"]) == ["base_link"]
    assert np.allclose(log["truth_contact_points_local"], [point])
    assert np.allclose(log["truth_contact_forces_world"][:, 0], force)


def test_truth_uniform_field_has_no_internal_torque() -> None:
    """Forces m_i a at every link's centre of mass act like a uniform gravity field: the
    robot accelerates rigidly, so truth_tau_int = 0 and the external wrench is M a at the CoM."""
    rb = robot("g1")
    mj = build_mujoco_model(rb)
    m = mj.model
    a = np.array([0.4, -0.3, 0.2])
    forces = []
    for b in range(1, m.nbody):
        if m.body_mass[b] > 0:
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)
            forces.append(
                {
                    "link": name,
                    "point": m.body_ipos[b].tolist(),
                    "profile": "constant",
                    "value": (m.body_mass[b] * a).tolist(),
                }
            )
    sc = parse_scenario({"robot": "g1", "duration": 0.05, "forces": forces})
    log = simulate(sc, robot=rb)
    scale = rb.total_mass * np.linalg.norm(a)
    assert log["truth_contact_forces_world"].shape == (50, len(forces), 3)
    assert np.abs(log["truth_tau_int"]).max() < 1e-9 * scale
    base_R = quat_to_matrix(log["base_quaternion"][0]).T
    assert np.allclose(log["truth_ext_force_base"][0], base_R @ (rb.total_mass * a))


def test_truth_tau_int_is_floating_jacobian_transpose() -> None:
    """truth_tau_int = J_jᵀ f − M_jb M_bb⁻¹ J_bᵀ f, here checked against Pinocchio's
    Jacobian and mass matrix (an independent computation)."""
    sc = load_scenario("shoulder-sine").with_(duration=1.3)
    rb = robot("talos")
    log = simulate(sc, robot=rb)
    k = 1250
    state = RobotState(
        log["q"][k],
        log["dq"][k],
        log["base_quaternion"][k],
        log["base_angular_velocity"][k],
        log["base_linear_velocity"][k],
        log["base_position"][k],
    )
    pm = rb.pinocchio_model
    pd = pm.createData()
    qp, _ = rb.pinocchio_configuration(state)
    M = pin.crba(pm, pd, qp)
    M = np.triu(M) + np.triu(M, 1).T
    pin.computeJointJacobians(pm, pd, qp)
    pin.framesForwardKinematics(pm, pd, qp)
    fid = pm.getFrameId("arm_right_1_link")
    J = pin.getFrameJacobian(pm, pd, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
    tau = J.T @ log["truth_contact_forces_world"][k, 0]
    expected = tau[6:] - M[6:, :6] @ np.linalg.solve(M[:6, :6], tau[:6])
    assert np.abs(log["truth_tau_int"][k] - expected).max() < 1e-6 * np.abs(expected).max()


def test_noise_and_hook() -> None:
    """Noise leaves the truth and the trajectory unchanged; the hook moves the set-point."""
    sc = load_scenario("standing").with_(duration=0.2)
    clean = simulate(sc, robot=robot("talos"))
    noisy_sc = parse_scenario(
        {"robot": "talos", "duration": 0.2, "noise": {"profile": "standard"}, "seed": 3}
    )
    noisy = simulate(noisy_sc, robot=robot("talos"))
    assert np.allclose(noisy["base_position"], clean["base_position"])
    assert 0.5e-4 < np.std(noisy["q"] - clean["q"]) < 2e-4
    assert 0.3 < np.std(noisy["ft_force"] - clean["ft_force"]) < 0.7

    calls = []

    def hook(sim: Simulator, sample: dict[str, np.ndarray]) -> np.ndarray:
        calls.append(float(sample["time"]))
        assert sample["prev_ft_force"].shape == (2, 3)
        qd = sim.q_standing.copy()
        qd[sim.robot.joint_index("head_1_joint")] += 0.1 * min(1.0, float(sample["time"]) / 0.1)
        return qd

    sim = Simulator(sc, robot=robot("talos"), hook=hook)
    log = sim.run()
    assert len(calls) == len(log["time"])
    j = robot("talos").joint_index("head_1_joint")
    assert log["q"][-1, j] - log["q"][0, j] > 0.05


def test_render_snapshot() -> None:
    from contact_residuals.sim import render_snapshot

    rb = robot("g1")
    sim = Simulator(load_scenario("standing").with_(robot="g1", duration=0.01), robot=rb)
    quat = np.r_[sim.data.qpos[4:7], sim.data.qpos[3]]
    try:
        img = render_snapshot(
            rb,
            sim.q_standing,
            sim.data.qpos[:3],
            quat,
            width=160,
            height=120,
            forces=[(sim.data.qpos[:3], np.array([30.0, 0, 0]))],
        )
    except ContactResidualsError as exc:
        pytest.skip(str(exc))
    assert img.shape == (120, 160, 3) and img.dtype == np.uint8 and img.std() > 1
