"""Negligible inertia inconsistencies (issue 26): the nearest consistent inertia, its effect on
the joint-space inertia, and the residuals of a robot whose URDF carries such placeholders.

References independent of the code under test: the variational inequality of a projection
onto a convex set with consistent inertias of random point-mass clouds; Pinocchio's own URDF
parser on a URDF with the projected numbers written in (for the merged body inertias and,
through its CRBA, for the effect); an independent simulation (Pinocchio aba + RK4, pinsim)
of the inertias as written.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from pinsim import simulate
from random_trees import random_tree_urdf

import contact_residuals as cr
from contact_residuals.dynamics.inertia_consistency import (
    NEGLIGIBLE_EFFECT,
    effect_configurations,
    nearest_consistent_inertia,
)
from contact_residuals.dynamics.robot_files import example_robot_data_dir
from contact_residuals.dynamics.spatial import spatial_inertia
from contact_residuals.dynamics.validation import ModelWarning, check_inertia
from contact_residuals.observers.batch import run_observers
from contact_residuals.observers.noise import STANDARD_PROFILE
from contact_residuals.observers.residual import ResidualObserver

ERD = example_robot_data_dir()


def _rotation(rng: np.random.Generator) -> np.ndarray:
    Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q @ np.diag(np.sign(np.diag(R)))
    return Q if np.linalg.det(Q) > 0 else -Q


def _point_cloud_inertia(rng: np.random.Generator) -> np.ndarray:
    """A consistent inertia about the CoM: random point masses (independent of the theory)."""
    m = rng.uniform(0.1, 2.0, 6)
    x = rng.normal(size=(6, 3)) * rng.uniform(0.01, 0.5, 3)
    x -= (m[:, None] * x).sum(0) / m.sum()
    return sum(
        (mi * (xi @ xi * np.eye(3) - np.outer(xi, xi)) for mi, xi in zip(m, x, strict=True)),
        np.zeros((3, 3)),
    )


def test_nearest_consistent_inertia_is_the_projection() -> None:
    rng = np.random.default_rng(26)
    for _ in range(300):
        R = _rotation(rng)
        lam = rng.uniform(-0.2, 1.0, 3) * 10.0 ** rng.uniform(-6, 0)
        I = R @ np.diag(lam) @ R.T
        P = nearest_consistent_inertia(1.0, I)
        assert check_inertia(1.0, P, "p") == []  # consistent
        assert np.allclose(P, P.T, atol=0)
        assert np.allclose(nearest_consistent_inertia(1.0, P), P, rtol=1e-9, atol=1e-15)
        scale = np.abs(lam).max()
        for _ in range(20):  # <I - P, C - P> <= 0 for every consistent C: P is the nearest
            C = _point_cloud_inertia(rng) * scale * rng.uniform(0.01, 100)
            assert np.sum((I - P) * (C - P)) <= 1e-9 * scale * max(scale, np.abs(C).max())
        if check_inertia(1.0, I, "i") == []:  # already consistent: unchanged
            assert np.allclose(P, I, rtol=1e-9, atol=1e-12 * scale)
    assert np.array_equal(nearest_consistent_inertia(0.0, np.eye(3)), np.zeros((3, 3)))
    # the 1e-6 kg placeholder 'base' of Go1 / B1: six entries of 1e-6 kg m^2
    P = nearest_consistent_inertia(1e-6, np.full((3, 3), 1e-6))
    assert np.allclose(np.linalg.eigvalsh(P), [1e-6, 1e-6, 2e-6], rtol=1e-9, atol=1e-18)


def _inertia_element(I: np.ndarray) -> str:
    keys = {"ixx": (0, 0), "ixy": (0, 1), "ixz": (0, 2), "iyy": (1, 1), "iyz": (1, 2)}
    keys["izz"] = (2, 2)
    return "<inertia " + " ".join(f'{k}="{float(I[ij])!r}"' for k, ij in keys.items()) + "/>"


def _inconsistent_tree(rng: np.random.Generator, scale: float) -> tuple[str, str, np.ndarray]:
    """A random tree whose link 'fixed0' (merged into its parent) has an inertia breaking the
    triangle inequality (0.2, 0.3, 0.9)·scale in a rotated inertial frame; also 'fixed1'
    has an inertia without mass."""
    text = random_tree_urdf(rng, 6)
    R = _rotation(rng)
    I = R @ np.diag([0.2, 0.3, 0.9]) @ R.T * scale
    rpy = "0.3 -0.7 1.9"
    inertial = (
        f'<inertial><origin xyz="0.01 -0.02 0.03" rpy="{rpy}"/><mass value="0.1"/>'
        f"{_inertia_element(I)}</inertial>"
    )
    text = re.sub(r'(<link name="fixed0">)<inertial>.*?</inertial>', rf"\1{inertial}", text)
    massless = (
        '<inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0"/>'
        f'<inertia ixx="{scale}" ixy="0" ixz="0" iyy="{scale}" iyz="0" izz="{scale}"/></inertial>'
    )
    text = re.sub(r'(<link name="fixed1">)<inertial>.*?</inertial>', rf"\1{massless}", text)
    return text, inertial, I


def _crba(pm: pin.Model, q: np.ndarray) -> np.ndarray:
    M = pin.crba(pm, pm.createData(), q)
    return np.triu(M) + np.triu(M, 1).T


@pytest.mark.parametrize(("seed", "floating"), [(0, True), (1, True), (2, False), (3, False)])
def test_projection_and_effect_against_pinocchio(seed: int, floating: bool, tmp_path: Path) -> None:
    rng = np.random.default_rng(seed)
    text, inertial, I = _inconsistent_tree(rng, 1e-5)
    path = tmp_path / "tree.urdf"
    path.write_text(text)
    with pytest.warns(ModelWarning, match="projected the inertia of 2 links") as rec:
        robot = cr.RobotModel.from_urdf(path, floating=floating)
    assert len(rec) == 1 and "'fixed0'" in str(rec[0].message) and "'fixed1'" in str(rec[0].message)
    assert {c.link for c in robot.projected_inertias} == {"fixed0", "fixed1"}
    assert len(robot.validation_warnings) == 2
    assert all("negligible, projected" in w for w in robot.validation_warnings)
    # Pinocchio on the URDF with the projected numbers written in (its own merge of fixed links)
    P = nearest_consistent_inertia(0.1, I)
    fixed = inertial.split("<inertia ")[0] + f"{_inertia_element(P)}</inertial>"
    text_ref = text.replace(inertial, fixed)
    zero = _inertia_element(np.zeros((3, 3)))
    text_ref = re.sub(
        r'(<link name="fixed1"><inertial>.*?)<inertia [^>]*/>', rf"\1{zero}", text_ref
    )
    root = (pin.JointModelFreeFlyer(),) if floating else ()
    pm_ref = pin.buildModelFromXML(text_ref, *root)
    pm_written = pin.buildModelFromXML(text, *root)
    for b in range(robot.nbodies):
        Y = pm_ref.inertias[b + 1 if floating else b]
        ref = spatial_inertia(float(Y.mass), np.array(Y.lever), np.array(Y.inertia))
        assert np.allclose(robot.inertia[b], ref, rtol=1e-9, atol=1e-14)
    # the effect: the largest relative change of the kinetic energy, from Pinocchio's CRBA
    worst = 0.0
    for q in effect_configurations(pm_written):
        M_ref = _crba(pm_ref, q)
        dM = _crba(pm_written, q) - M_ref
        L = np.linalg.cholesky(M_ref)
        W = np.linalg.inv(L)
        worst = max(worst, float(np.abs(np.linalg.eigvalsh(W @ dM @ W.T)).max()))
    combined = re.search(r"changed by at most ([0-9.e+-]+),", str(rec[0].message))
    assert combined is not None
    assert float(combined.group(1)) == pytest.approx(worst, rel=0.06)  # printed to 2 digits
    assert 0 < worst <= NEGLIGIBLE_EFFECT


def test_the_bound_separates_negligible_from_wrong(tmp_path: Path) -> None:
    """The same inconsistency, scaled: accepted while its effect is <= 1 %, then the error of
    today (naming the link and its moments)."""
    results = {}
    for scale in (1e-4, 1e-3, 1e-2, 1e-1):
        text, _, _ = _inconsistent_tree(np.random.default_rng(5), scale)
        text = re.sub(r'(<link name="fixed1"><inertial>.*?<mass value=")0"', r'\g<1>1"', text)
        path = tmp_path / f"tree{scale}.urdf"
        path.write_text(text)
        try:
            with warnings.catch_warnings(record=True) as rec:
                warnings.simplefilter("always")
                robot = cr.RobotModel.from_urdf(path)
            (c,) = robot.projected_inertias
            assert c.effect <= NEGLIGIBLE_EFFECT and len(rec) == 1
            results[scale] = "accepted"
        except cr.ContactResidualsError as exc:
            msg = str(exc)
            assert "link 'fixed0': inertia violates the triangle inequality" in msg
            assert "--allow-inconsistent-inertia" in msg and "\n" not in msg
            results[scale] = "refused"
            with pytest.warns(ModelWarning, match="kept 1 inconsistency"):
                kept = cr.RobotModel.from_urdf(path, allow_inconsistent=True)
            assert kept.projected_inertias == ()
    assert results[1e-4] == "accepted" and results[1e-1] == "refused", results
    assert list(results.values()) == sorted(results.values()), results  # one crossing


@pytest.fixture(scope="module")
def anymal() -> tuple[cr.RobotModel, cr.RobotModel]:
    """ANYmal C as loaded (5 placeholders projected) and with its inertias as written."""
    path = ERD / "anymal_c_simple_description/urdf/anymal.urdf"
    with pytest.warns(ModelWarning):
        robot = cr.RobotModel.from_urdf(path)
    pm = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())  # Pinocchio, as written
    inertia = np.stack(
        [
            spatial_inertia(float(Y.mass), np.array(Y.lever), np.array(Y.inertia))
            for Y in list(pm.inertias)[1:]
        ]
    )
    icom = np.stack([np.array(Y.inertia) for Y in list(pm.inertias)[1:]])
    written = replace(robot, inertia=inertia, inertia_com=icom, _pin_model=pm)
    assert np.abs(written.inertia - robot.inertia).max() > 1e-4  # hatch: 1e-3 kg m^2
    return robot, written


def test_residuals_do_not_change_beyond_noise(anymal: tuple[cr.RobotModel, cr.RobotModel]) -> None:
    """ANYmal C flying, tumbling at 1 rad/s with its legs swinging (up to 3 rad/s,
    360 rad/s^2), simulated with the inertias as written: the residuals of the projected model
    differ from those of the model as written by less than half of what the standard joint
    noise (q 1e-4 rad, dq 1e-3 rad/s, tau 0.05 N m per sample) makes of them, on every
    channel."""
    robot, written = anymal
    n = robot.n
    rng = np.random.default_rng(3)

    def torque(t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        return 5 * np.sin(12 * t + np.arange(n)) - 40 * q[7:] - 1.0 * v[6:]

    v0 = np.zeros(written.pinocchio_model.nv)
    v0[3:6] = np.array([1.5, -1.0, 2.0]) / 2.7  # the base's rotational inertia matters
    log = simulate(written, 0.4, torque=torque, v0=v0)

    def residuals(model: cr.RobotModel, noisy: bool = False) -> np.ndarray:
        obs = ResidualObserver(model, 1e-3, 50.0, 50.0, ft_frames=(), torque_hold="previous")
        empty = np.zeros((len(log.time), 0, 3))
        q, dq, tau = log.q, log.dq, log.tau
        if noisy:
            q, dq, tau = (x + rng.normal(scale=STANDARD_PROFILE[k], size=x.shape)
                          for x, k in ((q, "q"), (dq, "dq"), (tau, "tau_motor")))  # fmt: skip
        return run_observers(obs, log.time, q, dq, log.quat, log.w0, log.vl0, tau, empty, empty)

    R_written = residuals(written)
    R_projected = residuals(robot)
    change = np.abs(R_projected - R_written).max(axis=0)
    noise = (residuals(robot, noisy=True) - R_projected)[len(log.time) // 4 :].std(axis=0)
    assert np.abs(log.dq).max() > 2.5  # the legs do move
    assert np.all(change < 0.5 * noise), (change / noise).round(3)
    assert change.max() > 0  # the models do differ
