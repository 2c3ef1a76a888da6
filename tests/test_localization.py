"""Contact localization (§VI): exact cases, degenerate cases, geometry, Monte-Carlo runs."""

from __future__ import annotations

import time

import numpy as np
import pytest
from conftest import standing_state
from test_forces import pin_point_residuals

import contact_residuals as cr
from contact_residuals.contacts.localizer import ContactLocalizer, localize_contact
from contact_residuals.contacts.log_localization import localize_log
from contact_residuals.contacts.raycast import line_of_action
from contact_residuals.contacts.sampling import sample_surface_contacts
from contact_residuals.errors import ContactResidualsError

BOX_URDF = """<?xml version="1.0"?>
<robot name="boxes">
  <link name="base_link">
    <inertial><mass value="5"/><origin xyz="0 0 0"/>
      <inertia ixx="0.05" iyy="0.05" izz="0.05" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><geometry><box size="0.3 0.2 0.2"/></geometry></collision>
  </link>
  <link name="link1">
    <inertial><mass value="1"/><origin xyz="0.15 0 0"/>
      <inertia ixx="0.001" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0.15 0 0"/><geometry><box size="0.3 0.05 0.05"/></geometry>
    </collision>
  </link>
  <link name="link2">
    <inertial><mass value="1"/><origin xyz="0.15 0 0"/>
      <inertia ixx="0.001" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0.15 0 0" rpy="0 0 0"/><geometry><box size="0.3 0.05 0.05"/>
    </geometry></collision>
  </link>
  <joint name="j1" type="revolute"><parent link="base_link"/><child link="link1"/>
    <origin xyz="0.2 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="100" velocity="5"/>
  </joint>
  <joint name="j2" type="revolute"><parent link="link1"/><child link="link2"/>
    <origin xyz="0.3 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="100" velocity="5"/>
  </joint>
</robot>
"""


@pytest.fixture(scope="module")
def boxes(tmp_path_factory: pytest.TempPathFactory) -> cr.RobotModel:
    p = tmp_path_factory.mktemp("urdf") / "boxes.urdf"
    p.write_text(BOX_URDF)
    return cr.RobotModel.from_urdf(p)


def rest_state(robot: cr.RobotModel, base_position: np.ndarray | None = None) -> cr.RobotState:
    return cr.RobotState(
        np.zeros(robot.n),
        np.zeros(robot.n),
        np.array([0, 0, 0, 1.0]),
        np.zeros(3),
        np.zeros(3),
        base_position,
    )


def test_box_arm_exact_point_link_force(boxes: cr.RobotModel) -> None:
    """A push on link2's tip face whose line also enters link1 and the base: r_int picks
    link2 (analytic r_ext = [p × f; f], r_int from Pinocchio's Jacobians)."""
    state = rest_state(boxes, np.array([1.0, 2.0, 0.5]))
    f = np.array([-20.0, 0.0, 0.0])
    p_link2 = np.array([0.3, 0.01, 0.01])  # on link2's +x face; link2 starts at x = 0.5
    r_int, r_ext, pts = pin_point_residuals(boxes, state, [("link2", p_link2, f)])
    np.testing.assert_allclose(r_ext, np.concatenate([np.cross([0.8, 0.01, 0.01], f), f]))
    res = localize_contact(boxes, state, r_int, r_ext)
    assert res.localized, res.reason
    assert res.link == "link2" and res.body == 2
    np.testing.assert_allclose(res.point_base, [0.8, 0.01, 0.01], atol=1e-9)
    np.testing.assert_allclose(res.point_world, pts[0], atol=1e-9)
    np.testing.assert_allclose(res.force_world, f, atol=1e-9)
    assert res.n_bodies == 3 and res.mismatch < 1e-6 and res.ambiguity < 1e-4
    assert set(res.candidate_bodies.tolist()) == {0, 1, 2}
    # the same line, with the force on link1's +x face (x = 0.5): link1 wins
    r_int1, r_ext1, _ = pin_point_residuals(
        boxes, state, [("link1", np.array([0.3, 0.01, 0.01]), f)]
    )
    np.testing.assert_allclose(r_ext1, r_ext, atol=1e-12)  # same line, same r_ext
    res1 = localize_contact(boxes, state, r_int1, r_ext1)
    assert res1.link == "link1"
    np.testing.assert_allclose(res1.point_base, [0.5, 0.01, 0.01], atol=1e-9)


