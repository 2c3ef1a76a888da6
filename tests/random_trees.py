"""Random kinematic trees as URDF files (test helper).

Trees of 1-40 moving bodies with mixed revolute / continuous / prismatic joints about random
(unaligned) axes, random joint placements, random physically valid inertias, and some fixed
links (which Pinocchio and RobotModel merge into their parent body).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    pitch = float(np.arcsin(np.clip(-R[2, 0], -1, 1)))
    roll = float(np.arctan2(R[2, 1], R[2, 2]))
    yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    return roll, pitch, yaw


def _inertial(rng: np.random.Generator) -> str:
    m = float(rng.uniform(0.2, 5.0))
    # principal moments satisfying the triangle inequality, randomly rotated
    a, b, c = rng.uniform(0.3, 1.0, 3) * 0.05
    d = np.array([b + c, a + c, a + b]) * m
    R = _random_rotation(rng)
    Ic = R @ np.diag(d) @ R.T
    com = rng.uniform(-0.1, 0.1, 3)
    return (
        f'<inertial><origin xyz="{com[0]} {com[1]} {com[2]}" rpy="0 0 0"/>'
        f'<mass value="{m}"/><inertia ixx="{Ic[0, 0]}" ixy="{Ic[0, 1]}" ixz="{Ic[0, 2]}" '
        f'iyy="{Ic[1, 1]}" iyz="{Ic[1, 2]}" izz="{Ic[2, 2]}"/></inertial>'
    )


def random_tree_urdf(rng: np.random.Generator, n_bodies: int, fixed_links: int = 2) -> str:
    """URDF text of a random floating tree with ``n_bodies`` jointed bodies."""
    links = ['<link name="base">' + _inertial(rng) + "</link>"]
    joints = []
    names = ["base"]
    for i in range(n_bodies):
        parent = names[int(rng.integers(0, len(names)))]
        name = f"link{i}"
        kind = rng.choice(["revolute", "continuous", "prismatic"], p=[0.5, 0.2, 0.3])
        axis = rng.normal(size=3)
        if rng.random() < 0.4:  # sometimes an aligned axis
            axis = np.eye(3)[int(rng.integers(0, 3))] * rng.choice([-1.0, 1.0])
        axis /= np.linalg.norm(axis)
        xyz = rng.uniform(-0.4, 0.4, 3)
        r, p, y = _rpy(_random_rotation(rng))
        limit = (
            '<limit lower="-3" upper="3" effort="100" velocity="10"/>'
            if kind != "continuous"
            else '<limit effort="100" velocity="10"/>'
        )
        joints.append(
            f'<joint name="j{i}" type="{kind}"><parent link="{parent}"/><child link="{name}"/>'
            f'<origin xyz="{xyz[0]} {xyz[1]} {xyz[2]}" rpy="{r} {p} {y}"/>'
            f'<axis xyz="{axis[0]} {axis[1]} {axis[2]}"/>{limit}</joint>'
        )
        links.append(f'<link name="{name}">' + _inertial(rng) + "</link>")
        names.append(name)
    for k in range(fixed_links):
        parent = names[int(rng.integers(0, len(names)))]
        name = f"fixed{k}"
        xyz = rng.uniform(-0.2, 0.2, 3)
        r, p, y = _rpy(_random_rotation(rng))
        joints.append(
            f'<joint name="fj{k}" type="fixed"><parent link="{parent}"/><child link="{name}"/>'
            f'<origin xyz="{xyz[0]} {xyz[1]} {xyz[2]}" rpy="{r} {p} {y}"/></joint>'
        )
        links.append(f'<link name="{name}">' + _inertial(rng) + "</link>")
    return (
        '<?xml version="1.0"?>\n<robot name="random_tree">' + "".join(links + joints) + "</robot>"
    )


def random_tree(tmp_dir: Path, seed: int, n_bodies: int | None = None, floating: bool = True):  # type: ignore[no-untyped-def]
    """A RobotModel of a random tree written under ``tmp_dir``."""
    from contact_residuals import RobotModel

    rng = np.random.default_rng(seed)
    nb = int(rng.integers(1, 41)) if n_bodies is None else n_bodies
    path = Path(tmp_dir) / f"tree_{seed}.urdf"
    path.write_text(random_tree_urdf(rng, nb))
    return RobotModel.from_urdf(path, floating=floating)
