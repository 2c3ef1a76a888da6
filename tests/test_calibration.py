"""Tests of the calibration package: regressor vs Pinocchio, log-Cholesky consistency,
identification on independent synthetic data (Pinocchio aba + RK4), outliers, the calibrated
robot directory, the CLI, and the simulator's model-error options."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest
from pinsim import PointForce, SensedWrench, simulate
from random_trees import random_tree, random_tree_urdf

import contact_residuals as cr
from contact_residuals.calibration import (
    calibrate,
    generalized_ft_force,
    is_physically_consistent,
    log_cholesky_to_params,
    momentum_regressor,
    params_from_inertia,
    params_to_log_cholesky,
    pseudo_inertia,
    window_system,
    write_calibration,
)
from contact_residuals.calibration.consistency import inertia_from_params, robot_parameters
from contact_residuals.cli import main
from contact_residuals.dynamics.spatial import from_pinocchio_order, matrix_from_pinocchio_order
from contact_residuals.observers.ft_sensors import FTSensors
from contact_residuals.pipeline.estimation import run_on_log


def _pin_params(robot: cr.RobotModel) -> np.ndarray:
    pm = robot.pinocchio_model
    return np.concatenate([pm.inertias[j].toDynamicParameters() for j in range(1, pm.njoints)])


def _random_state(robot: cr.RobotModel, rng: np.random.Generator) -> cr.RobotState:
    quat = rng.normal(size=4)
    return cr.RobotState(
        rng.uniform(-1.5, 1.5, robot.n),
        rng.normal(size=robot.n),
        quat / np.linalg.norm(quat),
        rng.normal(size=3),
        rng.normal(size=3),
        rng.normal(size=3),
    )


# ---------------------------------------------------------------------------- regressor
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_regressor_against_pinocchio(tmp_path: Path, seed: int) -> None:
    """Y_p π = M ν (pin.crba), Y_β π = Cᵀν − g (pin Coriolis, gravity) on random trees with
    random physically consistent parameters, and d/dt(Y_p) − Y_β = Pinocchio's joint torque
    regressor (finite differences along ν, ν̇)."""
    robot = random_tree(tmp_path, seed, n_bodies=int(np.random.default_rng(seed).integers(2, 9)))
    rng = np.random.default_rng(100 + seed)
    pm = robot.pinocchio_model
    # random consistent parameters, set into a copy of the Pinocchio model
    pm2 = pm.copy()
    for j in range(1, pm2.njoints):
        pm2.inertias[j] = pin.Inertia.Random()
    pi = np.concatenate([pm2.inertias[j].toDynamicParameters() for j in range(1, pm2.njoints)])
    pd = pm2.createData()
    st = _random_state(robot, rng)
    qp, vp = robot.pinocchio_configuration(st)
    Yp, Yb = momentum_regressor(robot, st)
    M = pin.crba(pm2, pd, qp)
    M = np.triu(M) + np.triu(M, 1).T
    p_ref = M @ vp
    C = pin.computeCoriolisMatrix(pm2, pd, qp, vp)
    g = pin.computeGeneralizedGravity(pm2, pd, qp)
    b_ref = C.T @ vp - g
    perm = np.concatenate([from_pinocchio_order(np.arange(6)), np.arange(6, pm.nv)])
    np.testing.assert_allclose(Yp @ pi, p_ref[perm], rtol=1e-10, atol=1e-10 * np.abs(p_ref).max())
    np.testing.assert_allclose(Yb @ pi, b_ref[perm], rtol=1e-9, atol=1e-10 * np.abs(b_ref).max())
    # regressor identity, independent of π: d/dt Y_p − Y_β = Y_rnea(q, ν, ν̇)
    a = rng.normal(size=pm.nv)  # Pinocchio order
    eps = 1e-6

    def state_at(h: float) -> cr.RobotState:
        qh = pin.integrate(pm, qp, vp * h)
        vh = vp + a * h
        q_j = np.array(
            [
                qh[pm.joints[j].idx_q]
                if not robot.continuous[b + 1]
                else np.arctan2(qh[pm.joints[j].idx_q + 1], qh[pm.joints[j].idx_q])
                for b, j in enumerate(range(2, pm.njoints))
            ]
        )
        return cr.RobotState(q_j, vh[6:], qh[3:7], vh[3:6], vh[:3], qh[:3])

    dYp = (
        momentum_regressor(robot, state_at(eps))[0] - momentum_regressor(robot, state_at(-eps))[0]
    ) / (2 * eps)
    Y_rnea = pin.computeJointTorqueRegressor(pm, pm.createData(), qp, vp, a)
    Y_ref = matrix_from_pinocchio_order(Y_rnea, rows=True, cols=False)
    np.testing.assert_allclose(dYp - Yb, Y_ref, atol=2e-5 * max(1.0, np.abs(Y_ref).max()))


def test_ft_generalized_force_against_pinocchio() -> None:
    """J_ftᵀ w of the F/T wrenches = Pinocchio's frame Jacobianᵀ (LOCAL) times the wrench."""
    robot = cr.load_robot("talos")
    rng = np.random.default_rng(3)
    st = _random_state(robot, rng)
    frames = list(robot.feet) + ["arm_right_7_link"]
    sensors = FTSensors.at(robot, frames)
    f, mo = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    Qm, Qo = generalized_ft_force(robot, st, sensors, f, mo)
    pm = robot.pinocchio_model
    pd = pm.createData()
    qp, _ = robot.pinocchio_configuration(st)
    pin.computeJointJacobians(pm, pd, qp)
    pin.updateFramePlacements(pm, pd)
    ref = np.zeros(pm.nv)
    for s, name in enumerate(frames):
        J = pin.getFrameJacobian(pm, pd, pm.getFrameId(name), pin.ReferenceFrame.LOCAL)
        ref += J.T @ np.concatenate([f[s], mo[s]])
        for u in range(6):  # unit offsets: [moment xyz, force xyz]
            w = np.zeros(6)
            w[(u + 3) % 6] = 1.0
            col = J.T @ w
            np.testing.assert_allclose(
                Qo[:, 6 * s + u],
                np.concatenate([from_pinocchio_order(col[:6]), col[6:]]),
                atol=1e-10,
            )
    np.testing.assert_allclose(
        Qm, np.concatenate([from_pinocchio_order(ref[:6]), ref[6:]]), atol=1e-9
    )


