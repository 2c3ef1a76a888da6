"""Rolling feet (base_state.contact_point): the centre of pressure against point forces on the
sole, the moved kinematics rows against finite differences of the moved point, the anchor
that follows the CoP, and a simulated G1 that rocks on its heels after a push (MuJoCo truth,
held-out seed): roll/pitch and velocity within the issue-12 goals, and clearly better than the
reference's F/T-origin anchors with every stance foot taken as flat; a simulated G1 pushed
sideways until it really lifts its feet."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_base_state import errors, run_estimator, sim_log

from contact_residuals.base_state import contact_point as CP
from contact_residuals.dynamics.spatial import quaternion_to_rotation
from contact_residuals.sim import load_scenario, simulate


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return quaternion_to_rotation(q / np.linalg.norm(q))


@pytest.mark.parametrize("h", [0.0, 0.08])
def test_cop_is_the_zero_tangential_moment_point(h: float) -> None:
    """Point forces on the sole plane z = −h (F/T frame): at the CoP of the formula the
    wrench has no tangential moment, and with vertical forces the CoP is their weighted mean."""
    rng = np.random.default_rng(4)
    rp = np.zeros(CP.ROLL_PARAMETERS)
    rp[CP.R_COP], rp[CP.R_SOLE], rp[CP.R_CMAX] = 1.0, h, 0.3
    for vertical in (False, True):
        pts = np.c_[rng.uniform(-0.1, 0.15, (4, 2)), np.full(4, -h)]
        f = np.c_[rng.normal(0, 20, (4, 2)) * (not vertical), rng.uniform(50, 200, 4)]
        F, M = f.sum(0), np.cross(pts, f).sum(0)
        kin = np.zeros((2, 18))
        kin[1, 0:9] = np.eye(3).reshape(-1)
        rs = np.zeros(CP.ROLL_STATE)
        CP.contact_points(kin, F[None], M[None], 1, rp, rs)
        c = rs[3:6]
        assert c[2] == pytest.approx(-h)
        np.testing.assert_allclose((M - np.cross(c, F))[:2], 0.0, atol=1e-10)
        if vertical:
            np.testing.assert_allclose(c, (pts * f[:, 2:]).sum(0) / f[:, 2].sum(), atol=1e-12)
    # off: the F/T origin (on the sole plane); a far CoP is clamped to the radius
    rp_off = rp.copy()
    rp_off[CP.R_COP] = 0.0
    rs = np.zeros(CP.ROLL_STATE)
    kin = np.zeros((2, 18))
    kin[1, 0:9] = np.eye(3).reshape(-1)
    CP.contact_points(kin, np.array([[0, 0, 100.0]]), np.array([[5.0, 1.0, 0]]), 1, rp_off, rs)
    np.testing.assert_allclose(rs[3:6], [0, 0, -h])
    CP.contact_points(kin, np.array([[0, 0, 10.0]]), np.array([[50.0, 0, 0]]), 1, rp, rs)
    assert np.hypot(rs[3], rs[4]) == pytest.approx(0.3)


def test_moved_rows_are_the_contact_point_motion() -> None:
    """0_p_c = 0_p_F + 0_R_F c and 0_v_c = v_F + ω_F × 0_R_F c, checked against a finite
    difference of the point c carried by a rotating, translating foot frame."""
    rng = np.random.default_rng(5)
    R0, w, v, p = _rotation(rng), rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
    F = np.array([[3.0, -2.0, 150.0]])
    M = np.array([[4.0, -9.0, 0.5]])
    rp = np.zeros(CP.ROLL_PARAMETERS)
    rp[CP.R_COP], rp[CP.R_SOLE], rp[CP.R_CMAX] = 1.0, 0.05, 0.3

    def frame(t: float) -> np.ndarray:
        th = np.linalg.norm(w) * t
        a = w / np.linalg.norm(w)
        Ax = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
        R = (np.eye(3) + np.sin(th) * Ax + (1 - np.cos(th)) * Ax @ Ax) @ R0
        kin = np.zeros((2, 18))
        kin[1, 0:9], kin[1, 9:12], kin[1, 12:15], kin[1, 15:18] = R.reshape(-1), p + v * t, w, v
        rs = np.zeros(CP.ROLL_STATE)
        CP.contact_points(kin, F, M, 1, rp, rs)
        return kin[1]

    e = 1e-6
    row = frame(0.0)
    fd = (frame(e)[9:12] - frame(-e)[9:12]) / (2 * e)
    np.testing.assert_allclose(row[15:18], fd, atol=1e-7)
    c = np.array([-(M[0, 1] + 0.05 * F[0, 0]), M[0, 0] - 0.05 * F[0, 1]]) / F[0, 2]
    np.testing.assert_allclose(row[9:12], p + R0 @ np.r_[c, -0.05], atol=1e-12)


def test_anchor_follows_the_cop_through_the_foot() -> None:
    """d ← d + R I_R_F (c_t − c_{t−1}) for an anchored foot only, then c_{t−1} ← c_t."""
    rng = np.random.default_rng(6)
    k = 2
    xs = np.zeros(100)
    R, RI, RF = _rotation(rng), _rotation(rng), _rotation(rng)
    xs[0:9] = R.reshape(-1)
    d0 = rng.normal(size=(k, 3))
    xs[15 : 15 + 3 * k] = d0.reshape(-1)
    anchored = 60
    xs[anchored], xs[anchored + 1] = 1.0, 0.0
    kin = np.zeros((1 + k, 18))
    kin[0, 0:9] = RI.reshape(-1)
    kin[1, 0:9] = kin[2, 0:9] = RF.reshape(-1)
    rs = np.zeros(k * CP.ROLL_STATE)
    c_prev, c_now = rng.normal(size=(k, 3)), rng.normal(size=(k, 3))
    for j in range(k):
        rs[CP.ROLL_STATE * j : CP.ROLL_STATE * j + 3] = c_prev[j]
        rs[CP.ROLL_STATE * j + 3 : CP.ROLL_STATE * j + 6] = c_now[j]
    CP.follow_contact_points(xs, kin, k, anchored, rs)
    np.testing.assert_allclose(xs[15:18], d0[0] + R @ RI.T @ RF @ (c_now[0] - c_prev[0]))
    np.testing.assert_allclose(xs[18:21], d0[1])
    for j in range(k):
        np.testing.assert_allclose(rs[CP.ROLL_STATE * j : CP.ROLL_STATE * j + 3], c_now[j])


def test_rolling_flag_from_the_foot_tilt_rate() -> None:
    """A foot turning about a horizontal world axis faster than the threshold is flagged and
    stays flagged for the hold; turning about the vertical does not flag it. The hold and the
    settling time count seconds (as long at any rate)."""
    k = 1
    xs = np.zeros(40)
    xs[0:9] = np.eye(3).reshape(-1)
    kin = np.zeros((2, 18))
    kin[0, 0:9] = np.eye(3).reshape(-1)
    rp = np.zeros(CP.ROLL_PARAMETERS)
    rp[CP.R_RATE], rp[CP.R_TAU], rp[CP.R_HOLD], rp[CP.R_SETTLE] = 0.01, 0.02, 0.3, 0.05
    rs = np.zeros(CP.ROLL_STATE)
    xs[30] = 1.0  # in stance
    kin[1, 12:15] = [0.0, 0.05, 0.0]  # pitching from the start of the stance: not flagged
    for _ in range(40):
        CP.rolling_update(xs, kin, np.zeros(3), k, 1e-3, rp, rs, 30)
    assert rs[8] == 0.0 and rs[9] == pytest.approx(0.04)
    kin[1, 12:15] = 0.0
    for _ in range(400):  # (the decaying low-passed rate may flag it once settled)
        CP.rolling_update(xs, kin, np.zeros(3), k, 1e-3, rp, rs, 30)
    for _ in range(200):  # yaw only
        CP.rolling_update(xs, kin, np.array([0.0, 0.0, 0.5]), k, 1e-3, rp, rs, 30)
    assert rs[8] == 0.0
    kin[1, 12:15] = [0.0, 0.05, 0.0]  # the foot pitches relative to a still base
    for _ in range(100):
        CP.rolling_update(xs, kin, np.zeros(3), k, 1e-3, rp, rs, 30)
    assert rs[8] == 0.3
    kin[1, 12:15] = 0.0
    for _ in range(200):  # the low-passed rate decays in ≈ 30 ms, then the hold counts down
        CP.rolling_update(xs, kin, np.zeros(3), k, 1e-3, rp, rs, 30)
    assert 0.1 < rs[8] < 0.3
    for _ in range(300):
        CP.rolling_update(xs, kin, np.zeros(3), k, 1e-3, rp, rs, 30)
    assert rs[8] == 0.0
    # at 100 Hz the same hold lasts as long: 0.3 s = 30 samples after the last excess
    kin[1, 12:15] = [0.0, 0.05, 0.0]
    for _ in range(10):
        CP.rolling_update(xs, kin, np.zeros(3), k, 1e-2, rp, rs, 30)
    kin[1, 12:15] = 0.0
    n = 0
    while rs[8] > 0.0:
        CP.rolling_update(xs, kin, np.zeros(3), k, 1e-2, rp, rs, 30)
        n += 1
    assert 30 <= n <= 36  # the hold, plus the few samples the low-passed rate takes to decay


def test_g1_rocking_on_its_heels() -> None:
    """G1 pushed (scenario g1-imu-push): after the shoulder sine its feet rock on their
    heels (up to ≈ 1.5°, from ≈ 6.5 s). Roll/pitch and velocity stay within the goals, and
    the reference anchors (F/T origin, every stance sole level) are clearly worse."""
    log = sim_log("g1-imu-push", 11.0)
    sel = log["time"] > 6.5
    # the feet really roll in this log (truth: sole tilt from the CoP at the heel edge)
    ft, fm = log["ft_force"][sel], log["ft_moment"][sel]
    cop_x = -fm[:, :, 1] / ft[:, :, 2]
    assert (cop_x < cop_x.min() + 0.005).mean() > 0.05
    est = run_estimator(log, ft_moment=log["ft_moment"])
    ref = run_estimator(log, ft_moment=log["ft_moment"], rolling_feet=False)
    part = {k: v[sel] for k, v in log.items() if k.startswith("truth_base_")}
    e = errors(part, {k: v[sel] for k, v in est.items()})
    e_ref = errors(part, {k: v[sel] for k, v in ref.items()})
    assert e["v"] < 2.5e-3 and e["tilt"] < 0.05 and e["tilt_max"] < 0.1, (e, e_ref)
    assert e_ref["tilt"] > 2 * e["tilt"] and e_ref["v"] > 1.2 * e["v"], (e, e_ref)


LIFT_SCENARIO = """
description = "G1 pushed sideways (35 N on the torso for 0.4 s): it rocks and lifts its feet"
robot = "g1"
duration = 4.0
dt = 0.001
seed = 3

