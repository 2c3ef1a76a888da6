"""Two unknown contacts: residuals from Pinocchio's Jacobians (not our dynamics)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import standing_state
from test_forces import pin_point_residuals

import contact_residuals as cr
from contact_residuals.contacts import pair_localization as PL
from contact_residuals.contacts.localizer import ContactLocalizer
from contact_residuals.contacts.sampling import sample_surface_contacts
from contact_residuals.errors import ContactResidualsError


def _state(robot: cr.RobotModel, rng: np.random.Generator) -> cr.RobotState:
    q = robot.reference_posture() + rng.normal(0.0, 0.05, robot.n)
    return cr.RobotState(
        q, np.zeros(robot.n), np.array([0, 0, 0, 1.0]), np.zeros(3), np.zeros(3), None
    )


def _pair_error(res: PL.PairLocalization, truth: list[np.ndarray]) -> float:
    P = res.points_base
    e1 = max(np.linalg.norm(P[0] - truth[0]), np.linalg.norm(P[1] - truth[1]))
    e2 = max(np.linalg.norm(P[0] - truth[1]), np.linalg.norm(P[1] - truth[0]))
    return float(min(e1, e2))


@pytest.fixture(scope="module")
def loc(talos: cr.RobotModel) -> ContactLocalizer:
    return ContactLocalizer(talos)


def _case(
    talos: cr.RobotModel,
    loc: ContactLocalizer,
    rng: np.random.Generator,
    min_exclusive: int,
    max_exclusive: int = 99,
) -> tuple:  # type: ignore[type-arg]
    feet = {talos.frame(f).body for f in talos.feet}
    bodies = [int(b) for b in np.flatnonzero(loc.body_ok) if b not in feet]
    anc = talos.ancestors
    while True:
        state = _state(talos, rng)
        posed = loc.pose(state)
        c1, c2 = sample_surface_contacts(loc, posed, rng, 2, bodies=bodies)
        ex = int(np.sum(anc[c1.body] ^ anc[c2.body]))
        if c1.body != c2.body and min_exclusive <= ex <= max_exclusive:
            break
    r_int, r_ext, _ = pin_point_residuals(
        talos,
        state,
        [(c1.link, c1.point_link, c1.force_base), (c2.link, c2.point_link, c2.force_base)],
    )
    return state, posed, c1, c2, r_int, r_ext


def test_random_identifiable_pairs(talos: cr.RobotModel, loc: ContactLocalizer) -> None:
    """Random postures, two random pushes whose chains differ by ≥ 4 joints (determined):
    both points and both bodies found, forces to the model-error floor."""
    rng = np.random.default_rng(42)
    ok_points = ok_bodies = 0
    cases = 10
    for _ in range(cases):
        state, posed, c1, c2, r_int, r_ext = _case(talos, loc, rng, 4)
        res = loc.localize_pair(state, r_int, r_ext)
        assert res.localized
        ok_bodies += set(res.bodies.tolist()) == {c1.body, c2.body}
        ok_points += _pair_error(res, [c1.point_base, c2.point_base]) < 0.02
        if set(res.bodies.tolist()) == {c1.body, c2.body}:
            got = {int(b): f for b, f in zip(res.bodies, res.forces_base, strict=True)}
            f_true = {c1.body: c1.force_base, c2.body: c2.force_base}
            if _pair_error(res, [c1.point_base, c2.point_base]) < 0.002:
                for b in got:
                    np.testing.assert_allclose(got[b], f_true[b], atol=0.05)
    # the misses allowed are same-body ties (several valid points on one line of action)
    assert ok_bodies >= cases - 1
    assert ok_points >= cases - 2


def test_two_hands(talos: cr.RobotModel, loc: ContactLocalizer) -> None:
    state = standing_state(talos)
    posed = loc.pose(state)
    rng = np.random.default_rng(3)
    c1 = sample_surface_contacts(loc, posed, rng, 1, bodies=[talos.frame("arm_left_4_link").body])[
        0
    ]
    c2 = sample_surface_contacts(loc, posed, rng, 1, bodies=[talos.frame("arm_right_4_link").body])[
        0
    ]
    r_int, r_ext, _ = pin_point_residuals(
        talos,
        state,
        [(c1.link, c1.point_link, c1.force_base), (c2.link, c2.point_link, c2.force_base)],
    )
    res = loc.localize_pair(state, r_int, r_ext)
    assert set(res.bodies.tolist()) == {c1.body, c2.body}
    got = {int(b): p for b, p in zip(res.bodies, res.points_base, strict=True)}
    assert np.linalg.norm(got[c1.body] - c1.point_base) < 1e-3
    assert np.linalg.norm(got[c2.body] - c2.point_base) < 1e-3
    assert set(res.links) == {c1.link, c2.link}
    np.testing.assert_allclose(res.points_world, res.points_base)  # base at the origin


def test_lower_bound_and_least_squares(talos: cr.RobotModel, loc: ContactLocalizer) -> None:
    """The free-wrench bound never exceeds the point-force residual; the compiled least
    squares equals numpy's."""
    rng = np.random.default_rng(5)
    state, posed, c1, c2, r_int, r_ext = _case(talos, loc, rng, 0)
    r_int = r_int + rng.normal(0, 0.05, talos.n)
    r_ext = r_ext + rng.normal(0, 0.5, 6)
    n = talos.n
    ns = loc.effective_noise(np.full(n + 6, 0.05), r_int, r_ext)
    wi, we = 1 / ns[:n], 1 / ns[n:]
    y = np.concatenate([we * r_ext, wi * r_int])
    WA = np.zeros((n + 1, n, 6))
    PL._weighted_systems(loc.ancestors, posed.joint_axes, posed.G, wi, WA)
    A_b = posed.joint_axes.T * talos.ancestors[c1.body][:, None] - posed.G
    np.testing.assert_allclose(WA[c1.body], wi[:, None] * A_b, atol=1e-12)
    M6 = np.zeros((n + 6, 6))
    PL._force_columns(c1.point_base, we, WA[c1.body], M6, 0)
    PL._force_columns(c2.point_base, we, WA[c2.body], M6, 3)
    f = np.zeros(6)
    r6 = PL._lstsq_residual(M6, y, f)
    f_np, *_ = np.linalg.lstsq(M6, y, rcond=None)
    np.testing.assert_allclose(f, f_np, rtol=1e-7, atol=1e-9)
    assert r6 == pytest.approx(np.linalg.norm(y - M6 @ f_np), rel=1e-7)
    ok = np.array(sorted({c1.body, c2.body}), dtype=np.int64)
    lb = np.zeros(1)
    PL._lower_bounds(ok, WA, we, y, lb)
    assert lb[0] <= r6 + 1e-9