# ---------------------------------------------------------------------------- consistency
def test_log_cholesky_always_consistent_and_round_trip() -> None:
    rng = np.random.default_rng(0)
    psi = rng.normal(scale=1.5, size=(500, 10))
    pi = log_cholesky_to_params(psi)
    assert is_physically_consistent(pi).all()
    m, _, Ic = inertia_from_params(pi)
    w = np.linalg.eigvalsh(Ic)
    assert np.all(m > 0) and np.all(w > 0)
    assert np.all(w[:, 0] + w[:, 1] >= w[:, 2] * (1 - 1e-9))  # triangle inequality
    np.testing.assert_allclose(params_to_log_cholesky(pi, eps=0.0), psi, atol=1e-7)
    # pseudo-inertia is the density's second moment: J = Σ ρ [x; 1][x; 1]ᵀ for point masses
    pts, ms = rng.normal(size=(7, 3)), rng.uniform(0.1, 1, 7)
    com = (ms[:, None] * pts).sum(0) / ms.sum()
    d = pts - com
    Ic = sum(mi * (di @ di * np.eye(3) - np.outer(di, di)) for mi, di in zip(ms, d, strict=True))
    J = pseudo_inertia(params_from_inertia(np.array(ms.sum()), com, Ic))
    X = np.concatenate([pts, np.ones((7, 1))], axis=1)
    np.testing.assert_allclose(
        J, (ms[:, None, None] * np.einsum("ki,kj->kij", X, X)).sum(0), atol=1e-12
    )


def test_consistency_detects_violations() -> None:
    good = params_from_inertia(np.array(2.0), np.array([0.1, 0, 0]), np.diag([0.02, 0.03, 0.04]))
    assert is_physically_consistent(good)
    bad_mass = good.copy()
    bad_mass[0] = -1.0
    tri = params_from_inertia(np.array(2.0), np.zeros(3), np.diag([0.01, 0.01, 0.05]))  # 1+1 < 5
    neg = params_from_inertia(np.array(2.0), np.zeros(3), np.diag([-0.01, 0.03, 0.03]))
    assert not is_physically_consistent(np.stack([bad_mass, tri, neg])).any()


