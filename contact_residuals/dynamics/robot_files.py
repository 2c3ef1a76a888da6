"""Where robot files are: the robots bundled with example-robot-data (URDF, SRDF, standing
posture, feet) and the resolution of ``package://NAME/...`` URIs the way ROS users expect
(the URDF's ancestors, ``ROS_PACKAGE_PATH``, ``AMENT_PREFIX_PATH/share``, the installed
example-robot-data).
"""

from __future__ import annotations

import os
import re
import sys
import sysconfig
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from contact_residuals.errors import ContactResidualsError

Array = NDArray[np.float64]

__all__ = [
    "ROBOTS",
    "RobotEntry",
    "list_robots",
    "robot_urdf_path",
    "robot_info",
    "example_robot_data_dir",
    "package_uri_candidates",
    "resolve_package_uri",
]


@dataclass(frozen=True)
class RobotEntry:
    """A bundled robot from example-robot-data."""

    urdf: str
    srdf: str | None = None
    posture: str | None = None
    feet: tuple[str, ...] = ()
    description: str = ""
    robot_name: str = ""  # the URDF's <robot name>: a copied URDF is recognised by it
    foot_kind: str = "sole"  # "sole": flat soles, 6-D wrenches; "point": point feet, 3-D forces
    foot_ft: bool = True  # F/T sensors at the feet (as the robot is sold)
    base: str = "floating"  # "fixed": an arm on its mount (its URDF's root is a link)


ROBOTS: dict[str, RobotEntry] = {
    "talos": RobotEntry(
        "talos_data/robots/talos_reduced.urdf",
        "talos_data/srdf/talos.srdf",
        "half_sitting",
        ("left_sole_link", "right_sole_link"),
        "PAL Robotics TALOS, reduced model (32 joints, 90 kg)",
        "talos",
    ),
    "icub": RobotEntry(
        "icub_description/robots/icub_reduced.urdf",
        "icub_description/srdf/icub.srdf",
        "half_sitting",
        ("l_sole", "r_sole"),
        "IIT iCub, reduced model (29 joints, 28 kg)",
        "iCub",
    ),
    "g1": RobotEntry(
        "g1_description/urdf/g1_29dof_rev_1_0.urdf",
        None,
        None,
        ("left_ankle_roll_link", "right_ankle_roll_link"),
        "Unitree G1, 29 DoF (33 kg)",
        "g1_29dof_rev_1_0",
        foot_ft=False,  # the real G1 has none; simulated logs may carry ft_* keys
    ),
    "romeo": RobotEntry(
        "romeo_description/urdf/romeo.urdf",
        "romeo_description/srdf/romeo.srdf",
        "half_sitting",
        ("l_sole", "r_sole"),
        "Aldebaran Romeo (55 joints, massless fingers)",
        "romeo",
    ),
    # fixed-base arms: their URDF's root is the base link, mounted upright at the world origin
    "panda": RobotEntry(
        "panda_description/urdf/panda.urdf",
        "panda_description/srdf/panda.srdf",
        "default",
        (),
        "Franka Emika Panda, fixed base (7 joints + 2 fingers, 18 kg)",
        foot_ft=False,
        base="fixed",
    ),
    "ur5": RobotEntry(
        "ur_description/urdf/ur5_robot.urdf",
        None,
        None,
        (),
        "Universal Robots UR5, fixed base (6 joints, 21 kg)",
        foot_ft=False,
        base="fixed",
    ),
    "ur10": RobotEntry(
        "ur_description/urdf/ur10_robot.urdf",
        None,
        None,
        (),
        "Universal Robots UR10, fixed base (6 joints, 33 kg)",
        foot_ft=False,
        base="fixed",
    ),
    # Quadrupeds: four point feet (the foot frames are the centres of the foot spheres the
    # simulator puts there), no foot F/T sensors (the robots as sold have none).
    "go2": RobotEntry(
        "go2_description/urdf/go2.urdf",
        "go2_description/srdf/go2.srdf",
        "standing",
        ("FL_foot", "FR_foot", "RL_foot", "RR_foot"),
        "Unitree Go2 quadruped (12 joints, 16 kg)",
        "go2_description",
        foot_kind="point",
        foot_ft=False,
    ),
    "anymal-c": RobotEntry(
        "anymal_c_simple_description/urdf/anymal.urdf",
        "anymal_c_simple_description/srdf/anymal.srdf",
        "standing",
        ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT"),
        "ANYbotics ANYmal C quadruped, simple model (12 joints, 52 kg)",
        "",  # ANYmal B's URDF has the same <robot name>: no copy is taken for this one
        foot_kind="point",
        foot_ft=False,
    ),
    "solo12": RobotEntry(
        "solo_description/robots/solo12.urdf",
        "solo_description/srdf/solo.srdf",
        "standing",
        ("FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"),
        "ODRI Solo12 quadruped (12 joints, 2.5 kg)",
        "",  # Solo8's URDF has the same <robot name>
        foot_kind="point",
        foot_ft=False,
    ),
    "b1-z1": RobotEntry(
        "b1_description/urdf/b1-z1.urdf",
        "b1_description/srdf/b1-z1.srdf",
        "standing_with_arm_up",
        ("FL_foot", "FR_foot", "RL_foot", "RR_foot"),
        "Unitree B1 quadruped with a Z1 arm (18 joints and a gripper, 61 kg)",
        "",  # B1's URDF without the arm has the same <robot name>
        foot_kind="point",
        foot_ft=False,
    ),
}