def test_underdetermined_pair_still_explains(talos: cr.RobotModel, loc: ContactLocalizer) -> None:
    """Chains differing by one joint: 7 equations for 10 unknowns, no unique answer; the
    result must still be a pair of pushes that explains the residuals."""
    rng = np.random.default_rng(9)
    state, posed, c1, c2, r_int, r_ext = _case(talos, loc, rng, 1, 1)
    res = loc.localize_pair(state, r_int, r_ext)
    assert res.localized
    w = np.zeros(6)
    for p, f in zip(res.points_base, res.forces_base, strict=True):
        w += np.concatenate([np.cross(p, f), f])
    np.testing.assert_allclose(w, r_ext, atol=0.05 * np.linalg.norm(r_ext))


def test_bad_input(talos: cr.RobotModel, loc: ContactLocalizer) -> None:
    state = _state(talos, np.random.default_rng(0))
    with pytest.raises(ContactResidualsError, match="r_int"):
        loc.localize_pair(state, np.zeros(3), np.zeros(6))
    with pytest.raises(ContactResidualsError, match="noise_std"):
        loc.localize_pair(state, np.zeros(talos.n), np.zeros(6), -np.ones(talos.n + 6))
    res = loc.localize_pair(state, np.zeros(talos.n), np.zeros(6))
    assert not res.localized and res.reason