def test_box_top_face_push(boxes: cr.RobotModel) -> None:
    state = rest_state(boxes)
    f = np.array([2.0, 1.0, -15.0])
    p = np.array([0.2, 0.0, 0.025])
    r_int, r_ext, _ = pin_point_residuals(boxes, state, [("link2", p, f)])
    for opts in ({}, {"fit_scale": False}):
        res = ContactLocalizer(boxes, **opts).localize(state, r_int, r_ext)
        assert res.link == "link2"
        np.testing.assert_allclose(res.point_base, [0.7, 0.0, 0.025], atol=1e-9)
        assert res.scale == pytest.approx(1.0)
    # a scaled r_int (e.g. a different observer gain in a transient) still works with the fit
    res = ContactLocalizer(boxes).localize(state, 0.7 * r_int, r_ext)
    assert res.link == "link2" and res.scale == pytest.approx(0.7)


def test_degenerate_cases(boxes: cr.RobotModel) -> None:
    state = rest_state(boxes)
    loc = ContactLocalizer(boxes, min_force=2.0)
    tiny = np.concatenate([np.cross([0.7, 0, 0.025], [0, 0, -1.0]), [0, 0, -1.0]])
    res = loc.localize(state, np.zeros(boxes.n), tiny)
    assert not res.localized and "below min_force" in res.reason and res.body == -1
    assert np.all(np.isnan(res.point_world))
    far = np.concatenate([np.cross([5.0, 5.0, 0.0], [0, 0, -10.0]), [0, 0, -10.0]])
    res = loc.localize(state, np.zeros(boxes.n), far)
    assert not res.localized and "hits no" in res.reason
    np.testing.assert_allclose(res.force_base, [0, 0, -10.0])
    # a pulling force on the top face: the line enters from below, tangentially to nothing
    # pushing within a 10° cone -> a steep oblique push is refused
    oblique = np.array([10.0, 0.0, -1.0])
    w = np.concatenate([np.cross([0.7, 0, 0.025], oblique), oblique])
    res = ContactLocalizer(boxes, friction_cone_deg=10).localize(state, np.zeros(boxes.n), w)
    assert not res.localized and "friction cone" in res.reason
    with pytest.raises(ContactResidualsError, match="r_ext"):
        loc.localize(state, np.zeros(boxes.n), np.zeros(5))
    with pytest.raises(ContactResidualsError, match="NaN"):
        loc.localize(state, np.full(boxes.n, np.nan), far)
    p, d, fn = line_of_action(far)
    np.testing.assert_allclose(p, [5.0, 5.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(d, [0, 0, -1.0])


def _pin_case(robot: cr.RobotModel, state: cr.RobotState, c) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001
    f_world = c.force_base  # base at identity orientation and origin (see the caller)
    r_int, r_ext, _ = pin_point_residuals(robot, state, [(c.link, c.point_link, f_world)])
    return r_int, r_ext


def test_monte_carlo_synthetic_talos(talos: cr.RobotModel) -> None:
    """40 random reachable contacts; residuals from Pinocchio's Jacobians (not our dynamics)."""
    state = rest_state(talos)
    state = cr.RobotState(
        talos.reference_posture(),
        state.dq,
        state.base_quaternion,
        state.base_angular_velocity,
        state.base_linear_velocity,
        None,
    )
    loc = ContactLocalizer(talos)
    posed = loc.pose(state)
    rng = np.random.default_rng(7)
    cases = sample_surface_contacts(loc, posed, rng, 40)
    ok_point = ok_body = 0
    times = []
    for c in cases:
        r_int, r_ext = _pin_case(talos, state, c)
        t0 = time.perf_counter()
        res = loc.localize(state, r_int, r_ext)
        times.append(time.perf_counter() - t0)
        ok_body += res.body == c.body
        ok_point += res.localized and np.linalg.norm(res.point_base - c.point_base) < 0.02
    assert ok_body == len(cases)
    assert ok_point >= 0.85 * len(cases)  # the rest: same-body points further along the line
    assert np.median(times) < 2e-3  # generous: the machine is shared (≈ 0.1 ms measured)


def test_localize_log_keys(talos: cr.RobotModel) -> None:
    """Batch API on a synthetic log: quiet second, then a constant push on a hand."""
    T = 1500
    loc = ContactLocalizer(talos)
    q = np.tile(talos.reference_posture(), (T, 1))
    state = cr.RobotState(
        q[0], np.zeros(talos.n), np.array([0, 0, 0, 1.0]), np.zeros(3), np.zeros(3)
    )
    posed = loc.pose(state)
    c = sample_surface_contacts(
        loc, posed, np.random.default_rng(5), 1, bodies=[talos.frame("arm_left_7_link").body]
    )[0]
    r_int1, r_ext1 = _pin_case(talos, state, c)
    rng = np.random.default_rng(0)
    on = np.arange(T) >= 1100
    r_int = rng.normal(0, 0.01, (T, talos.n)) + on[:, None] * r_int1
    r_ext = rng.normal(0, 0.05, (T, 6)) + on[:, None] * r_ext1
    log = {
        "time": np.arange(T) * 1e-3,
        "q": q,
        "base_quaternion": np.tile([0, 0, 0, 1.0], (T, 1)),
        "base_position": np.zeros((T, 3)),
    }
    out = localize_log(talos, log, r_int, r_ext, window=0.05)
    assert out["contact_detected"].dtype == bool and out["contact_detected"].shape == (T,)
    assert not out["contact_detected"][:1100].any() and out["contact_detected"][1110:].all()
    assert out["contact_link"].shape == (T,) and out["contact_link"][0] == ""
    assert np.all(np.isnan(out["contact_point_world"][:1100]))
    assert np.linalg.norm(out["contact_point_world"][-1] - c.point_base) < 0.01
    np.testing.assert_allclose(out["contact_force_world"][-1], c.force_base, atol=0.5)
    with pytest.raises(ContactResidualsError, match="r_int"):
        localize_log(talos, log, r_int[:, :3], r_ext)


def test_monte_carlo_mujoco_few(talos: cr.RobotModel) -> None:
    """A few random pushes simulated in MuJoCo (independent truth), noise-free."""
    pytest.importorskip("mujoco")
    from contact_residuals.jobs import localization_benchmark as bl

    loc = ContactLocalizer(talos)
    rng = np.random.default_rng(11)
    feet = {talos.frame(f).body for f in talos.feet}
    bodies = [int(b) for b in np.flatnonzero(loc.body_ok) if b not in feet]
    clean, events, onsets, ident = bl._sim_chunk(talos, loc, rng, 4, False, 0.3, 0.3, 1.0, bodies)
    rows = bl._evaluate_single(talos, loc, clean, clean, events, onsets, 0.3, 0.3, 0.08)
    assert all(rows["body"])
    err = np.array(rows["err"])[np.array(ident)]
    assert np.all(err < 0.02)
    assert np.all(np.array(rows["delay"]) < 0.03) and sum(rows["fd"]) == 0


def test_report_section_fig9(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Fig. 9 of the demo: a simulated surface push is localized on the right body."""
    import types

    import contact_residuals as cr
    from contact_residuals.experiments.localization_figure import report_section

    def save_figure(fig, filename):  # type: ignore[no-untyped-def]
        fig.savefig(tmp_path / filename)
        return filename

    ctx = types.SimpleNamespace(
        robot=cr.load_robot("talos"), out_dir=tmp_path, save_figure=save_figure
    )
    res = report_section(ctx)
    assert (tmp_path / "fig9_localization.png").is_file()
    m = res["metrics"]
    assert m["localized"] and m["correct_body"] and m["position_error_m"] < 0.02, m


def _brute_hits(geo, posed, p, d):  # type: ignore[no-untyped-def]
    """Every triangle the line p + t d crosses, in numpy, no culling: (t, geometry), by t."""
    ts, gs = [], []
    for g in range(geo.n_geometries):
        b = geo.geom_body[g]
        R = posed.body_R[b]
        k = np.arange(geo.tri_start[g], geo.tri_start[g + 1])
        v0 = geo.v0[k] @ R.T + posed.body_p[b]
        e1, e2 = geo.e1[k] @ R.T, geo.e2[k] @ R.T
        pv = np.cross(d, e2)
        det = np.einsum("ij,ij->i", e1, pv)
        ok = np.abs(det) > 1e-18
        det = np.where(ok, det, 1.0)
        s = p - v0
        u = np.einsum("ij,ij->i", s, pv) / det
        qv = np.cross(s, e1)
        v = (qv @ d) / det
        t = np.einsum("ij,ij->i", e2, qv) / det
        hit = ok & (u >= 0) & (u <= 1) & (v >= 0) & (u + v <= 1)
        ts.extend(t[hit].tolist())
        gs.extend([g] * int(hit.sum()))
    order = np.argsort(ts)
    return np.array(ts)[order], np.array(gs, dtype=int)[order]


def test_clustered_cast_equals_brute_force(talos: cr.RobotModel) -> None:
    """The culling (geometry boxes, then triangle clusters) loses no intersection."""
    loc = ContactLocalizer(talos)
    rng = np.random.default_rng(2)
    state = cr.RobotState(
        talos.reference_posture() + rng.normal(0, 0.1, talos.n),
        np.zeros(talos.n),
        np.array([0, 0, 0, 1.0]),
        np.zeros(3),
        np.zeros(3),
    )
    posed = loc.pose(state)
    geo = loc.geometry
    for _ in range(20):
        b = int(rng.choice(np.flatnonzero(loc.body_ok)))
        p = posed.body_p[b] + rng.normal(0, 0.1, 3)
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        got = loc.cast_line(posed, p, d)
        ref, _ = _brute_hits(geo, posed, p, d)
        assert got.t.size == ref.size
        np.testing.assert_allclose(got.t, ref, atol=1e-9)


def test_fused_fit_of_every_body_equals_least_squares(talos: cr.RobotModel) -> None:
    """One tree pass gives each body's weighted wrench fit; numpy's lstsq per body agrees."""
    from contact_residuals.contacts.fused_search import fused_all_kernel

    loc = ContactLocalizer(talos)
    rng = np.random.default_rng(4)
    n = talos.n
    state = cr.RobotState(
        talos.reference_posture() + rng.normal(0, 0.2, n),
        np.zeros(n),
        np.array([0, 0, 0, 1.0]),
        np.zeros(3),
        np.zeros(3),
    )
    posed = loc.pose(state)
    r_int, r_ext = rng.normal(size=n), rng.normal(size=6)
    we, wi = rng.uniform(0.5, 2.0, 6), rng.uniform(0.5, 2.0, n)
    nb = n + 1
    N, rhs, cost, W = np.zeros((nb, 6, 6)), np.zeros((nb, 6)), np.zeros(nb), np.zeros((nb, 6))
    fused_all_kernel(
        np.ascontiguousarray(talos.tree_int[:, 0]),
        loc.ancestors,
        posed.joint_axes,
        posed.G,
        r_ext,
        r_int,
        we,
        wi,
        N,
        rhs,
        cost,
        W,
    )
    for b in range(nb):
        A = posed.joint_axes.T * talos.ancestors[b][:, None] - posed.G
        M = np.vstack([np.diag(we), wi[:, None] * A])
        y = np.concatenate([we * r_ext, wi * r_int])
        w, *_ = np.linalg.lstsq(M, y, rcond=None)
        np.testing.assert_allclose(W[b], w, rtol=1e-9, atol=1e-10)
        assert cost[b] == pytest.approx(np.linalg.norm(y - M @ w), rel=1e-9)


def _parity_inside(geo, posed, p, d) -> bool:  # type: ignore[no-untyped-def]
    """Independent inside test: some geometry crossed an odd number of times behind p."""
    t, g = _brute_hits(geo, posed, p, d)
    return bool(np.any(np.bincount(g[t < -1e-7], minlength=geo.n_geometries) % 2))


def test_sampled_contacts_are_reachable_pushes(talos: cr.RobotModel) -> None:
    """Sampled contacts lie on no other closed surface's inside, push into their own
    surface within the cone, and the localizer's tie-break takes them on the exact line."""
    loc = ContactLocalizer(talos)
    posed = loc.pose(standing_state(talos))
    cs = sample_surface_contacts(loc, posed, np.random.default_rng(8), 60)
    found = 0
    for c in cs:
        d = c.force_base / np.linalg.norm(c.force_base)
        assert not _parity_inside(loc.geometry, posed, c.point_base, d)
        assert d @ c.normal_base <= -np.cos(np.radians(30)) + 1e-9
        hit = loc.entry_on_body(posed, c.point_base, c.force_base, c.body)
        found += hit is not None and np.linalg.norm(hit[0] - c.point_base) < 1e-6
    assert found >= 0.95 * len(cs)  # the rest: true ties (several valid entries on a line)


def test_entry_tiers_and_effective_noise(boxes: cr.RobotModel) -> None:
    """On the box arm: a push from +z enters the top face; from −z the bottom. The
    model-error floor adds in quadrature, per group."""
    loc = ContactLocalizer(boxes)
    posed = loc.pose(rest_state(boxes))
    # link2 spans x in [0.5, 0.8] (joint at 0.5), |y|, |z| ≤ 0.025
    top = loc.entry_on_body(posed, np.array([0.65, 0.0, 0.5]), np.array([0, 0, -1.0]), 2)
    assert top is not None and np.allclose(top[0], [0.65, 0, 0.025], atol=1e-9)
    bottom = loc.entry_on_body(posed, np.array([0.65, 0.0, -0.5]), np.array([0, 0, 1.0]), 2)
    assert bottom is not None and np.allclose(bottom[0], [0.65, 0, -0.025], atol=1e-9)
    assert loc.entry_on_body(posed, np.array([0.65, 0.3, 0.5]), np.array([0, 0, -1.0]), 2) is None
    n = boxes.n
    r_int = np.array([2.0, -4.0])
    r_ext = np.array([0.0, 3.0, 4.0, 6.0, 0.0, 8.0])
    s = loc.effective_noise(np.zeros(n + 6), r_int, r_ext)
    rho = loc.model_error
    np.testing.assert_allclose(s[:n], rho * 4.0)
    np.testing.assert_allclose(s[n : n + 3], rho * 5.0)
    np.testing.assert_allclose(s[n + 3 :], rho * 10.0)
    s2 = loc.effective_noise(np.full(n + 6, 0.1), r_int, r_ext)
    np.testing.assert_allclose(s2[:n], np.hypot(0.1, rho * 4.0))
    with pytest.raises(ContactResidualsError, match="entry_prior"):
        ContactLocalizer(boxes, entry_prior="last")


def test_benchmark_fall_check() -> None:
    """A run in which the base sinks or tilts is flagged at the first bad sample."""
    from contact_residuals.jobs.localization_benchmark import fell

    T = 100
    log = {
        "time": np.arange(T) * 1e-3,
        "base_position": np.tile([0.0, 0.0, 1.0], (T, 1)),
        "base_quaternion": np.tile([0.0, 0.0, 0.0, 1.0], (T, 1)),
    }
    assert fell(log) is None
    log["base_position"][60:, 2] = 0.9
    assert fell(log) == pytest.approx(0.060)
    log["base_position"][:, 2] = 1.0
    a = np.radians(12.0) / 2  # 12° about y from sample 30
    log["base_quaternion"][30:] = [0.0, np.sin(a), 0.0, np.cos(a)]
    assert fell(log) == pytest.approx(0.030)


def test_a_line_that_misses_its_small_body_is_scored_on_its_surface(
    boxes: cr.RobotModel,
) -> None:
    """A downward push 1 mm inside the edge of link2's top face (|y| ≤ 25 mm): r_ext's line
    shifted 3 mm sideways (within its noise) misses link2, and no joint measures the moment
    about x that the shift changes. The fused fit of link2 keeps the shifted line; it is
    scored at link2's nearest edge point (force kept). With no radius for that (the
    behaviour before) link2 is skipped and the base wins with a fit 200 σ off."""
    state = rest_state(boxes)
    f = np.array([0.0, 0.0, -20.0])
    p_link2 = np.array([0.15, 0.024, 0.025])  # link2 frame; x = 0.65 in F0
    r_int, r_ext, _ = pin_point_residuals(boxes, state, [("link2", p_link2, f)])
    shifted = r_ext.copy()
    shifted[:3] = np.cross([0.65, 0.027, 0.025], f)  # the line at y = 27 mm
    noise = np.concatenate([np.full(boxes.n, 0.01), np.full(3, 0.05), np.full(3, 0.5)])
    loc = ContactLocalizer(boxes)
    posed = loc.pose(state)
    assert loc.entry_on_body(posed, np.array([0.65, 0.027, 0.0]), f, 2) is None
    res = loc.localize_posed(posed, r_int, shifted, noise)
    assert res.localized and res.link == "link2", res.reason
    np.testing.assert_allclose(res.point_base, [0.65, 0.025, 0.025], atol=1e-3)
    np.testing.assert_allclose(res.force_base, f, atol=0.5)
    old = ContactLocalizer(boxes)
    old.fused_params[10] = 0.0
    before = old.localize_posed(posed, r_int, shifted, noise)
    assert before.link != "link2" and before.mismatch > 100 > res.mismatch


def test_second_look_never_overrules_the_recent_samples(boxes: cr.RobotModel) -> None:
    """0.4 s of a push on link2, then (flagged throughout) 0.12 s of one on link1: at the end
    a second look (forced, ``second_look=0``) over 0.5 s averages both contacts; the first
    look's candidates exclude its answer, so the recent contact is reported. Taken
    unchecked, the long window's fit names link2."""
    state = rest_state(boxes)
    T = 600
    k_switch = 480
    f = np.array([0.0, 0.0, -20.0])
    ri2, re2, _ = pin_point_residuals(boxes, state, [("link2", np.array([0.2, 0, 0.025]), f)])
    ri1, re1, _ = pin_point_residuals(boxes, state, [("link1", np.array([0.1, 0, 0.025]), f)])
    rng = np.random.default_rng(3)
    first = (np.arange(T) < k_switch)[:, None]
    r_int = np.where(first, ri2, ri1) + rng.normal(0, 0.01, (T, boxes.n))
    r_ext = np.where(first, re2, re1) + rng.normal(0, 0.05, (T, 6))
    r_int[:80], r_ext[:80] = rng.normal(0, 0.01, (80, boxes.n)), rng.normal(0, 0.05, (80, 6))
    log = {
        "time": np.arange(T) * 1e-3,
        "q": np.zeros((T, boxes.n)),
        "base_quaternion": np.tile([0, 0, 0, 1.0], (T, 1)),
        "base_position": np.zeros((T, 3)),
    }
    flags = np.arange(T) >= 80
    sigma = np.concatenate([np.full(boxes.n, 0.01), np.full(6, 0.05)]) / np.sqrt(15)
    kw = {"contact_detected": flags, "window": 0.1, "residual_noise": sigma, "samples": [T - 1]}
    out = localize_log(boxes, log, r_int, r_ext, second_look=0.0, **kw)
    assert out["contact_link"][-1] == "link1"
    np.testing.assert_allclose(out["contact_point_world"][-1], [0.3, 0, 0.025], atol=0.01)
    # what the unchecked long window says: the old contact dominates the average
    loc = ContactLocalizer(boxes)
    xl = np.hstack([r_int, r_ext])[T - 500 :].mean(axis=0)
    long = loc.localize_posed(loc.pose(state), xl[: boxes.n], xl[boxes.n :], np.full(8, 0.01))
    assert long.link == "link2"