# ---------------------------------------------------------------------------- identification
def _perturbed_urdf(text: str, seed: int, rel: float = 0.15, com: float = 0.02) -> str:
    """The same tree with perturbed link inertials (the "true" robot)."""
    from contact_residuals.sim.model_error import ModelError, perturb_inertials

    root = ET.fromstring(text)
    inert = {}
    for lk in root.findall("link"):
        ine = lk.find("inertial")
        o = np.array([float(x) for x in ine.find("origin").get("xyz").split()])
        m = float(ine.find("mass").get("value"))
        g = {
            k: float(ine.find("inertia").get(k)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
        }
        I = np.array(
            [
                [g["ixx"], g["ixy"], g["ixz"]],
                [g["ixy"], g["iyy"], g["iyz"]],
                [g["ixz"], g["iyz"], g["izz"]],
            ]
        )
        inert[lk.get("name")] = (m, o, I)
    new = perturb_inertials(inert, ModelError(seed=seed, mass=rel, com=com, inertia=rel))
    for lk in root.findall("link"):
        m, o, I = new[lk.get("name")]
        ine = lk.find("inertial")
        ine.find("origin").set("xyz", " ".join(repr(float(x)) for x in o))
        ine.find("mass").set("value", repr(float(m)))
        for k, (i, j) in {
            "ixx": (0, 0),
            "ixy": (0, 1),
            "ixz": (0, 2),
            "iyy": (1, 1),
            "iyz": (1, 2),
            "izz": (2, 2),
        }.items():
            ine.find("inertia").set(k, repr(float(I[i, j])))
    return ET.tostring(root, encoding="unicode")


VISC, COUL, VSCALE = 0.3, 0.2, 0.05
F_OFF, M_OFF = np.array([1.5, -2.0, 3.0]), np.array([0.1, 0.2, -0.15])


def _synthetic(  # type: ignore[no-untyped-def]
    tmp_path: Path,
    seed: int,
    duration: float = 3.0,
    contact: tuple[float, float] | None = None,
    motion_seed: int | None = None,
):
    """Nominal and true random trees; an RK4 log of the true one with random joint torques,
    joint friction (logged motor torque = applied + friction), a known wrench at the base
    sensed by an F/T sensor with an offset, and optionally an unknown force in [t0, t1]."""
    rng = np.random.default_rng(seed)
    text = random_tree_urdf(rng, int(rng.integers(3, 6)), fixed_links=1)
    tmp_path.mkdir(parents=True, exist_ok=True)
    (tmp_path / "nominal.urdf").write_text(text)
    (tmp_path / "true.urdf").write_text(_perturbed_urdf(text, seed))
    nominal = cr.RobotModel.from_urdf(tmp_path / "nominal.urdf")
    true = cr.RobotModel.from_urdf(tmp_path / "true.urdf")
    n = nominal.n
    mrng = np.random.default_rng(seed if motion_seed is None else motion_seed)
    amp = mrng.uniform(0.5, 2.0, (n, 3))
    fr = mrng.uniform(0.3, 2.0, (n, 3))
    ph = mrng.uniform(0, 6.3, (n, 3))
    mg = true.total_mass * 9.81

    def torque(t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        return (amp * np.sin(2 * np.pi * fr * t + ph)).sum(1) - 3.0 * v[6:]

    def wrench(t: float) -> tuple[np.ndarray, np.ndarray]:
        f = np.array([2 * np.sin(3 * t), 3 * np.cos(2 * t), mg * 0.3 * np.sin(1.7 * t)])
        return f, np.array([0.5 * np.sin(2.3 * t), 0.3 * np.cos(1.1 * t), 0.2 * np.sin(t)])

    unknown: tuple[PointForce, ...] = ()
    if contact is not None:
        t0, t1 = contact
        unknown = (
            PointForce(
                "link0",
                np.zeros(3),
                lambda t: np.array([0.0, 0.0, 20.0]) if t0 <= t < t1 else np.zeros(3),
            ),
        )
    lg = simulate(
        true,
        duration,
        substeps=2,
        sensed=(SensedWrench("base", wrench),),
        torque=torque,
        unknown=unknown,
    )
    tau_motor = lg.tau + VISC * lg.dq + COUL * np.tanh(lg.dq / VSCALE)
    log = SimpleNamespace(
        time=lg.time,
        q=lg.q,
        dq=lg.dq,
        tau_motor=tau_motor,
        base_quaternion=lg.quat,
        base_angular_velocity=lg.w0,
        base_linear_velocity=lg.vl0,
        ft_frames=("base",),
        ft_force=lg.ft_force + F_OFF,
        ft_moment=lg.ft_moment + M_OFF,
        base_position=lg.pos,
    )
    return nominal, true, log


def _calibrate(nominal: cr.RobotModel, logs: list, **kw):  # type: ignore[no-untyped-def]
    return calibrate(
        nominal,
        logs,
        torque_hold="previous",
        wrench_hold="trapezoid",
        window=0.05,
        velocity_scale=VSCALE,
        **kw,
    )


def _theta_true(res, true: cr.RobotModel) -> np.ndarray:  # type: ignore[no-untyped-def]
    n, k = true.n, len(res.ft_frames)
    pi_true = robot_parameters(true.mass, true.com, true.inertia_com).reshape(-1)
    return np.concatenate(  # the drive train (rotor inertia, torque bias) of θ: none here
        [
            pi_true,
            np.full(n, VISC),
            np.full(n, COUL),
            np.tile(np.r_[M_OFF, F_OFF], k),
            np.zeros(2 * n),
        ]
    )


def test_exact_recovery_noise_free(tmp_path: Path) -> None:
    """Noise-free synthetic data: every well-identified combination of the prior-scaled
    parameters equals the truth's, friction and F/T offsets are recovered, the result is
    physically consistent and unidentifiable combinations are reported."""
    nominal, true, log = _synthetic(tmp_path, 4)
    res = _calibrate(nominal, [log])
    assert is_physically_consistent(res.params).all()
    np.testing.assert_allclose(res.viscous, VISC, atol=5e-3)
    np.testing.assert_allclose(res.coulomb, COUL, atol=5e-3)
    np.testing.assert_allclose(res.ft_force_offset[0], F_OFF, atol=5e-3)
    np.testing.assert_allclose(res.ft_moment_offset[0], M_OFF, atol=5e-3)
    ex = res.extra
    cols, sigma, lam, V = ex["free_columns"], ex["sigma"], ex["eigenvalues"], ex["eigenvectors"]
    th0 = ex["theta_prior"]
    z_true = (_theta_true(res, true) - th0)[cols] / sigma[cols]
    z_hat = (ex["theta"] - th0)[cols] / sigma[cols]
    ident = lam >= 100.0  # the identifiable combinations (rank_threshold)
    strong = lam > 1e8
    assert ident.sum() == res.rank and strong.sum() > 20
    err = np.abs(V.T @ (z_hat - z_true))  # in units of the prior's uncertainty
    assert err[ident].max() < 5e-3, err[ident].max()
    assert err[strong].max() < 1e-3, err[strong].max()
    # the nominal model is far off in the same directions
    assert np.abs(V[:, ident].T @ z_true).max() > 0.3
    assert res.unidentifiable, "a random floating tree has unidentifiable combinations"
    assert res.rank + len(res.unidentifiable) == cols.size


def test_identified_model_predicts_held_out_trajectory(tmp_path: Path) -> None:
    """The identified parameters predict the impulses of another trajectory of the true robot
    (noise-free) ≥ 1000× better than the URDF prior."""
    nominal, true, log = _synthetic(tmp_path, 6, duration=2.0)
    res = _calibrate(nominal, [log])
    _, _, log2 = _synthetic(tmp_path, 6, duration=1.0, motion_seed=99)
    ws = window_system(
        nominal,
        log2.time,
        log2.q,
        log2.dq,
        log2.base_quaternion,
        log2.base_angular_velocity,
        log2.base_linear_velocity,
        log2.tau_motor,
        log2.ft_frames,
        log2.ft_force,
        log2.ft_moment,
        window=0.05,
        torque_hold="previous",
        wrench_hold="trapezoid",
        velocity_scale=VSCALE,
    )
    W = np.concatenate([ws.W_inertia, ws.W_friction, ws.W_offset, ws.drive], axis=2)
    truth = W @ _theta_true(res, true)
    np.testing.assert_allclose(truth, ws.y, atol=1e-4 * np.abs(ws.y).max())  # the data are exact
    err_hat = np.sqrt(np.mean((W @ res.extra["theta"] - ws.y) ** 2))
    err_nom = np.sqrt(np.mean((W @ res.extra["theta_prior"] - ws.y) ** 2))
    assert err_hat < 1e-3 * err_nom, (err_hat, err_nom)


def test_consistency_holds_with_noise_and_little_data(tmp_path: Path) -> None:
    """Noisy, short data push the least-squares estimate out of the consistent set: the
    log-Cholesky step brings every body back (m > 0, Ī_c ≻ 0, triangle inequalities)."""
    nominal, _, log = _synthetic(tmp_path, 7, duration=1.0)
    rng = np.random.default_rng(0)
    noisy = SimpleNamespace(**vars(log))
    noisy.dq = log.dq + rng.normal(0, 0.05, log.dq.shape)
    noisy.tau_motor = log.tau_motor + rng.normal(0, 1.0, log.tau_motor.shape)
    noisy.base_linear_velocity = log.base_linear_velocity + rng.normal(0, 0.05, (len(log.time), 3))
    res = _calibrate(nominal, [noisy], rank_threshold=1e-3, outlier_threshold=1e9)
    assert res.consistency_step
    assert is_physically_consistent(res.params).all()
    assert np.all(res.viscous >= 0) and np.all(res.coulomb >= 0)


def test_outlier_contact_dropped(tmp_path: Path) -> None:
    """An unknown 20 N push during the "contact-free" log is detected, dropped and reported,
    and the fit stays right."""
    nominal, _, log = _synthetic(tmp_path, 8, duration=3.0, contact=(1.2, 1.5))
    res = _calibrate(nominal, [log])
    assert len(res.dropped) == 1
    d = res.dropped[0]
    assert d.start <= 1.2 + 1e-9 and d.stop >= 1.5 - 1e-9 and d.stop - d.start < 0.6
    assert res.windows_used < res.windows_total
    np.testing.assert_allclose(res.viscous, VISC, atol=5e-3)
    np.testing.assert_allclose(res.ft_force_offset[0], F_OFF, atol=5e-3)


# ---------------------------------------------------------------------------- directory, CLI
def _talos_log(duration: float = 3.0, noise: str = "none") -> dict:  # type: ignore[type-arg]
    from contact_residuals.sim import Simulator
    from contact_residuals.sim.motion import whole_body_motion
    from contact_residuals.sim.scenario import parse_scenario

    doc = {
        "robot": "talos",
        "duration": duration,
        "noise": {"profile": noise},
        "model_error": {
            "seed": 3,
            "mass": 0.1,
            "com": 0.01,
            "inertia": 0.1,
            "viscous": 0.5,
            "coulomb": 0.3,
            "ft_force_offset": 3.0,
            "ft_moment_offset": 0.2,
        },
    }
    sim = Simulator(parse_scenario(doc, name="calib-test"))
    sim.hook = whole_body_motion(sim.robot, sim.q_standing, seed=1, ramp=0.5)
    return sim.run()


@pytest.fixture(scope="module")
def talos_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from contact_residuals.io.log import write_log

    p = tmp_path_factory.mktemp("talos") / "cal.npz"
    write_log(p, _talos_log())
    return p


def test_written_directory_reads_back_with_same_residuals(talos_log: Path, tmp_path: Path) -> None:
    """robot.urdf + calibration.toml written and read back (load_robot(CAL_DIR)) give the
    residuals of the in-memory calibrated model; observers use friction and F/T offsets;
    mesh paths resolve outside the package; the residual floor drops (MuJoCo truth)."""
    from contact_residuals.io.log import read_log

    nominal = cr.load_robot("talos")
    log = read_log(talos_log, nominal)
    res = calibrate(nominal, [log], torque_hold="previous")
    out = write_calibration(res, tmp_path / "cal")
    back = cr.load_robot(str(out))
    mem = res.calibrated_robot()
    assert back.name == "talos" and back.feet == nominal.feet and back.calibration is not None
    np.testing.assert_allclose(back.calibration.viscous, res.viscous, rtol=1e-12)
    np.testing.assert_allclose(
        back.calibration.ft_offsets["left_sole_link"][0], res.ft_force_offset[0]
    )
    np.testing.assert_allclose(back.mass, mem.mass, rtol=1e-12)
    np.testing.assert_allclose(back.inertia, mem.inertia, atol=1e-12)
    np.testing.assert_allclose(
        np.asarray(back.pinocchio_model.damping)[6:], res.viscous, atol=1e-12
    )
    meshes = [g for g in back.collision if g.kind == "mesh"]
    assert meshes and all(Path(g.mesh_path).is_file() for g in meshes)

    def resid(robot: cr.RobotModel) -> np.ndarray:
        obs = cr.ResidualObserver(robot, log.dt, ft_frames=log.ft_frames, torque_hold="previous")
        return run_on_log(obs, log)

    r_back, r_mem, r_nom = resid(back), resid(mem), resid(nominal)
    np.testing.assert_allclose(r_back, r_mem, atol=1e-9)
    sel = log.time > 0.3
    assert np.sqrt(np.mean(r_back[sel] ** 2)) < 0.2 * np.sqrt(np.mean(r_nom[sel] ** 2))
    # the single-sample update path subtracts the offsets too
    obs = cr.ResidualObserver(back, log.dt, ft_frames=log.ft_frames, torque_hold="previous")
    for k in range(50):
        w = (log.ft_force[k], log.ft_moment[k])
        out_k = obs.update(log.state(k), log.tau_motor[k], w, t=log.time[k])
    np.testing.assert_allclose(out_k.r_int, r_back[49, : back.n], atol=1e-9)
    oc = cr.ClassicalResidualObserver(back, log.dt, ft_frames=log.ft_frames)
    assert oc.friction is not None and oc.sensors.has_offsets


def test_cli_calibrate_and_estimate(
    talos_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cal"
    assert main(["calibrate", str(talos_log), "--robot", "talos", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "identifiable" in text and (out / "robot.urdf").is_file()
    toml = (out / "calibration.toml").read_text()
    assert "[[ft_sensor]]" in toml and "[fit.residual_floor]" in toml and "unidentifiable" in toml
    est = tmp_path / "est.npz"
    argv = ["estimate", str(talos_log), "--robot", str(out), "--out", str(est), "--no-classical"]
    assert main(argv) == 0 and est.is_file()
    # user errors: one line, exit 2, nothing written
    f = tmp_path / "afile"
    f.write_text("x")
    assert main(["calibrate", str(talos_log), "--robot", "talos", "--out", str(f)]) == 2
    assert f.read_text() == "x"
    missing = tmp_path / "missing.npz"
    assert main(["calibrate", str(missing), "--robot", "talos", "--out", str(tmp_path / "c2")]) == 2
    assert not (tmp_path / "c2").exists()
    bad = tmp_path / "bad"
    bad.mkdir()
    argv = ["estimate", str(talos_log), "--robot", str(bad), "--out", str(tmp_path / "e.npz")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "not a calibrated robot directory" in err and "Traceback" not in err


# ---------------------------------------------------------------------------- sim model error
def test_sim_model_error_options() -> None:
    """[model_error] is validated, seeded and keeps every link physically consistent."""
    from contact_residuals.sim.mjmodel import urdf_inertials
    from contact_residuals.sim.model_error import ModelError, perturb_inertials
    from contact_residuals.sim.scenario import parse_scenario

    with pytest.raises(cr.ContactResidualsError, match="model_error"):
        parse_scenario({"robot": "talos", "duration": 1.0, "model_error": {"masss": 0.1}})
    with pytest.raises(cr.ContactResidualsError, match="below 1"):
        parse_scenario({"robot": "talos", "duration": 1.0, "model_error": {"mass": 1.5}})
    robot = cr.load_robot("talos")
    nom = urdf_inertials(robot)
    err = ModelError(seed=2, mass=0.1, com=0.01, inertia=0.1)
    a, b = perturb_inertials(nom, err), perturb_inertials(nom, err)
    for link, (m, c, I) in a.items():
        m0, c0, I0 = nom[link]
        assert m == b[link][0]
        if m0 > 0 and is_physically_consistent(params_from_inertia(np.array(m0), c0, I0)):
            assert abs(m / m0 - 1) <= 0.1 + 1e-12
            assert abs(np.linalg.norm(c - c0) - 0.01) < 1e-12
            assert is_physically_consistent(params_from_inertia(np.array(m), c, I))


def test_sim_true_robot_explains_its_log(talos_log: Path, tmp_path: Path) -> None:
    """MuJoCo's perturbed robot (inertials, friction, F/T offsets) is what the log's metadata
    says: with that model the contact-free residuals nearly vanish, with the URDF they don't."""
    import json

    from contact_residuals.io.log import read_log
    from contact_residuals.sim.model_error import true_robot_model

    nominal = cr.load_robot("talos")
    log = read_log(talos_log, nominal)
    meta = json.loads(str(log.extra["metadata"][()]))
    true = true_robot_model(nominal, meta, tmp_path)

    def rms(robot: cr.RobotModel) -> tuple[float, float]:
        obs = cr.ResidualObserver(robot, log.dt, ft_frames=log.ft_frames, torque_hold="previous")
        R = run_on_log(obs, log)[log.time > 0.3]
        return float(np.sqrt(np.mean(R[:, : robot.n] ** 2))), float(
            np.sqrt(np.mean(np.sum(R[:, -3:] ** 2, axis=1)))
        )

    (ri_t, fe_t), (ri_n, fe_n) = rms(true), rms(nominal)
    assert ri_t < 0.02 * ri_n and fe_t < 0.02 * fe_n, (ri_t, ri_n, fe_t, fe_n)


def test_log_without_base_state(tmp_path: Path) -> None:
    """An IMU-only log (no base_* keys): the CLI estimates the base state first, as estimate
    does; the library refuses non-finite base arrays with a one-line error naming the key."""
    from contact_residuals.io.log import log_from_dict, write_log
    from contact_residuals.sim import load_scenario
    from contact_residuals.sim import simulate as mj_simulate

    talos = cr.load_robot("talos")
    data = mj_simulate(load_scenario("talos-imu-standing").with_(duration=1.5), robot=talos)
    log = log_from_dict(data, talos)
    assert not log.base_given
    with pytest.raises(cr.ContactResidualsError, match="base_quaternion is not finite"):
        calibrate(talos, [log], torque_hold="previous")
    write_log(tmp_path / "imu.npz", data)
    out = tmp_path / "cal"
    assert (
        main(["calibrate", str(tmp_path / "imu.npz"), "--robot", "talos", "--out", str(out)]) == 0
    )
    assert "nan" not in (out / "calibration.toml").read_text().lower()


def test_cli_calibrate_reads_every_log_format(
    talos_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """calibrate takes what estimate takes, several at once: a CSV log and a bag (its topic
    mapping with --map) give the calibration of the npz log twice."""
    from bag_helpers import write_bag
    from test_io_bags import mapping_file

    from contact_residuals.io.csv_log import write_csv
    from contact_residuals.io.log import read_log

    robot = cr.load_robot("talos")
    csv = tmp_path / "log.csv"
    write_csv(csv, read_log(talos_log, robot))
    with np.load(talos_log) as f:
        data = {k: f[k] for k in f.files}
    bag = tmp_path / "log_bag"
    mp = mapping_file(tmp_path, write_bag(bag, data, extra_joint=None))
    out = tmp_path / "cal"
    argv = [
        "calibrate",
        str(csv),
        str(bag),
        "--map",
        str(mp),
        "--robot",
        "talos",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    assert "on 2 log(s)" in capsys.readouterr().out
