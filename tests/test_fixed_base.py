"""Fixed-base robots (issue 23): loading, the O(n) eq. 7 terms against Pinocchio, the
observer, detection and localization on simulated Panda / UR10 pushes, the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from contact_residuals.cli import main
from contact_residuals.contacts.localizer import contact_localizer
from contact_residuals.contacts.sampling import sample_surface_contacts
from contact_residuals.dynamics.floating_base import floating_base_terms
from contact_residuals.dynamics.model import load_robot
from contact_residuals.dynamics.momentum import WORK_COLUMNS, fixed_base_momentum_kernel
from contact_residuals.dynamics.robot_files import robot_urdf_path
from contact_residuals.dynamics.state import RobotState
from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.log import log_from_dict, write_log
from contact_residuals.pipeline.estimation import estimate_log
from contact_residuals.sim.scenario import parse_scenario
from contact_residuals.sim.simulator import simulate
from tests.random_trees import random_tree

IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


def _terms(robot, q, dq):  # type: ignore[no-untyped-def]
    n = robot.n
    work, out = np.zeros((n + 1, WORK_COLUMNS)), np.zeros(3 * n + 18)
    no = np.zeros((0, 3))
    fixed_base_momentum_kernel(
        robot.tree_int, robot.tree_float, q, dq, np.zeros(3), np.zeros(3), IDENTITY,
        np.zeros(0, dtype=np.int64), np.zeros((0, 36)), no, no, work, out,
    )  # fmt: skip
    return out[:n], out[n : 2 * n]


def _check_against_pinocchio(robot, rng, trials: int = 4) -> None:  # type: ignore[no-untyped-def]
    pm = robot.pinocchio_model
    pd = pm.createData()
    for _ in range(trials):
        q, dq = rng.uniform(-1.5, 1.5, robot.n), rng.normal(0.0, 1.0, robot.n)
        qp, vp = robot.pinocchio_configuration(
            RobotState(q, dq, IDENTITY, np.zeros(3), np.zeros(3))
        )
        M = pin.crba(pm, pd, qp)
        M = np.triu(M) + np.triu(M, 1).T
        C = pin.computeCoriolisMatrix(pm, pd, qp, vp)
        g = pin.computeGeneralizedGravity(pm, pd, qp)
        p, beta = _terms(robot, q, dq)
        scale = 1.0 + np.abs(g).max()
        np.testing.assert_allclose(p, M @ vp, atol=1e-10 * (1 + np.abs(M @ vp).max()))
        np.testing.assert_allclose(beta, C.T @ vp - g, atol=1e-10 * scale)


@pytest.mark.parametrize("name", ["panda", "ur10"])
def test_fixed_base_terms_vs_pinocchio(name: str) -> None:
    robot = load_robot(name)
    assert not robot.floating
    _check_against_pinocchio(robot, np.random.default_rng(3))


def test_fixed_base_terms_random_trees(tmp_path: Path) -> None:
    for seed in range(4):
        robot = random_tree(tmp_path, seed, floating=False)
        _check_against_pinocchio(robot, np.random.default_rng(seed), trials=2)


def test_loading_fixed_and_floating() -> None:
    panda = str(robot_urdf_path("panda"))
    assert load_robot(panda).floating  # a URDF whose root is a link: floating by default
    assert not load_robot(panda, fixed_base=True).floating
    assert not load_robot(str(robot_urdf_path("ur10"))).floating  # fixed to world
    terms = floating_base_terms(load_robot("panda"), RobotState.zero(9))
    assert np.all(terms.FT_I0c_inv == 0.0)  # the mount: J_fb = J_0


def _push_scenario(robot_name: str, link: str, point, force, gain_duration: float = 2.0):  # type: ignore[no-untyped-def]
    return parse_scenario(
        {
            "robot": robot_name,
            "duration": gain_duration,
            "dt": 1e-3,
            "forces": [
                {
                    "link": link,
                    "point": [float(x) for x in point],
                    "profile": "poly",
                    "peak": [float(x) for x in force],
                    "t0": 0.6,
                    "t1": 1.1,
                    "t2": 1.6,
                }
            ],
        }
    )


def _surface_push(robot, body: int, seed: int):  # type: ignore[no-untyped-def]
    loc = contact_localizer(robot)
    q = robot.reference_posture() if robot.srdf_path else np.array([0, -1.2, 1.4, -1.0, -1.4, 0.3])
    posed = loc.pose_arrays(q, IDENTITY, None)
    (c,) = sample_surface_contacts(
        loc, posed, np.random.default_rng(seed), 1, force_range=(15.0, 25.0), bodies=[body]
    )
    return c


@pytest.mark.parametrize(
    ("name", "body", "posture"),
    [("panda", 7, None), ("ur10", 5, {"shoulder_lift_joint": -1.2, "elbow_joint": 1.4})],
)
def test_simulated_push_residual_force_detection_localization(name, body, posture) -> None:  # type: ignore[no-untyped-def]
    robot = load_robot(name)
    c = _surface_push(robot, body, seed=body)
    sc = _push_scenario(name, c.link, c.point_link, c.force_base)
    if posture is not None:
        sc = sc.with_(posture=posture)
    raw = simulate(sc)
    assert not any(k.startswith("base_") or k.startswith("imu_") for k in raw)
    log = log_from_dict(raw, robot)
    est = estimate_log(robot, log, gain_internal=1000.0, localize=True)
    assert est["r_classical"].shape == (len(log), robot.n)
    assert np.all(np.isnan(est["r_ext_force"]))
    tr = log.truth["truth_tau_int"]
    big = np.linalg.norm(tr, axis=1) > 0.5 * np.linalg.norm(tr, axis=1).max()
    err = np.linalg.norm(est["r_int"][big] - tr[big]) / np.linalg.norm(tr[big])
    assert err < 0.01, err
    # eq. 15 at the known point: f = (J_pᵀ)⁺ r
    k = int(np.argmax(np.linalg.norm(tr, axis=1)))
    st = log.state(k)
    terms = floating_base_terms(robot, st)
    fr = robot.frame(c.link)
    from contact_residuals.contacts.localizer import contact_localizer as cl

    posed = cl(robot).pose_arrays(st.q, IDENTITY, None)
    p = posed.body_p[fr.body] + posed.body_R[fr.body] @ (
        fr.body_p_frame + fr.body_R_frame @ c.point_link
    )
    JT = terms.point_jacobian_transpose(fr.body, p)
    f = np.linalg.lstsq(JT, est["r_int"][k], rcond=None)[0]
    f_true = log.truth["truth_contact_forces_world"][k, 0]
    assert np.linalg.norm(f - f_true) < 0.01 * np.linalg.norm(f_true)
    # the estimate's own force at its localized point (from r alone, the mount takes r_ext),
    # from residuals averaged over the localizer's 0.15 s window: against the truth's average
    f_est = est["contact_force_world"][k]
    f_avg = log.truth["truth_contact_forces_world"][k - 150 : k + 1, 0].mean(axis=0)
    assert np.linalg.norm(f_est - f_avg) < 0.02 * np.linalg.norm(f_avg), (f_est, f_avg)
    # detection: nothing before the push, the push detected
    det = est["contact_detected"]
    assert not det[:550].any()
    assert det[big].mean() > 0.95
    # localization on the meshes within 3 cm, on the pushed link
    errs = [
        np.linalg.norm(est["contact_point_world"][i] - _true_point(robot, log, i, c))
        for i in np.flatnonzero(big)[::20]
    ]
    assert np.median(errs) < 0.03, errs
    assert set(est["contact_link"][big]) == {c.link}


def _true_point(robot, log, k, c):  # type: ignore[no-untyped-def]
    posed = contact_localizer(robot).pose_arrays(log.q[k], IDENTITY, None)
    fr = robot.frame(c.link)
    return posed.body_p[fr.body] + posed.body_R[fr.body] @ (
        fr.body_p_frame + fr.body_R_frame @ c.point_link
    )


def test_kalman_observer_standard_noise() -> None:
    """The Kalman observer and the noise model on a fixed base: no false detection before
    the push, the push detected and localized, the smoother runs."""
    robot = load_robot("panda")
    c = _surface_push(robot, 6, seed=2)
    sc = _push_scenario("panda", c.link, c.point_link, c.force_base * 1.5)
    sc = sc.with_(noise=sc.noise.standard())
    log = log_from_dict(simulate(sc), robot)
    tr = log.truth["truth_tau_int"]
    big = np.linalg.norm(tr, axis=1) > 0.5 * np.linalg.norm(tr, axis=1).max()
    for observer in ("kalman", "kalman-steady"):
        est = estimate_log(robot, log, observer=observer, noise="standard", localize=True)
        meta = json.loads(str(est["metadata"][()]))
        assert meta["base"] == "fixed" and meta["observer"] == observer
        det = est["contact_detected"]
        assert not det[:550].any()
        assert det[big].mean() > 0.95
        err = np.linalg.norm(est["r_int"][big] - tr[big]) / np.linalg.norm(tr[big])
        assert err < 0.05, (observer, err)
        errs = [
            np.linalg.norm(est["contact_point_world"][i] - _true_point(robot, log, i, c))
            for i in np.flatnonzero(big)[::20]
        ]
        assert np.median(errs) < 0.03, (observer, errs)
        assert est["residual_noise_std"].shape == (robot.n + 6,)
    sm = estimate_log(robot, log, smooth=True, noise="standard")
    assert np.all(np.isnan(sm["r_ext_force"])) and np.all(np.isfinite(sm["r_int"]))


def test_cli_simulate_estimate_and_bad_input(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    robot = load_robot("panda")
    c = _surface_push(robot, 7, seed=1)
    scen = tmp_path / "push.toml"
    p, f = c.point_link, c.force_base
    scen.write_text(
        f'robot = "panda"\nduration = 1.5\n[[forces]]\nlink = "{c.link}"\n'
        f'point = [{p[0]}, {p[1]}, {p[2]}]\nprofile = "poly"\npeak = [{f[0]}, {f[1]}, {f[2]}]\n'
        "t0 = 0.5\nt1 = 0.8\nt2 = 1.1\n"
    )
    log, out = tmp_path / "log.npz", tmp_path / "est.npz"
    assert main(["simulate", str(scen), "--out", str(log)]) == 0
    rc = main(["estimate", str(log), "--robot", "panda", "--out", str(out), "--localize"])
    assert rc == 0
    est = np.load(out)
    assert est["contact_detected"].any() and np.isnan(est["r_ext_force"]).all()
    capsys.readouterr()
    # a fixed-base log given to a floating robot; --base-state imu on a fixed robot
    rc = main(
        [
            "estimate",
            str(log),
            "--robot",
            str(robot_urdf_path("panda")),
            "--out",
            str(tmp_path / "x.npz"),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and len(err.splitlines()) == 1 and "floating-base" in err
    rc = main(
        [
            "estimate",
            str(log),
            "--robot",
            "panda",
            "--base-state",
            "imu",
            "--out",
            str(tmp_path / "y.npz"),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and len(err.splitlines()) == 1 and "fixed-base" in err
    assert not (tmp_path / "x.npz").exists() and not (tmp_path / "y.npz").exists()
    # --fixed-base mounts a URDF whose root is a link
    rc = main(
        [
            "estimate",
            str(log),
            "--robot",
            str(robot_urdf_path("panda")),
            "--fixed-base",
            "--out",
            str(tmp_path / "z.npz"),
        ]
    )
    assert rc == 0
    assert main(["inspect", "--robot", "panda"]) == 0
    assert "fixed base" in capsys.readouterr().out


def test_write_fixed_log_roundtrip(tmp_path: Path) -> None:
    T, n = 5, 9
    data = {
        "time": np.arange(T) * 1e-3,
        "joint_names": np.array(load_robot("panda").joint_names),
        "q": np.zeros((T, n)),
        "dq": np.zeros((T, n)),
        "tau_motor": np.zeros((T, n)),
        "ft_frames": np.zeros(0, dtype="<U1"),
        "ft_force": np.zeros((T, 0, 3)),
        "ft_moment": np.zeros((T, 0, 3)),
    }
    path = write_log(tmp_path / "a.npz", data)
    assert "base_quaternion" not in np.load(path)
    with pytest.raises(ContactResidualsError, match="floating-base"):
        log_from_dict(data, load_robot("talos"))
