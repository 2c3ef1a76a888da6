"""RobotModel: bundled robots, URDF parsing, frames, collision geometry, bad input."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import robot_named

import contact_residuals as cr
from contact_residuals.dynamics.robot_files import example_robot_data_dir


def test_list_and_load_bundled_robots() -> None:
    names = cr.list_robots()
    assert {"talos", "icub", "g1", "romeo"} <= set(names)
    expected_n = {"talos": 32, "icub": 29, "g1": 29, "romeo": 55}
    for name, n in expected_n.items():
        robot = robot_named(name)
        assert robot.n == n
        assert robot.floating and robot.parent[0] == -1
        assert np.all(robot.parent[1:] < np.arange(1, n + 1))
        assert robot.total_mass == pytest.approx(
            sum(i.mass for i in robot.pinocchio_model.inertias)
        )
        for f in robot.feet:
            assert f in robot.frames


def test_tree_arrays_match_pinocchio() -> None:
    robot = robot_named("icub")  # has unaligned revolute axes
    pm = robot.pinocchio_model
    pd = pm.createData()
    q = np.random.default_rng(0).uniform(-1, 1, robot.n)
    state = cr.RobotState(q, np.zeros(robot.n), [0, 0, 0, 1], np.zeros(3), np.zeros(3))
    qp, _ = robot.pinocchio_configuration(state)
    pin.framesForwardKinematics(pm, pd, qp)
    from contact_residuals.dynamics.floating_base import floating_base_terms

    T = floating_base_terms(robot, state)
    for name, fr in robot.frames.items():
        fid = pm.getFrameId(name)
        p = T.body_p[fr.body] + T.body_R[fr.body] @ fr.body_p_frame
        R = T.body_R[fr.body] @ fr.body_R_frame
        assert np.allclose(p, pd.oMf[fid].translation, atol=1e-12), name
        assert np.allclose(R, pd.oMf[fid].rotation, atol=1e-12), name
    assert robot.joint_names == tuple(pm.names[2:])


def test_collision_geometry_references() -> None:
    robot = robot_named("talos")
    assert len(robot.collision) > 30
    links = {c.link for c in robot.collision}
    assert "torso_2_link" in links
    for c in robot.collision:
        fr = robot.frame(c.link)
        assert c.body == fr.body
        assert np.allclose(c.body_p_geom, fr.body_p_frame + fr.body_R_frame @ c.link_p_geom)
        if c.kind == "mesh":
            assert c.mesh_path.endswith((".STL", ".stl", ".dae", ".obj"))
            from pathlib import Path

            assert Path(c.mesh_path).is_file(), c.mesh_path


def test_reference_posture() -> None:
    robot = robot_named("talos")
    q = robot.reference_posture()
    assert q[robot.joint_index("leg_left_4_joint")] == pytest.approx(0.859395)


def test_bad_input(tmp_path) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(cr.ContactResidualsError, match="unknown robot"):
        cr.load_robot("no_such_robot")
    with pytest.raises(cr.ContactResidualsError, match="not found"):
        cr.RobotModel.from_urdf(tmp_path / "missing.urdf")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot")
    with pytest.raises(cr.ContactResidualsError, match="does not parse"):
        cr.RobotModel.from_urdf(bad)
    fixed = tmp_path / "fixed.urdf"
    fixed.write_text(
        "<robot name='arm'><link name='world'/><link name='l1'><inertial><mass value='1'/>"
        "<inertia ixx='1' ixy='0' ixz='0' iyy='1' iyz='0' izz='1'/></inertial></link>"
        "<joint name='j' type='revolute'><parent link='world'/><child link='l1'/>"
        "<axis xyz='0 0 1'/><limit lower='-1' upper='1' effort='1' velocity='1'/></joint></robot>"
    )
    with pytest.raises(cr.ContactResidualsError, match="floating-base robot is required"):
        cr.RobotModel.from_urdf(fixed, floating=True)
    arm = cr.RobotModel.from_urdf(fixed, floating=False)
    assert arm.n == 1 and not arm.floating
    assert not cr.RobotModel.from_urdf(fixed).floating  # fixed to the world: a fixed base
    planar = tmp_path / "planar.urdf"
    planar.write_text(fixed.read_text().replace("world", "base").replace("revolute", "planar"))
    with pytest.raises(cr.ContactResidualsError, match="unsupported type 'planar'"):
        cr.RobotModel.from_urdf(planar)
    robot = robot_named("talos")
    with pytest.raises(cr.ContactResidualsError, match="unknown frame"):
        robot.frame("nope")
    with pytest.raises(cr.ContactResidualsError, match="unknown joint"):
        robot.joint_index("nope")


def test_load_robot_accepts_a_urdf_path() -> None:
    path = example_robot_data_dir() / "talos_data/robots/talos_reduced.urdf"
    robot = cr.load_robot(str(path))
    assert robot.n == 32


# ---------------------------------------------------------------------------- package:// paths
def _no_ros_paths(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)


@pytest.mark.parametrize("name", ["talos", "icub", "g1"])
def test_copied_urdf_keeps_its_collision_meshes(
    name: str, tmp_path, monkeypatch: pytest.MonkeyPatch
) -> None:  # type: ignore[no-untyped-def]
    """A URDF copied out of example-robot-data finds its package:// meshes in the install."""
    from contact_residuals.contacts.geometry import geometry_mesh
    from contact_residuals.dynamics.robot_files import robot_urdf_path

    _no_ros_paths(monkeypatch)
    bundled = robot_named(name)
    copy = tmp_path / "elsewhere" / robot_urdf_path(name).name
    copy.parent.mkdir()
    copy.write_text(robot_urdf_path(name).read_text())
    robot = cr.load_robot(str(copy))
    meshes = [c for c in robot.collision if c.kind == "mesh"]
    assert meshes and not [c.mesh_error for c in meshes if c.mesh_error]
    assert [c.mesh_path for c in robot.collision] == [c.mesh_path for c in bundled.collision]
    assert robot.name == name and robot.feet == bundled.feet  # recognised by <robot name>
    assert np.array_equal(robot.reference_posture(), bundled.reference_posture())
    V, F = geometry_mesh(meshes[0])  # iCub: a COLLADA file
    assert V.shape[1] == 3 and F.shape[0] > 10
    if name == "icub":
        assert meshes[0].mesh_path.endswith(".dae")