[noise]
profile = "standard"

[imu]
frame = "imu_in_pelvis"
base_state = false

[[forces]]
link = "torso_link"
point = [0.0, 0.0, 0.2]
profile = "step"
value = [0.0, 35.0, 0.0]
t0 = 1.0
stop = 1.4
"""


def test_g1_really_lifting_a_foot(tmp_path: Path) -> None:
    """A simulated sideways push on G1 lifts its right foot for ≈ 0.6 s and its left one
    for ≈ 0.2 s (the F/T reads nothing while MuJoCo swings the free foot): the lifted foot
    is dropped and re-anchored on landing without corrupting roll/pitch or position.

    Measured (seed 3): tilt RMS 0.023° (max 0.04°), position 1 mm, v RMS 3.8 mm/s and ω0
    11 mrad/s RMS over the 4 s: the velocity goal (3 mm/s) is missed during this fast
    rocking, by the output trackers' lag (without them: v 2.0 mm/s, ω0 3.1 mrad/s).
    """
    path = tmp_path / "g1-lift.toml"
    path.write_text(LIFT_SCENARIO)
    log = simulate(load_scenario(path))
    fz = log["ft_force"][:, :, 2]
    assert (fz[:, 1] < 1.0).sum() > 300 and (fz[:, 0] < 1.0).sum() > 50  # really lifted
    est = run_estimator(log, ft_moment=log["ft_moment"])
    e = errors(log, est)
    assert e["tilt"] < 0.05 and e["tilt_max"] < 0.1 and e["p"] < 0.005, e
    assert e["v"] < 5e-3, e
    assert not est["stance"][fz[:, 1] < 1.0, 1].any()
    assert est["stance"][-500:].all()  # both feet back in stance and fused
