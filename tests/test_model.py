"""RobotModel: bundled robots, URDF parsing, frames, collision geometry, bad input."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import robot_named

import contact_residuals as cr
from contact_residuals.dynamics.model import example_robot_data_dir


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
        cr.RobotModel.from_urdf(fixed)
    arm = cr.RobotModel.from_urdf(fixed, floating=False)
    assert arm.n == 1 and not arm.floating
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