def _box_robot(mesh_uri: str) -> str:
    return (
        "<robot name='box'><link name='base'><inertial><mass value='1'/>"
        "<inertia ixx='0.1' ixy='0' ixz='0' iyy='0.1' iyz='0' izz='0.1'/></inertial>"
        f"<collision><geometry><mesh filename='{mesh_uri}'/></geometry></collision></link>"
        "</robot>"
    )


def _stl(path) -> None:  # type: ignore[no-untyped-def]
    import trimesh

    path.parent.mkdir(parents=True, exist_ok=True)
    trimesh.creation.box(extents=[0.1, 0.2, 0.3]).export(str(path))


def test_package_uri_search_order(tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:  # type: ignore[no-untyped-def]
    """Ancestors of the URDF, every ROS_PACKAGE_PATH entry, AMENT_PREFIX_PATH/share."""
    from contact_residuals.dynamics.robot_files import resolve_package_uri

    _no_ros_paths(monkeypatch)
    uri = "package://my_robot/meshes/box.stl"
    # 1. the URDF lives inside the package
    inside = tmp_path / "ws" / "my_robot" / "urdf" / "r.urdf"
    _stl(tmp_path / "ws" / "my_robot" / "meshes" / "box.stl")
    inside.parent.mkdir(parents=True)
    inside.write_text(_box_robot(uri))
    robot = cr.RobotModel.from_urdf(inside)
    assert robot.collision[0].mesh_path == str(tmp_path / "ws/my_robot/meshes/box.stl")
    # 2. a folder next to the package in a workspace
    sibling = tmp_path / "ws" / "other" / "r.urdf"
    sibling.parent.mkdir()
    assert resolve_package_uri(uri, sibling) == str(tmp_path / "ws/my_robot/meshes/box.stl")
    # 3. the second ROS_PACKAGE_PATH entry holds the package
    away = tmp_path / "away" / "r.urdf"
    away.parent.mkdir()
    _stl(tmp_path / "ros" / "src" / "my_robot" / "meshes" / "box.stl")
    monkeypatch.setenv("ROS_PACKAGE_PATH", f"{tmp_path / 'nothing'}:{tmp_path / 'ros' / 'src'}")
    assert resolve_package_uri(uri, away) == str(tmp_path / "ros/src/my_robot/meshes/box.stl")
    # 4. the entry is the package folder itself
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path / "ros" / "src" / "my_robot"))
    assert resolve_package_uri(uri, away) == str(tmp_path / "ros/src/my_robot/meshes/box.stl")
    # 4b. a package folder named otherwise: its package.xml names it (the UR10e data's URe/)
    renamed = tmp_path / "data" / "URe"
    _stl(renamed / "meshes" / "box.stl")
    (renamed / "package.xml").write_text("<package><name> my_robot </name></package>")
    (renamed / "urdf").mkdir()
    assert resolve_package_uri(uri, renamed / "urdf" / "r.urdf") == str(renamed / "meshes/box.stl")
    # 5. ROS 2: AMENT_PREFIX_PATH/share
    monkeypatch.delenv("ROS_PACKAGE_PATH")
    _stl(tmp_path / "install" / "share" / "my_robot" / "meshes" / "box.stl")
    monkeypatch.setenv("AMENT_PREFIX_PATH", f"/nonexistent:{tmp_path / 'install'}")
    assert resolve_package_uri(uri, away) == str(tmp_path / "install/share/my_robot/meshes/box.stl")
    # relative and file:// paths
    assert resolve_package_uri("../ws/my_robot/meshes/box.stl", away) == str(
        tmp_path / "ws/my_robot/meshes/box.stl"
    )
    f = tmp_path / "ws/my_robot/meshes/box.stl"
    assert resolve_package_uri(f"file://{f}", away) == str(f)


