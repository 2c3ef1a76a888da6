"""Model validation at load time (issue 17): bad URDFs are refused with one line naming the
link/joint and problem, the C++ parser's stderr never reaches the user, inconsistencies are
kept only on request, and a fuzz of URDF mutations never gives a traceback or a silently
wrong model."""

from __future__ import annotations

import os
import re
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from conftest import robot_named
from helpers import make_log
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import contact_residuals as cr
from contact_residuals.cli import main
from contact_residuals.dynamics.robot_files import robot_urdf_path
from contact_residuals.dynamics.validation import (
    INERTIA_ATOL,
    INERTIA_RTOL,
    ModelWarning,
    check_body_inertias,
    check_inertia,
    check_parsed_model,
    inertia_tolerance,
    parser_problems,
    run_capturing_stderr,
)

TALOS = robot_urdf_path("talos").read_text()


def _link_block(text: str, link: str) -> tuple[int, int]:
    start = text.index(f'<link name="{link}"')
    return start, text.index("</link>", start)


def set_in_link(text: str, link: str, attr: str, value: str) -> str:
    """Replace the first ``attr="..."`` inside ``<link name=link>`` (inertial first)."""
    a, b = _link_block(text, link)
    block = re.sub(rf'\b{attr}="[^"]*"', f'{attr}="{value}"', text[a:b], count=1)
    return text[:a] + block + text[b:]


def set_in_joint(text: str, joint: str, attr: str, value: str) -> str:
    a = text.index(f'<joint name="{joint}"')
    b = text.index("</joint>", a)
    block = re.sub(rf'\b{attr}="[^"]*"', f'{attr}="{value}"', text[a:b], count=1)
    return text[:a] + block + text[b:]


def triangle_violation(text: str) -> str:
    """torso_2_link with principal moments 0.1, 0.1, 0.3 kg m^2 (0.1 + 0.1 < 0.3)."""
    values = {"ixx": "0.1", "ixy": "0", "ixz": "0", "iyy": "0.1", "iyz": "0", "izz": "0.3"}
    for attr, value in values.items():
        text = set_in_link(text, "torso_2_link", attr, value)
    return text


def write(tmp_path: Path, text: str, name: str = "robot.urdf") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def one_line_error(rc: int, err: str) -> str:
    assert rc == 2, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    return lines[0]


# ---------------------------------------------------------------------------- the issue's table
ROWS = {
    "nan ixx": (
        lambda t: set_in_link(t, "torso_2_link", "ixx", "nan"),
        ["'torso_2_link'", "ixx is nan"],
    ),
    "inf mass": (
        lambda t: set_in_link(t, "torso_2_link", "value", "inf"),
        ["'torso_2_link'", "mass is inf"],
    ),
    "negative inertia on three links": (
        lambda t: set_in_link(
            set_in_link(
                set_in_link(t, "torso_2_link", "ixx", "-5"), "arm_left_1_link", "ixx", "-5"
            ),
            "leg_right_3_link",
            "ixx",
            "-5",
        ),
        ["'torso_2_link'", "'arm_left_1_link'", "'leg_right_3_link'", "not positive semi-definite"],
    ),
    "negative mass": (
        lambda t: set_in_link(t, "arm_right_4_link", "value", "-2.5"),
        ["'arm_right_4_link'", "mass is -2.5 (must be >= 0)"],
    ),
    "nan in a joint origin": (
        lambda t: set_in_joint(t, "leg_left_4_joint", "xyz", "0 nan 0"),
        ["joint 'leg_left_4_joint'", "origin xyz '0 nan 0' is not finite"],
    ),
    "duplicated joint name": (
        lambda t: t.replace('joint name="leg_left_3_joint"', 'joint name="leg_left_2_joint"', 1),
        ["joint 'leg_left_2_joint'", "defined twice"],
    ),
}


@pytest.fixture(scope="module")
def talos_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    log = make_log(robot_named("talos"), T=6)
    p = tmp_path_factory.mktemp("log") / "log.npz"
    with open(p, "wb") as f:
        np.savez(f, **log)
    return p


