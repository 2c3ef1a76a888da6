"""Contact localization (§VI): exact cases, degenerate cases, geometry, Monte-Carlo runs."""

from __future__ import annotations

import time

import numpy as np
import pytest
from conftest import robot_named
from test_forces import pin_point_residuals

import contact_residuals as cr
from contact_residuals.errors import ContactResidualsError
from contact_residuals.geometry import UP_AXIS_TO_Z, collada_up_axis, robot_geometry
from contact_residuals.localization import (
    ContactLocalizer,
    line_of_action,
    localize_contact,
    localize_log,
    sample_surface_contacts,
)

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


@pytest.mark.parametrize("name", ["talos", "icub", "g1", "romeo"])
def test_geometry_near_link_frames(name: str) -> None:
    if name in ("icub", "romeo"):  # COLLADA meshes
        pytest.importorskip("collada", reason="pycollada is needed for COLLADA meshes")
    robot = robot_named(name)
    geo = robot_geometry(robot)
    assert geo.n_geometries == len(robot.collision) and geo.n_triangles > 100
    for g in range(geo.n_geometries):
        fr = robot.frames[geo.links[g]]
        V = geo.vertices_body(g)
        centre = V.mean(axis=0)
        # every link's collision geometry lies near its own link frame (G1's head mesh is
        # drawn in a frame at the waist: 0.42 m)
        assert np.linalg.norm(centre - fr.body_p_frame) < 0.5, geo.links[g]
    assert np.all(geo.normal.shape == geo.v0.shape)


def test_icub_up_axis_feet_flat() -> None:
    """iCub's COLLADA meshes are Y_UP: rotated into Z-up, each foot lies flat on its sole
    frame (bottom at z ≈ 0, many vertices there) and is long along the sole's x."""
    pytest.importorskip("collada", reason="pycollada is needed for COLLADA meshes")
    robot = robot_named("icub")
    geo = robot_geometry(robot)
    assert collada_up_axis(robot.collision[0].mesh_path) == "Y_UP"
    np.testing.assert_allclose(UP_AXIS_TO_Z["Y_UP"] @ [0, 1.0, 0], [0, 0, 1.0])
    for foot, sole in (("l_foot", "l_sole"), ("r_foot", "r_sole")):
        (g,) = geo.link_geometries(foot)
        fs = robot.frames[sole]
        V = (geo.vertices_body(g) - fs.body_p_frame) @ fs.body_R_frame
        ext = V.max(axis=0) - V.min(axis=0)
        assert abs(V[:, 2].min()) < 0.005
        assert ext[0] > 0.13 and ext[1] < 0.08, ext
        # the sole is a flat face: its triangles with downward normals sit at z_min
        assert np.mean(V[:, 2] < V[:, 2].min() + 0.002) > 0.05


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


def test_pair_localization_two_hands(talos: cr.RobotModel) -> None:
    state = cr.RobotState(
        talos.reference_posture(),
        np.zeros(talos.n),
        np.array([0, 0, 0, 1.0]),
        np.zeros(3),
        np.zeros(3),
    )
    loc = ContactLocalizer(talos)
    posed = loc.pose(state)
    rng = np.random.default_rng(3)
    arm_l = [talos.frame("arm_left_4_link").body]
    arm_r = [talos.frame("arm_right_4_link").body]
    c1 = sample_surface_contacts(loc, posed, rng, 1, bodies=arm_l)[0]
    c2 = sample_surface_contacts(loc, posed, rng, 1, bodies=arm_r)[0]
    r_int, r_ext, _ = pin_point_residuals(
        talos,
        state,
        [(c1.link, c1.point_link, c1.force_base), (c2.link, c2.point_link, c2.force_base)],
    )
    res = loc.localize_pair(state, r_int, r_ext)
    assert res.localized
    assert set(res.bodies.tolist()) == {c1.body, c2.body}
    got = {int(b): p for b, p in zip(res.bodies, res.points_base, strict=True)}
    assert np.linalg.norm(got[c1.body] - c1.point_base) < 0.02
    assert np.linalg.norm(got[c2.body] - c2.point_base) < 0.02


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
    from contact_residuals import localization_benchmark as bl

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
    from contact_residuals.localization import report_section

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