def test_missing_mesh_lists_every_place_tried(tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:  # type: ignore[no-untyped-def]
    from contact_residuals.contacts.geometry import geometry_mesh
    from contact_residuals.dynamics.robot_files import resolve_package_uri

    urdf = tmp_path / "a" / "b" / "r.urdf"
    urdf.parent.mkdir(parents=True)
    urdf.write_text(_box_robot("package://no_such_pkg/meshes/m.stl"))
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path / "rospath"))
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "prefix"))
    robot = cr.RobotModel.from_urdf(urdf)  # the model loads: meshes are needed only later
    (geom,) = robot.collision
    assert geom.mesh_path == "" and geom.mesh_error
    with pytest.raises(cr.ContactResidualsError) as info:
        geometry_mesh(geom)
    msg = str(info.value)
    assert "\n" not in msg and "link 'base'" in msg and "no_such_pkg/meshes/m.stl" in msg
    for place in [
        tmp_path / "a" / "b" / "no_such_pkg" / "meshes" / "m.stl",
        tmp_path / "a" / "no_such_pkg" / "meshes" / "m.stl",
        tmp_path / "rospath" / "no_such_pkg" / "meshes" / "m.stl",
        tmp_path / "prefix" / "share" / "no_such_pkg" / "meshes" / "m.stl",
        example_robot_data_dir().parent.parent / "no_such_pkg" / "meshes" / "m.stl",
    ]:
        assert str(place) in msg
    with pytest.raises(cr.ContactResidualsError, match="tried 1 place: .*missing.stl"):
        resolve_package_uri("missing.stl", urdf)