def example_robot_data_dir() -> Path:
    """The ``robots/`` folder installed by the example-robot-data wheel (cmeel prefix)."""
    candidates = [Path(p) for p in sys.path if p] + [Path(sysconfig.get_paths()["purelib"])]
    for c in candidates:
        d = c / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
        if d.is_dir():
            return d
    raise ContactResidualsError(
        "example-robot-data is not installed (pip install example-robot-data)"
    )


def list_robots() -> list[str]:
    """Names accepted by :func:`load_robot`."""
    return sorted(ROBOTS)


def robot_info(name: str) -> RobotEntry:
    """The registry entry of a bundled robot (URDF, SRDF, standing posture, feet)."""
    key = name.lower()
    if key not in ROBOTS:
        raise ContactResidualsError(
            f"unknown robot {name!r}; bundled robots: {', '.join(list_robots())}"
        )
    return ROBOTS[key]


def robot_urdf_path(name: str) -> Path:
    """Absolute path of a bundled robot's URDF."""
    return example_robot_data_dir() / robot_info(name).urdf


def package_uri_candidates(uri: str, urdf_path: Path) -> list[Path]:
    """Every path ``uri`` may denote, in the order they are tried.

    ``package://NAME/REST`` is looked for as ROS tools do, in this order: the URDF's ancestor
    folders (a folder called NAME, or one holding NAME), every entry of ``ROS_PACKAGE_PATH``
    (the entry itself called NAME, or holding NAME), ``PREFIX/share/NAME`` for every entry of
    ``AMENT_PREFIX_PATH``, and the installed example-robot-data (its ``share`` folder is a
    package root, its ``robots`` folder too for URDFs naming ``package://talos_data/...``).
    ``file://`` and relative paths have one candidate (relative to the URDF's folder).
    """
    if uri.startswith("file://"):
        return [Path(uri[len("file://") :])]
    if not uri.startswith("package://"):
        p = Path(uri)
        return [p if p.is_absolute() else (urdf_path.parent / p).resolve()]
    pkg, _, rel = uri[len("package://") :].partition("/")
    out: list[Path] = []

    def inside(root: Path) -> None:
        if root.name == pkg or _package_name(root) == pkg:  # ROS: package.xml names it
            out.append(root / rel)
        out.append(root / pkg / rel)

    for folder in urdf_path.resolve().parents:
        inside(folder)
    for entry in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep):
        if entry:
            inside(Path(entry))
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            out.append(Path(prefix) / "share" / pkg / rel)
    try:
        robots = example_robot_data_dir()
        out += [robots.parent.parent / pkg / rel, robots / pkg / rel]
    except ContactResidualsError:
        pass
    return list(dict.fromkeys(out))  # unique, in order


def _package_name(folder: Path) -> str | None:
    """The ``<name>`` of ``folder/package.xml`` (a ROS package whose folder is named
    otherwise, e.g. ``URe/`` holding ``ur_e_description``), or None."""
    try:
        text = (folder / "package.xml").read_text(errors="replace")
    except OSError:
        return None
    m = re.search(r"<name>\s*([^<\s]+)\s*</name>", text)
    return m.group(1) if m else None


def resolve_package_uri(uri: str, urdf_path: Path) -> str:
    """Resolve ``package://NAME/REST`` (or ``file://``/relative) to an existing file.

    Args:
        uri: a URDF mesh ``filename``.
        urdf_path: the URDF file (its folder and ancestors are package roots).

    Returns:
        The absolute path of the first existing candidate (see :func:`package_uri_candidates`).

    Raises:
        ContactResidualsError: no candidate exists; the message lists every place tried.
    """
    if not uri:
        raise ContactResidualsError(f"URDF {urdf_path}: a mesh has an empty filename")
    cands = package_uri_candidates(uri, Path(urdf_path))
    for c in cands:
        if c.is_file():
            return str(c)
    hint = (
        " (set ROS_PACKAGE_PATH to the folder holding the package, or install it)"
        if uri.startswith("package://")
        else ""
    )
    raise ContactResidualsError(
        f"mesh {uri} of URDF {urdf_path} not found; tried {len(cands)} place"
        f"{'s' if len(cands) > 1 else ''}: {', '.join(str(c) for c in cands)}{hint}"
    )