@pytest.mark.parametrize("row", list(ROWS))
def test_issue_table_rows_are_refused(
    row: str, tmp_path: Path, talos_log: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    """`estimate --localize` on each bad URDF: one error line at fd level, exit 2, no file."""
    mutate, expected = ROWS[row]
    urdf = write(tmp_path, mutate(TALOS))
    out = tmp_path / "est.npz"
    rc = main(["estimate", str(talos_log), "--robot", str(urdf), "--localize", "--out", str(out)])
    captured = capfd.readouterr()
    line = one_line_error(rc, captured.err)  # the C++ parser's lines were captured too
    for text in expected:
        assert text in line, line
    assert not out.exists()
    with pytest.raises(cr.ContactResidualsError) as info:
        cr.RobotModel.from_urdf(urdf)
    assert "\n" not in str(info.value)


def test_parser_messages_are_folded_into_the_error(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    """urdfdom prints 4 lines to fd 2 for ixx="nan": they appear in the one error line."""
    urdf = write(tmp_path, set_in_link(TALOS, "torso_2_link", "ixx", "nan"))
    with pytest.raises(cr.ContactResidualsError) as info:
        cr.RobotModel.from_urdf(urdf)
    msg = str(info.value)
    assert "the URDF parser said: Inertial: inertia element ixx is not a valid double" in msg
    assert "Could not parse inertial element for Link [torso_2_link]" in msg
    assert "link.cpp" not in msg and "\n" not in msg
    assert capfd.readouterr().err == ""


def test_parser_only_problem_is_an_error(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    """`mass value=" 3 "` is a number to Python but not to urdfdom, which drops the inertial:
    the parser's error is the error (never a dropped element)."""
    urdf = write(tmp_path, set_in_link(TALOS, "torso_2_link", "value", " 3 "))
    with pytest.raises(cr.ContactResidualsError, match=r"mass \[ 3 \] is not a float"):
        cr.RobotModel.from_urdf(urdf)
    assert capfd.readouterr().err == ""


def test_several_problems_in_one_message(tmp_path: Path) -> None:
    text = set_in_link(TALOS, "torso_2_link", "value", "-1")
    text = set_in_joint(text, "arm_left_2_joint", "xyz", "0 0 0")  # first xyz: the origin
    text = text.replace('<axis xyz="0 1 0"', '<axis xyz="0 0 0"', 1)
    with pytest.raises(cr.ContactResidualsError) as info:
        cr.RobotModel.from_urdf(write(tmp_path, text))
    msg = str(info.value)
    assert "link 'torso_2_link': mass is -1" in msg and "axis '0 0 0' is zero" in msg
    assert msg.count(";") >= 1 and "\n" not in msg


def test_capturing_stderr_at_the_file_descriptor_level(capfd: pytest.CaptureFixture[str]) -> None:
    def noisy() -> int:
        os.write(2, b"Error:   something in C++\n         at line 3 in x.cpp\nWarning: w\n")
        return 7

    value, text, exc = run_capturing_stderr(noisy)
    assert value == 7 and exc is None and "something in C++" in text
    assert capfd.readouterr().err == ""
    assert parser_problems(text) == (["something in C++"], ["w"])

    def failing() -> int:
        raise ValueError("bad file")

    value, _, exc = run_capturing_stderr(failing)
    assert value is None and isinstance(exc, ValueError)


# ---------------------------------------------------------------------------- tolerances
def _rotated(moments: list[float], seed: int = 0) -> np.ndarray:
    Q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return Q @ np.diag(moments) @ Q.T


def test_inertia_tolerance_boundaries() -> None:
    a, b = 2e-3, 3e-3
    tol = inertia_tolerance(np.array([a, b, a + b]))
    assert tol == pytest.approx(INERTIA_RTOL * (a + b) + INERTIA_ATOL)
    assert check_inertia(1.0, _rotated([a, b, a + b + 0.5 * tol]), "x") == []  # flat plate
    (p,) = check_inertia(1.0, _rotated([a, b, a + b + 2 * tol]), "x")
    assert p.keepable and "triangle inequality" in p.problem
    tol = inertia_tolerance(np.array([0, 1e-3, 1e-3]))
    assert check_inertia(1.0, _rotated([-0.5 * tol, 1e-3, 1e-3]), "x") == []
    (p,) = check_inertia(1.0, _rotated([-2 * tol, 1e-3, 1e-3]), "x")
    assert not p.keepable and "not positive semi-definite" in p.problem
    # iCub's point masses: zero diagonals with round-off of 1e-20 .. 4e-18 kg m^2
    for I in ([-5.42101e-20, -5.42101e-20, 0], [0, 4.07592e-18, 0]):
        assert check_inertia(0.5, np.diag(I), "icub") == []
    (p,) = check_inertia(0.0, np.diag([1e-3, 1e-3, 1e-3]), "x")
    assert p.keepable and "inertia without mass" in p.problem
    assert check_inertia(0.0, np.zeros((3, 3)), "x") == []  # a massless frame
    (p,) = check_inertia(1.0, np.array([[1, 0.1, 0], [0, 1, 0], [0, 0, 1.0]]), "x")
    assert "not symmetric" in p.problem


def test_body_inertia_and_dropped_element_checks() -> None:
    names = ["base", "b1"]
    mass = np.array([1.0, np.nan])
    com = np.zeros((2, 3))
    Ic = np.stack([np.eye(3), np.eye(3)])
    (p,) = check_body_inertias(names, mass, com, Ic)
    assert p.where == "body 'b1'"
    Ic[0, 0, 0] = -1
    mass[1] = 1
    (p,) = check_body_inertias(names, mass, com, Ic)
    assert p.where == "body 'base'" and "positive semi-definite" in p.problem
    xml = ET.fromstring(
        "<robot name='r'><link name='a'><inertial><mass value='2'/></inertial></link>"
        "<link name='b'/><joint name='j' type='revolute'/></robot>"
    )
    assert check_parsed_model(xml, 2.0, 1) == []
    assert "an inertial was dropped" in check_parsed_model(xml, 0.0, 1)[0]
    assert "a joint was dropped" in check_parsed_model(xml, 2.0, 0)[0]


# ---------------------------------------------------------------------------- inconsistencies
def test_inconsistent_inertia_needs_the_explicit_option(
    tmp_path: Path, talos_log: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    urdf = write(tmp_path, triangle_violation(TALOS))
    with pytest.raises(cr.ContactResidualsError, match="triangle inequality.*allow_inconsistent"):
        cr.RobotModel.from_urdf(urdf)
    with pytest.warns(ModelWarning, match="kept 1 inconsistency") as rec:
        robot = cr.RobotModel.from_urdf(urdf, allow_inconsistent=True)
    assert len(rec) == 1 and "\n" not in str(rec[0].message)
    (w,) = robot.validation_warnings
    assert "link 'torso_2_link'" in w and "triangle inequality" in w
    capfd.readouterr()
    out = tmp_path / "est.npz"
    argv = ["estimate", str(talos_log), "--robot", str(urdf), "--out", str(out), "--no-classical"]
    line = one_line_error(main(argv), capfd.readouterr().err)
    assert "--allow-inconsistent-inertia" in line and not out.exists()
    rc = main([*argv, "--allow-inconsistent-inertia", "--no-progress"])
    err = capfd.readouterr().err
    assert rc == 0 and out.exists(), err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("warning: ") and "torso_2_link" in lines[0]


def test_bundled_robots_load_without_warnings() -> None:
    for name in ("talos", "icub", "g1", "romeo"):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            robot = cr.load_robot(name)
        assert robot.validation_warnings == ()


# ---------------------------------------------------------------------------- shipped URDFs
# example-robot-data's URDFs refused before issue 26 over their inertias: accepted now with one
# warning (negligible placeholders projected), or refused as before (a wrong real inertia).
# Values: (links projected, of which accepted on the joint-torque arm).
ERD_NEGLIGIBLE = {
    "anymal_c_simple_description/urdf/anymal.urdf": (5, 0),  # 4 depth cameras, hatch: 1.5e-3
    "b1_description/urdf/b1-z1.urdf": (1, 1),  # 1e-6 kg base: 7.5e-5 N m
    "go1_description/urdf/go1.urdf": (1, 1),
    "b1_description/urdf/b1.urdf": (1, 1),
    "anymal_b_simple_description/robots/anymal.urdf": (1, 1),
    "anymal_b_simple_description/robots/anymal-kinova.urdf": (1, 1),
    "hyq_description/robots/hyq_no_sensors.urdf": (5, 5),  # base_link, 4 feet: 3.8e-4 N m
    "bolt_description/robots/bolt.urdf": (2, 2),  # massless feet with an inertia
    "tiago_description/robots/tiago.urdf": (2, 2),  # antennas at -3.5e-8 kg m^2
    "tiago_description/robots/tiago_dual.urdf": (2, 2),
    "tiago_description/robots/tiago_no_hand.urdf": (2, 2),
    # finger links: delta 2.4 % .. 6.7 % (refused on the energy), 3.2e-4 N m in all
    "allegro_hand_description/urdf/allegro_left_hand.urdf": (4, 4),
    "allegro_hand_description/urdf/allegro_right_hand.urdf": (4, 4),
}
ERD_REFUSED = {  # seen by a torque sensor (>= 1.2e-2 N m combined) and kinetic energy >= 3 %
    "alex_description/urdf/alex_psyonic_hands.urdf": "'LeftPsyonicAbilityBaseLink': inertia",
    "pr2_description/urdf/pr2.urdf": "'sensor_mount_link': inertia violates the triangle",
    "romeo_description/urdf/romeo_small.urdf": "'RShoulderYawLink': inertia violates",
    "romeo_description/urdf/romeo_laas_small.urdf": "'body': inertia is not positive semi-def",
}


@pytest.mark.parametrize("rel", list(ERD_NEGLIGIBLE))
def test_shipped_placeholders_are_accepted_with_one_warning(
    rel: str, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    """`inspect` and `estimate` on the URDF as shipped: exit 0, one warning line naming the
    projected links; `inspect` lists each of them."""
    urdf = robot_urdf_path("talos").parents[2] / rel
    with pytest.warns(ModelWarning, match="projected the inertia of") as rec:
        robot = cr.RobotModel.from_urdf(urdf)
    assert len(rec) == 1
    links = [c.link for c in robot.projected_inertias]
    assert (len(links), sum(c.arm == "torque" for c in robot.projected_inertias)) == (
        ERD_NEGLIGIBLE[rel]
    )
    assert main(["inspect", "--robot", str(urdf)]) == 0
    out, err = capfd.readouterr()
    assert err.count("\n") == 1 and err.startswith("warning: ") and "negligible" in err, err
    assert all(f"'{lk}'" in err for lk in links)
    assert f"validation: {len(links)} warnings" in out
    for c in robot.projected_inertias:
        assert f"warning: link '{c.link}': " in out and "negligible, projected" in out
        assert f"accepted on the {'joint torques' if c.arm == 'torque' else 'kinetic'}" in out
    log = tmp_path / "log.npz"
    with open(log, "wb") as f:
        np.savez(f, **make_log(robot, T=6, ft_frames=(), truth=False))
    est = tmp_path / "est.npz"
    rc = main(["estimate", str(log), "--robot", str(urdf), "--out", str(est), "--no-progress"])
    err = capfd.readouterr().err
    assert rc == 0 and est.exists(), err
    assert err.count("\n") == 1 and err.startswith("warning: ") and "negligible" in err, err


@pytest.mark.parametrize("rel", list(ERD_REFUSED))
def test_shipped_wrong_inertias_are_still_refused(
    rel: str, capfd: pytest.CaptureFixture[str]
) -> None:
    urdf = robot_urdf_path("talos").parents[2] / rel
    line = one_line_error(main(["inspect", "--robot", str(urdf)]), capfd.readouterr().err)
    assert ERD_REFUSED[rel] in line and "kg m^2" in line


def test_a_small_placeholder_on_talos(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    """A 1e-6 kg placeholder fixed to Talos's torso (Go1's 'base': six entries 1e-6): projected
    with one warning; the same entries of 1e-3 kg m^2 (a 3e-3 change on a 17 kg link) stay the
    error of today, and --allow-inconsistent-inertia keeps them."""
    block = (
        '<link name="placeholder"><inertial><origin xyz="0 0 0" rpy="0 0 0"/>'
        '<mass value="1e-06"/><inertia ixx="{v}" ixy="{v}" ixz="{v}" iyy="{v}" iyz="{v}" '
        'izz="{v}"/></inertial></link><joint name="placeholder_joint" type="fixed">'
        '<parent link="torso_2_link"/><child link="placeholder"/></joint></robot>'
    )
    urdf = write(tmp_path, TALOS.replace("</robot>", block.format(v="1e-06")))
    with pytest.warns(ModelWarning, match="projected the inertia of 1 link .'placeholder'."):
        robot = cr.RobotModel.from_urdf(urdf)
    (c,) = robot.projected_inertias
    assert c.effect < 1e-5
    # ΔI has eigenvalues ±1e-6 kg m^2: 1e-6 (50 rad/s^2 + (5 rad/s)^2) = 7.5e-5 N m
    assert c.arm == "torque" and c.torque == pytest.approx(7.5e-5, rel=1e-6)
    bad = write(tmp_path, TALOS.replace("</robot>", block.format(v="0.1")), "bad.urdf")
    line = one_line_error(main(["inspect", "--robot", str(bad)]), capfd.readouterr().err)
    assert "link 'placeholder': inertia violates the triangle inequality (principal" in line
    assert "--allow-inconsistent-inertia" in line
    assert main(["inspect", "--robot", str(bad), "--allow-inconsistent-inertia"]) == 0
    out, err = capfd.readouterr()
    assert err.count("\n") == 1 and "kept 1 inconsistency" in err


# ---------------------------------------------------------------------------- structure
def _mini(joints: str, links: str = "abc") -> str:
    inertial = (
        "<inertial><mass value='1'/>"
        "<inertia ixx='0.1' ixy='0' ixz='0' iyy='0.1' iyz='0' izz='0.1'/></inertial>"
    )
    body = "".join(f"<link name='{x}'>{inertial}</link>" for x in links)
    return f"<robot name='mini'>{body}{joints}</robot>"


def _j(name: str, parent: str, child: str, kind: str = "revolute") -> str:
    return (
        f"<joint name='{name}' type='{kind}'><parent link='{parent}'/><child link='{child}'/>"
        "<axis xyz='0 0 1'/><limit lower='-1' upper='1' effort='1' velocity='1'/></joint>"
    )


@pytest.mark.parametrize(
    ("joints", "expected"),
    [
        (_j("j1", "a", "b"), "found 2 roots ('a', 'c')"),
        (_j("j1", "a", "b") + _j("j2", "c", "b") + _j("j3", "a", "c"), "child of two joints"),
        (_j("j1", "a", "b") + _j("j2", "b", "c") + _j("j3", "c", "b"), "child of two joints"),
        (_j("j1", "a", "b") + _j("j2", "b", "d"), "child link 'd' does not exist"),
        (_j("j1", "a", "b") + _j("j2", "b", "c", "floating"), "unsupported type 'floating'"),
        (
            _j("j1", "a", "b") + _j("j2", "b", "c").replace("upper='1'", "upper='-2'"),
            "lower -1 > upper -2",
        ),
        (_j("j1", "a", "b") + _j("j1", "b", "c"), "joint 'j1': is defined twice"),
    ],
)
def test_one_tree(
    joints: str, expected: str, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(cr.ContactResidualsError) as info:
        cr.RobotModel.from_urdf(write(tmp_path, _mini(joints)))
    assert expected in str(info.value) and "\n" not in str(info.value)
    assert capfd.readouterr().err == ""


def test_loop_without_a_second_parent(tmp_path: Path) -> None:
    text = _mini(_j("j1", "b", "c") + _j("j2", "c", "b"), links="abc")
    with pytest.raises(cr.ContactResidualsError, match="kinematic loop"):
        cr.RobotModel.from_urdf(write(tmp_path, text))


# ---------------------------------------------------------------------------- inspect
def test_inspect(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    assert main(["inspect", "--robot", "talos"]) == 0
    out, err = capfd.readouterr()
    assert err == ""
    assert "root link (F0): base_link" in out and "32 moving joints" in out
    assert "total mass 90.27 kg" in out and "leg_left_4_joint" in out
    assert "F/T sensor candidates: wrist_left_ft_joint, wrist_left_ft_link" in out
    assert "left_sole_link" in out and "IMU candidates: imu_joint, imu_link" in out
    assert "0 missing" in out and "validation: no problems" in out
    # a copy with one mesh that cannot be found, and an inconsistency kept on request
    text = TALOS.replace("meshes/torso/torso_2_collision.STL", "meshes/torso/gone.STL")
    text = triangle_violation(text)
    urdf = write(tmp_path, text, "talos_reduced.urdf")
    one_line_error(main(["inspect", "--robot", str(urdf)]), capfd.readouterr().err)
    assert main(["inspect", "--robot", str(urdf), "--allow-inconsistent-inertia"]) == 0
    out, err = capfd.readouterr()
    assert "1 missing" in out and "missing: link 'torso_2_link': collision mesh" in out
    assert "gone.STL" in out and "tried" in out
    assert "validation: 1 warnings" in out and "triangle inequality" in out
    assert err.startswith("warning: ") and err.count("\n") == 1
    (tmp_path / "cal").mkdir()
    (tmp_path / "cal" / "robot.urdf").write_text(TALOS)
    assert main(["inspect", "--robot", str(tmp_path / "cal")]) == 0  # a calibration directory
    assert "robot talos" in capfd.readouterr().out
    line = one_line_error(main(["inspect", "--robot", str(tmp_path)]), capfd.readouterr().err)
    assert "has no robot.urdf" in line


# ---------------------------------------------------------------------------- fuzz
BAD_SCALARS = ["nan", "inf", "-inf", "abc", "", "1e999", "1,5"]
BAD_VECTORS = ["nan 0 0", "0 inf 0", "1 2", "a b c", "", "1 2 3 4", "0 0 1e999"]
NUMERIC = {
    "mass": "value",
    "inertia": "ixx ixy ixz iyy iyz izz",
    "origin": "xyz rpy",
    "axis": "xyz",
    "limit": "lower upper effort velocity",
    "box": "size",
    "cylinder": "radius length",
    "sphere": "radius",
    "mesh": "scale",
}
VECTOR_ATTRS = {"xyz", "rpy", "size", "scale"}
TREE = ET.fromstring(TALOS)
# every numeric attribute of the Talos URDF, with the name of the link or joint holding it
TARGETS: list[tuple[int, str, str]] = []  # (element index in iter order, attribute, owner)
_INDEX = {id(e): i for i, e in enumerate(TREE.iter())}
for _owner in [*TREE.findall("link"), *TREE.findall("joint")]:
    _name = f"{_owner.tag} '{_owner.get('name')}'"
    for _el in _owner.iter():
        for _attr in NUMERIC.get(_el.tag, "").split():
            if _el.get(_attr) is not None:
                TARGETS.append((_INDEX[id(_el)], _attr, _name))
OWNERS = [*TREE.findall("link"), *TREE.findall("joint")]


def _mutate(data: st.DataObject) -> tuple[ET.Element, bool, str]:
    """A mutated copy of Talos, whether the mutation is invalid for sure, and the element
    whose name the error must carry ('' when any)."""
    root = ET.fromstring(TALOS)
    elements = list(root.iter())
    kind = data.draw(
        st.sampled_from(["bad_number", "any_number", "remove", "duplicate", "reparent", "type"])
    )
    if kind in ("bad_number", "any_number"):
        idx, attr, owner = data.draw(st.sampled_from(TARGETS))
        el = elements[idx]
        if kind == "bad_number":
            value = data.draw(st.sampled_from(BAD_VECTORS if attr in VECTOR_ATTRS else BAD_SCALARS))
        elif attr in VECTOR_ATTRS:
            v = data.draw(st.lists(st.floats(-2, 2), min_size=3, max_size=3))
            value = " ".join(repr(x) for x in v)
        else:
            value = repr(data.draw(st.floats(-3, 3)))
        el.set(attr, value)
        return root, kind == "bad_number", owner
    owner_el = data.draw(st.sampled_from(OWNERS))
    name = f"{owner_el.tag} '{owner_el.get('name')}'"
    target = [e for e in root.iter(owner_el.tag) if e.get("name") == owner_el.get("name")][0]
    if kind == "remove":
        children = [c for c in target.iter() if c is not target]
        if not children:
            return root, False, ""
        victim = data.draw(st.sampled_from(children))
        for parent in target.iter():
            if victim in list(parent):
                parent.remove(victim)
        return root, False, ""
    if kind == "duplicate":
        other = data.draw(
            st.sampled_from([e for e in root.findall(owner_el.tag) if e is not target])
        )
        other.set("name", target.get("name", ""))
        return root, True, name
    if kind == "reparent":  # a joint gets another existing link as its child
        joints = root.findall("joint")
        j = data.draw(st.sampled_from(joints))
        link = data.draw(st.sampled_from(root.findall("link"))).get("name", "")
        child = j.find("child")
        assert child is not None
        same = child.get("link") == link
        child.set("link", link)
        return root, not same, ""
    j = data.draw(st.sampled_from(root.findall("joint")))
    new = data.draw(st.sampled_from(["floating", "planar", "revolute", "fixed", "bogus", ""]))
    invalid = new in ("floating", "planar", "bogus", "")
    j.set("type", new)
    return root, invalid, f"joint '{j.get('name')}'" if invalid else ""


def _xml_mass(root: ET.Element) -> float:
    return sum(float(m.get("value", "0")) for m in root.findall("link/inertial/mass"))


@settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(data=st.data())
def test_fuzz_urdf_mutations(
    data: st.DataObject, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    root, invalid, owner = _mutate(data)
    path = tmp_path / "fuzz.urdf"
    ET.ElementTree(root).write(path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ModelWarning)
            robot = cr.RobotModel.from_urdf(path)
    except cr.ContactResidualsError as exc:
        msg = str(exc)
        assert "\n" not in msg and msg.startswith("URDF ")
        assert owner in msg, msg
        assert capfd.readouterr().err == ""
        return
    assert not invalid, "an invalid URDF was accepted"
    assert capfd.readouterr().err == ""
    # accepted: nothing was dropped and every array is finite (independent of the validator)
    assert robot.total_mass == pytest.approx(_xml_mass(root), rel=1e-12, abs=1e-12)
    assert robot.n == sum(1 for j in root.findall("joint") if j.get("type") != "fixed")
    assert {lk.get("name") for lk in root.findall("link")} <= set(robot.frames)
    for arr in (robot.inertia, robot.S, robot.X_T_E, robot.X_T_r, robot.mass):
        assert np.all(np.isfinite(arr))
    for b in range(robot.nbodies):
        assert np.linalg.eigvalsh(robot.inertia[b]).min() > -1e-9


def test_fuzz_through_the_command_line(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    """A seeded sample of bad values through `inspect`: exit 2 and one error line each."""
    rng = np.random.default_rng(17)
    for k in range(12):
        idx, attr, owner = TARGETS[int(rng.integers(len(TARGETS)))]
        root = ET.fromstring(TALOS)
        pool = BAD_VECTORS if attr in VECTOR_ATTRS else BAD_SCALARS
        list(root.iter())[idx].set(attr, pool[int(rng.integers(len(pool)))])
        path = tmp_path / f"bad{k}.urdf"
        ET.ElementTree(root).write(path)
        line = one_line_error(main(["inspect", "--robot", str(path)]), capfd.readouterr().err)
        assert owner in line
