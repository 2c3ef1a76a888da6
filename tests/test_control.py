"""Joint admittance of eq. 14 (paper §IV): the law on its own and a short closed loop."""

from __future__ import annotations

import numpy as np
import pytest

from contact_residuals.control.admittance import JointAdmittance, admittance_hook
from contact_residuals.dynamics.model import load_robot
from contact_residuals.errors import ContactResidualsError
from contact_residuals.experiments.admittance import (
    joint_chains,
    press_scenario,
    run_admittance_experiment,
)
from contact_residuals.experiments.admittance_report import report_duration


@pytest.fixture(scope="module")
def talos():
    return load_robot("talos")


def test_gain_integrates_the_residual(talos):
    n = talos.n
    q0 = talos.reference_posture()
    gain = np.linspace(0.0, 0.2, n)
    adm = JointAdmittance(
        talos, gain, 1e-3, max_velocity=10.0, max_offset=1.0, q_nominal=q0, limit_margin=0.0
    )
    r = np.full(n, 0.5)
    for _ in range(100):
        q_d = adm.command(q0, r)
    # q_d = q_nominal + K_a r T per step, integrated over 100 steps (within the URDF box)
    expected = np.clip(q0 + gain * 0.5 * 0.1, adm.lower, adm.upper)
    np.testing.assert_allclose(q_d, expected, atol=1e-12)
    np.testing.assert_allclose(adm.dq_desired, gain * 0.5)
    # zero gain freezes the joint
    assert q_d[0] == q0[0]


def test_measured_reference_is_eq14_literally(talos):
    q0 = talos.reference_posture()
    adm = JointAdmittance(talos, 0.1, 1e-3, max_offset=1.0, q_nominal=q0, reference="measured")
    q = q0 + 0.01
    r = np.full(talos.n, 2.0)
    q_d = adm.command(q, r)
    np.testing.assert_allclose(q_d, np.clip(q + 0.1 * 2.0 * 1e-3, adm.lower, adm.upper))
    # a second call restarts from the measured q, not from the previous set-point
    np.testing.assert_allclose(adm.command(q, r), q_d)


def test_velocity_saturation_per_joint(talos):
    n = talos.n
    vmax = np.linspace(0.1, 1.0, n)
    adm = JointAdmittance(talos, 1.0, 1e-3, max_velocity=vmax, max_offset=2.0)
    r = np.where(np.arange(n) % 2 == 0, 1e3, -1e3)
    np.testing.assert_allclose(np.abs(adm.velocity(r)), vmax)
    assert np.all(np.sign(adm.velocity(r)) == np.sign(r))
    # below the saturation the velocity is K_a r
    np.testing.assert_allclose(adm.velocity(np.full(n, 0.05)), 0.05)


def test_offset_saturation(talos):
    q0 = talos.reference_posture()
    adm = JointAdmittance(
        talos, 1.0, 1e-3, max_velocity=100.0, max_offset=0.1, q_nominal=q0, limit_margin=0.0
    )
    for _ in range(1000):
        q_d = adm.command(q0, np.full(talos.n, 50.0))
    assert np.all(q_d - q0 <= 0.1 + 1e-12)
    assert np.all(q_d >= q0 - 1e-12)
    # anti-windup: the set-point comes back as soon as the residual reverses
    q_back = adm.command(q0, np.full(talos.n, -50.0))
    assert np.all(q_back <= q_d)
    assert np.any(q_back < q_d)


def test_huge_residual_respects_urdf_limits(talos):
    q0 = talos.reference_posture()
    margin = 0.05
    lo, hi = talos.lower_limit, talos.upper_limit
    for sign in (1.0, -1.0):
        adm = JointAdmittance(
            talos, 1.0, 1e-3, max_velocity=1e3, max_offset=10.0, q_nominal=q0, limit_margin=margin
        )
        for _ in range(200):
            q_d = adm.command(q0, np.full(talos.n, sign * 1e6))
        finite = np.isfinite(lo) & np.isfinite(hi)
        inside = (q_d >= np.minimum(lo + margin, q0) - 1e-12) & (
            q_d <= np.maximum(hi - margin, q0) + 1e-12
        )
        assert np.all(inside[finite])
        # the joints did go to the limit box (not stuck at the nominal posture)
        moved = np.abs(q_d - q0) > 0.01
        assert moved[finite].sum() > talos.n // 2


def test_deadband_and_bad_input(talos):
    adm = JointAdmittance(talos, 1.0, 1e-3, deadband=0.1)
    v = adm.velocity(np.concatenate([[0.05, -0.3], np.zeros(talos.n - 2)]))
    assert v[0] == 0.0 and v[1] == pytest.approx(-0.2)
    with pytest.raises(ContactResidualsError, match="residual"):
        adm.command(talos.reference_posture(), np.full(talos.n, np.nan))
    with pytest.raises(ContactResidualsError, match="gain"):
        JointAdmittance(talos, np.ones(3), 1e-3)
    with pytest.raises(ContactResidualsError, match="reference"):
        JointAdmittance(talos, 1.0, 1e-3, reference="other")
    with pytest.raises(ContactResidualsError, match="residual must be"):
        admittance_hook(talos, adm, "virtual")


def test_chains_and_time_map(talos):
    chains = joint_chains(talos)
    name = dict(zip(talos.joint_names, range(talos.n), strict=True))
    assert chains["legs"][name["leg_left_4_joint"]]
    assert chains["torso"][name["torso_2_joint"]]
    assert chains["arms"][name["gripper_right_joint"]]
    assert chains["head"][name["head_1_joint"]]
    assert sum(int(m.sum()) for m in chains.values()) == talos.n
    sc, tm = press_scenario("talos", 3.0, cut=4.0)
    p = sc.forces[0].profile
    assert sc.duration == 3.0
    assert p.t0 == pytest.approx(tm.to_sim(5.0)) and p.t2 == pytest.approx(tm.to_sim(12.0))
    assert 0.0 < p.t0 < p.t1 < p.t2 < 3.0
    assert report_duration(None) >= report_duration(1.5) >= 2.0


def test_closed_loop_internal_moves_whole_body_classical_only_chest(talos):
    """The paper's §IV finding, on a press squeezed into ~2 s."""
    runs = {
        r: run_admittance_experiment(talos, r, duration=3.0, cut=4.0)
        for r in ("internal", "classical")
    }
    mi, mc = runs["internal"]["metrics"], runs["classical"]["metrics"]
    assert mi["standing"] and mc["standing"]
    assert mi["joints_moved"] > mc["joints_moved"] >= 1
    assert mi["joints_moved_per_chain"]["legs"] >= 2
    assert mc["joints_moved_per_chain"]["legs"] == 0
    assert mc["max_displacement"]["legs"] < 0.01
    assert mc["max_displacement"]["torso"] > 0.02
    assert mc["moved_joints"] == ["torso_2_joint"]
    # the hook's online residual follows the truth of the unknown contacts (internal one)
    log, hist = runs["internal"]["log"], runs["internal"]["history"]
    k = np.searchsorted(log["time"], hist["time"])
    err = hist["residual"] - log["truth_tau_int"][k]
    assert np.abs(err).max() < 0.1 * np.abs(log["truth_tau_int"]).max()