def test_surface_cloud(talos: cr.RobotModel, loc: ContactLocalizer) -> None:
    """Cloud points lie on their geometry's triangles, with unit outward normals, none
    inside another closed mesh of the same body; every body with geometry has points."""
    cloud = loc.surface_cloud
    geo = loc.geometry
    assert cloud.points.shape == cloud.normals.shape == (cloud.start[-1], 3)
    np.testing.assert_allclose(np.linalg.norm(cloud.normals, axis=1), 1.0, atol=1e-12)
    for b in np.flatnonzero(loc.body_ok):
        s, e = cloud.start[b], cloud.start[b + 1]
        assert e - s >= 20 and 0 < cloud.coarse[b] <= e - s
        assert np.all(geo.geom_body[cloud.geometry[s:e]] == b)
    rng = np.random.default_rng(0)
    for i in rng.choice(cloud.start[-1], 40, replace=False):
        g = cloud.geometry[i]
        k = np.arange(geo.tri_start[g], geo.tri_start[g + 1])
        x = cloud.points[i] - geo.v0[k]
        e1, e2 = geo.e1[k], geo.e2[k]
        # barycentric coordinates in each triangle's plane, and the distance to the plane
        a11, a12, a22 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
        b1, b2 = (x * e1).sum(1), (x * e2).sum(1)
        det = a11 * a22 - a12 * a12
        u, v = (a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det
        dist = np.abs((x * geo.normal[k]).sum(1))
        on = (dist < 1e-9) & (u > -1e-9) & (v > -1e-9) & (u + v < 1 + 1e-9)
        assert on.any()
        assert np.max(geo.normal[k][on] @ cloud.normals[i]) > 1 - 1e-9


def test_world_frame_outputs_with_a_moved_base(talos: cr.RobotModel, loc: ContactLocalizer) -> None:
    """Base rotated and displaced: points and forces come back in the world frame as
    Pinocchio places them (world points from its frame placements, world forces as
    applied), for one contact (both query paths) and for two."""
    rng = np.random.default_rng(12)
    quat = rng.normal(size=4)
    quat /= np.linalg.norm(quat)
    state = cr.RobotState(
        talos.reference_posture(),
        np.zeros(talos.n),
        quat,
        np.zeros(3),
        np.zeros(3),
        np.array([0.4, -1.3, 0.9]),
    )
    posed = loc.pose(state)
    R = posed.world_R_base
    c1 = sample_surface_contacts(loc, posed, rng, 1, bodies=[talos.frame("arm_left_4_link").body])[
        0
    ]
    c2 = sample_surface_contacts(loc, posed, rng, 1, bodies=[talos.frame("leg_right_3_link").body])[
        0
    ]
    f1, f2 = R @ c1.force_base, R @ c2.force_base
    r_int, r_ext, pts = pin_point_residuals(
        talos, state, [(c1.link, c1.point_link, f1), (c2.link, c2.point_link, f2)]
    )
    res = loc.localize_pair(state, r_int, r_ext)
    got = {
        int(b): (p, f)
        for b, p, f in zip(res.bodies, res.points_world, res.forces_world, strict=True)
    }
    np.testing.assert_allclose(got[c1.body][0], pts[0], atol=1e-3)
    np.testing.assert_allclose(got[c2.body][0], pts[1], atol=1e-3)
    np.testing.assert_allclose(got[c1.body][1], f1, atol=0.1)
    np.testing.assert_allclose(got[c2.body][1], f2, atol=0.1)
    r_int1, r_ext1, pts1 = pin_point_residuals(talos, state, [(c1.link, c1.point_link, f1)])
    for noise in (None, np.full(talos.n + 6, 1e-3)):
        one = loc.localize(state, r_int1, r_ext1, noise)
        assert one.localized and one.body == c1.body
        np.testing.assert_allclose(one.point_world, pts1[0], atol=1e-6)
        np.testing.assert_allclose(one.force_world, f1, atol=1e-6)
