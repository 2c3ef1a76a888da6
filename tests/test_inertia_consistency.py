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
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from pinsim import PinLog, simulate
from random_trees import random_tree_urdf

import contact_residuals as cr
from contact_residuals.dynamics import inertia_consistency
from contact_residuals.dynamics.inertia_consistency import (
    MOTION_ANGULAR_ACCELERATION,
    MOTION_ANGULAR_VELOCITY,
    NEGLIGIBLE_EFFECT,
    NEGLIGIBLE_TORQUE,
    effect_configurations,
    inertia_corrections,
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


def _projected_urdf(text: str, inertial: str, I: np.ndarray) -> str:
    """``_inconsistent_tree``'s URDF with the projected inertias written in."""
    P = nearest_consistent_inertia(0.1, I)
    text = text.replace(
        inertial, inertial.split("<inertia ")[0] + f"{_inertia_element(P)}</inertial>"
    )
    zero = _inertia_element(np.zeros((3, 3)))
    return re.sub(r'(<link name="fixed1"><inertial>.*?)<inertia [^>]*/>', rf"\1{zero}", text)


def _crba(pm: pin.Model, q: np.ndarray) -> np.ndarray:
    M = pin.crba(pm, pm.createData(), q)
    return np.triu(M) + np.triu(M, 1).T


@pytest.mark.parametrize(("seed", "floating"), [(0, True), (1, True), (2, False), (3, False)])
def test_projection_and_effect_against_pinocchio(
    seed: int, floating: bool, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The relative arm (the torque arm switched off): merged inertias and δ vs Pinocchio."""
    monkeypatch.setattr(inertia_consistency, "NEGLIGIBLE_TORQUE", 0.0)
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
    assert all(c.arm == "energy" for c in robot.projected_inertias)
    # Pinocchio on the URDF with the projected numbers written in (its own merge of fixed links)
    text_ref = _projected_urdf(text, inertial, I)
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
    combined = re.search(r"kinetic energy changed by at most ([0-9.e+-]+) ", str(rec[0].message))
    assert combined is not None
    assert float(combined.group(1)) == pytest.approx(worst, rel=0.06)  # printed to 2 digits
    assert 0 < worst <= NEGLIGIBLE_EFFECT


def test_the_bound_separates_negligible_from_wrong(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The relative arm alone: the same inconsistency, scaled, is accepted while its effect is
    <= 1 %, then the error of today (naming the link and its moments)."""
    monkeypatch.setattr(inertia_consistency, "NEGLIGIBLE_TORQUE", 0.0)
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


def _loaded_and_written(path: Path) -> tuple[cr.RobotModel, cr.RobotModel]:
    """The robot as loaded (negligible inconsistencies projected) and with its inertias as
    written (Pinocchio's parse)."""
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
    return robot, replace(robot, inertia=inertia, inertia_com=icom, _pin_model=pm)


def _residuals(
    model: cr.RobotModel, log: PinLog, rng: np.random.Generator | None = None
) -> np.ndarray:
    """The residuals (T, n + 6) of ``log``, with the standard joint noise if ``rng``."""
    obs = ResidualObserver(model, 1e-3, 50.0, 50.0, ft_frames=(), torque_hold="previous")
    empty = np.zeros((len(log.time), 0, 3))
    q, dq, tau = log.q, log.dq, log.tau
    if rng is not None:
        q, dq, tau = (x + rng.normal(scale=STANDARD_PROFILE[k], size=x.shape)
                      for x, k in ((q, "q"), (dq, "dq"), (tau, "tau_motor")))  # fmt: skip
    return run_observers(obs, log.time, q, dq, log.quat, log.w0, log.vl0, tau, empty, empty)


@pytest.fixture(scope="module")
def anymal() -> tuple[cr.RobotModel, cr.RobotModel]:
    """ANYmal C as loaded (5 placeholders projected) and with its inertias as written."""
    robot, written = _loaded_and_written(ERD / "anymal_c_simple_description/urdf/anymal.urdf")
    assert np.abs(written.inertia - robot.inertia).max() > 1e-4  # hatch: 1e-3 kg m^2
    assert {c.arm for c in robot.projected_inertias} == {"energy"}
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

    R_written = _residuals(written, log)
    R_projected = _residuals(robot, log)
    change = np.abs(R_projected - R_written).max(axis=0)
    noise = (_residuals(robot, log, rng) - R_projected)[len(log.time) // 4 :].std(axis=0)
    assert np.abs(log.dq).max() > 2.5  # the legs do move
    assert np.all(change < 0.5 * noise), (change / noise).round(3)
    assert change.max() > 0  # the models do differ


def _bounded_motion(
    pm: pin.Model, rng: np.random.Generator, q: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Random (v, a) scaled so that every body's angular velocity is <= the motion bound and
    its angular acceleration too (α = J a + J̇ v scales like s² when v -> s v, a -> s² a)."""
    data = pm.createData()
    v, a = rng.normal(size=pm.nv), rng.normal(size=pm.nv) * rng.uniform(0, 10)
    pin.forwardKinematics(pm, data, q, v, a)
    w = max(np.linalg.norm(data.v[j].angular) for j in range(1, pm.njoints))
    dw = max(np.linalg.norm(data.a[j].angular) for j in range(1, pm.njoints))
    s = min(MOTION_ANGULAR_VELOCITY / w, np.sqrt(MOTION_ANGULAR_ACCELERATION / dw))
    return v * s, a * s**2


@pytest.mark.parametrize(("seed", "floating"), [(10, True), (11, False)])
def test_torque_bound_against_pinocchio_rnea(seed: int, floating: bool, tmp_path: Path) -> None:
    """The absolute arm's bound holds: Pinocchio's inverse dynamics of the URDF as written and
    of the URDF with the projected numbers written in differ by at most the combined bound
    printed, for random motions within the motion bound (and come within 2x of it)."""
    rng = np.random.default_rng(seed)
    text, inertial, I = _inconsistent_tree(rng, 1e-7)
    path = tmp_path / "tree.urdf"
    path.write_text(text)
    with pytest.warns(ModelWarning, match="joint torques changed by at most") as rec:
        robot = cr.RobotModel.from_urdf(path, floating=floating)
    assert len(rec) == 1
    assert [c.arm for c in robot.projected_inertias] == ["torque", "torque"]
    root = (pin.JointModelFreeFlyer(),) if floating else ()
    pm_written = pin.buildModelFromXML(text, *root)
    pm_ref = pin.buildModelFromXML(_projected_urdf(text, inertial, I), *root)
    xml = ET.fromstring(text)
    links = {"fixed0": "triangle", "fixed1": "no mass"}
    (c0, c1), _, _, combined = inertia_corrections(pm_written, xml, links)
    assert combined <= c0.torque + c1.torque + 1e-18 and combined <= NEGLIGIBLE_TORQUE
    worst = 0.0
    for q in effect_configurations(pm_written):
        for _ in range(40):
            v, a = _bounded_motion(pm_written, rng, q)
            d_tau = pin.rnea(pm_written, pm_written.createData(), q, v, a) - pin.rnea(
                pm_ref, pm_ref.createData(), q, v, a
            )
            worst = max(worst, float(np.abs(d_tau).max()))
    assert worst <= combined * (1 + 1e-9)
    assert worst > combined / 2, (worst, combined)


def test_the_torque_arm_at_its_boundary(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Principal moments (s, s, 3s) project onto (4, 4, 8)s/3: ΔI has eigenvalues ±s/3, so
    the bound is s/3 (ᾱ + ω̄²) (module docstring). With the relative arm switched off, such a
    link is accepted just below NEGLIGIBLE_TORQUE and refused just above; of two links at 0.6
    of it on a floating base (both hang from the base's rotation) only one is negligible."""
    monkeypatch.setattr(inertia_consistency, "NEGLIGIBLE_EFFECT", 0.0)
    s_edge = 3 * NEGLIGIBLE_TORQUE / (MOTION_ANGULAR_ACCELERATION + MOTION_ANGULAR_VELOCITY**2)
    rng = np.random.default_rng(7)
    base = random_tree_urdf(rng, 6)

    def with_moments(text: str, link: str, s: float) -> str:
        R = _rotation(rng)
        I = R @ np.diag([s, s, 3 * s]) @ R.T
        inertial = (
            '<inertial><origin xyz="0.01 0 0" rpy="0.2 0 -0.4"/><mass value="0.05"/>'
            f"{_inertia_element(I)}</inertial>"
        )
        return re.sub(rf'(<link name="{link}">)<inertial>.*?</inertial>', rf"\1{inertial}", text)

    for factor, accepted in ((0.999, True), (1.001, False)):
        path = tmp_path / f"edge{factor}.urdf"
        path.write_text(with_moments(base, "fixed0", factor * s_edge))
        if accepted:
            with pytest.warns(ModelWarning, match="accepted up to 0.005 N m") as rec:
                robot = cr.RobotModel.from_urdf(path)
            (c,) = robot.projected_inertias
            assert len(rec) == 1 and c.arm == "torque"
            assert c.torque == pytest.approx(factor * NEGLIGIBLE_TORQUE, rel=1e-9)
        else:
            with pytest.raises(cr.ContactResidualsError, match="link 'fixed0': inertia violates"):
                cr.RobotModel.from_urdf(path)
    path = tmp_path / "two.urdf"
    path.write_text(
        with_moments(with_moments(base, "fixed0", 0.6 * s_edge), "fixed1", 0.6 * s_edge)
    )
    with pytest.raises(cr.ContactResidualsError) as exc:
        cr.RobotModel.from_urdf(path)
    msg = str(exc.value)  # the error of today: both links, as written
    assert "'fixed0'" in msg and "'fixed1'" in msg and "\n" not in msg, msg
    with pytest.warns(ModelWarning) as rec:
        robot = cr.RobotModel.from_urdf(path, allow_inconsistent=True)
    (c,) = robot.projected_inertias  # one fits on the torque arm, the other is kept
    assert c.arm == "torque" and c.torque == pytest.approx(0.6 * NEGLIGIBLE_TORQUE, rel=1e-9)
    assert len(rec) == 1 and "kept 1 inconsistency" in str(rec[0].message)


def _body_motion(pm: pin.Model, log: PinLog) -> tuple[float, float]:
    """Largest angular velocity and acceleration (finite differences) of any body in ``log``
    (all joints revolute, one coordinate each)."""
    data = pm.createData()
    omegas = []
    for k in range(len(log.time)):
        q = np.concatenate([log.pos[k], log.quat[k], log.q[k]])
        v = np.concatenate([log.vl0[k], log.w0[k], log.dq[k]])
        pin.forwardKinematics(pm, data, q, v)
        omegas.append([np.array(data.v[j].angular) for j in range(1, pm.njoints)])
    W = np.array(omegas)  # body frames: dω/dt in the body frame is the angular acceleration
    alpha = np.gradient(W, log.time, axis=0)
    return float(np.linalg.norm(W, axis=2).max()), float(np.linalg.norm(alpha, axis=2).max())


def test_hand_residuals_change_less_than_the_torque_bound() -> None:
    """Allegro's finger links (kinetic energy changed by 2.4 % .. 6.7 %, accepted on the joint
    torques): the hand flying, turning at 0.7 rad/s, its 16 joints tracking sines (1 Hz, 30 %
    of their range) within the motion bound, simulated with the inertias as written. Its
    residuals change by at most the combined torque bound printed (3.2e-4 N m), and on the
    joints by less than 1/10 of what the standard joint noise makes of them."""
    robot, written = _loaded_and_written(
        ERD / "allegro_hand_description/urdf/allegro_left_hand.urdf"
    )
    assert [c.arm for c in robot.projected_inertias] == ["torque"] * 4
    assert min(c.effect for c in robot.projected_inertias) > NEGLIGIBLE_EFFECT
    pm, n = written.pinocchio_model, robot.n
    lo, hi = pm.lowerPositionLimit[7:], pm.upperPositionLimit[7:]
    mid, amp, w, phase = 0.5 * (lo + hi), 0.15 * (hi - lo), 2 * np.pi, np.arange(n)

    def torque(t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        q_des = mid + amp * np.sin(w * t + phase)
        return 0.02 * (q_des - q[7:]) + 1e-3 * (amp * w * np.cos(w * t + phase) - v[6:])

    q0, v0 = pin.neutral(pm), np.zeros(pm.nv)
    q0[7:], v0[6:] = mid + amp * np.sin(phase), amp * w * np.cos(phase)
    v0[3:6] = [0.5, -0.3, 0.4]
    log = simulate(written, 0.4, torque=torque, q0=q0, v0=v0)
    omega, alpha = _body_motion(pm, log)
    assert 2 < omega <= MOTION_ANGULAR_VELOCITY and 10 < alpha <= MOTION_ANGULAR_ACCELERATION
    R_projected = _residuals(robot, log)
    change = np.abs(R_projected - _residuals(written, log)).max(axis=0)
    noise = (_residuals(robot, log, np.random.default_rng(4)) - R_projected)[100:].std(axis=0)
    # the combined bound: on a floating base every link hangs from the base's rotation, so it
    # is the sum of the links' bounds (the printed 3.2e-4 N m)
    total = sum(c.torque for c in robot.projected_inertias)
    assert total == pytest.approx(3.2e-4, rel=0.02)
    assert 0 < change.max() <= total, (change.max(), total)
    assert np.all(change[:n] < 0.1 * noise[:n]), (change[:n] / noise[:n]).round(3)


def test_both_arms_in_one_warning(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """'fixed0' (moments (0.2, 0.3, 0.9)s: ΔI eigenvalues ±0.4s/3, bound 0.4s/3 (ᾱ + ω̄²)) and
    'fixed1' (no mass, inertia s·1: ΔI = −s·1, bound s ᾱ) with NEGLIGIBLE_TORQUE between the
    two: the first is accepted on the joint torques, the second on the kinetic energy, both
    named in one warning line."""
    s = 1e-5
    tau0 = 0.4 * s / 3 * (MOTION_ANGULAR_ACCELERATION + MOTION_ANGULAR_VELOCITY**2)
    tau1 = s * MOTION_ANGULAR_ACCELERATION
    monkeypatch.setattr(inertia_consistency, "NEGLIGIBLE_TORQUE", 0.5 * (tau0 + tau1))
    text, _, _ = _inconsistent_tree(np.random.default_rng(0), s)
    path = tmp_path / "tree.urdf"
    path.write_text(text)
    with pytest.warns(ModelWarning) as rec:
        robot = cr.RobotModel.from_urdf(path)
    (msg,) = [str(w.message) for w in rec]
    c0, c1 = robot.projected_inertias
    assert (c0.link, c0.arm, c1.link, c1.arm) == ("fixed0", "torque", "fixed1", "energy")
    assert c0.torque == pytest.approx(tau0, rel=1e-9) and c1.torque == pytest.approx(tau1, rel=1e-9)
    assert re.search(r"joint torques changed by at most [^;]* by 'fixed0'; kinetic energy", msg)
    assert msg.endswith("(accepted up to 0.01) by 'fixed1'; see inspect"), msg
