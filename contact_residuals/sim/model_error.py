"""Model error of the simulated robot: the "true" robot differs from its URDF.

The estimator is given the nominal URDF; the simulator runs a robot whose link inertials are
perturbed (seeded), whose joints have viscous + Coulomb friction and whose F/T sensors read
with constant offsets (the scenario's ``[model_error]`` table, see :mod:`.scenario`).

Perturbations per URDF link with mass > 0: mass × (1 + U(−a, a)); CoM moved by ``com`` m in a
uniformly random direction; the principal second moments of the mass density (the
eigenvalues of Σ = ½ tr(Ī) 1 − Ī, about the CoM) × (1 + U(−b, b)), which keeps the inertia
physically consistent (positive definite, triangle inequalities) and changes Ī by about ±b.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.dynamics.calibrated import RobotCalibration
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.dynamics.robot_files import resolve_package_uri

__all__ = ["ModelError", "perturb_inertials", "friction_torque", "true_robot_model"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ModelError:
    """The scenario's ``[model_error]`` table (all zero: the simulated robot is the URDF).

    Attributes:
        seed: seed of the inertial perturbation and of random F/T offsets.
        mass: relative bound a of the link mass changes.
        com: CoM displacement per link, m.
        inertia: relative bound b of the principal second-moment changes.
        viscous, coulomb: joint friction per joint name or one value for all (N·m·s/rad, N·m).
        coulomb_velocity_scale: s of τ_c = c tanh(q̇ / s), rad/s.
        ft_force_offset, ft_moment_offset: per sensor frame a fixed offset (3,) in the sensor
            frame, or one bound for random components U(−x, x) (N, N·m).
    """

    seed: int = 0
    mass: float = 0.0
    com: float = 0.0
    inertia: float = 0.0
    viscous: dict[str, float] | float = 0.0
    coulomb: dict[str, float] | float = 0.0
    coulomb_velocity_scale: float = 0.01
    ft_force_offset: dict[str, list[float]] | float = 0.0
    ft_moment_offset: dict[str, list[float]] | float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def perturbs_inertia(self) -> bool:
        return self.mass > 0 or self.com > 0 or self.inertia > 0


def perturb_inertials(
    inertials: dict[str, tuple[float, Array, Array]], err: ModelError
) -> dict[str, tuple[float, Array, Array]]:
    """Perturbed (mass, CoM, inertia about the CoM) per link (links in sorted order, seeded).

    Args:
        inertials: per URDF link (mass, CoM in the link frame, inertia about the CoM).
        err: the model error.
    """
    rng = np.random.default_rng(err.seed)
    out: dict[str, tuple[float, Array, Array]] = {}
    for name in sorted(inertials):
        m, c, I = inertials[name]
        du = rng.uniform(-1.0, 1.0, size=4)
        d = rng.normal(size=3)
        if m <= 0.0:
            out[name] = (m, c, I)
            continue
        m2 = m * (1.0 + err.mass * du[0])
        c2 = c + err.com * d / max(float(np.linalg.norm(d)), 1e-12)
        Sig = 0.5 * np.trace(I) * np.eye(3) - I
        w, V = np.linalg.eigh(0.5 * (Sig + Sig.T))
        w = np.maximum(w, 0.0) * (1.0 + err.inertia * du[1:4])
        Sig2 = (V * w) @ V.T
        I2 = np.trace(Sig2) * np.eye(3) - Sig2
        out[name] = (float(m2), c2, 0.5 * (I2 + I2.T))
    return out


def friction_torque(viscous: Array, coulomb: Array, scale: float, dq: Array) -> Array:
    """τ_μ = b q̇ + c tanh(q̇ / s) (n,): the torque friction takes from the motors."""
    return viscous * dq + coulomb * np.tanh(dq / scale)


def true_robot_model(nominal: RobotModel, metadata: dict[str, Any], folder: Path) -> RobotModel:
    """The simulated ("true") robot of a log as a model, from the log's ``metadata``: the URDF
    with the perturbed inertials (written to ``folder/true_robot.urdf``), the true joint
    friction and F/T offsets as its :class:`~contact_residuals.model.RobotCalibration`.

    For tests and benchmarks (what the residuals would be with a perfect model).
    """
    me = metadata["model_error"]
    src = Path(nominal.urdf_path)
    root = ET.parse(src).getroot()
    for lk in root.findall("link"):
        tr = me["inertials"].get(lk.get("name", ""))
        ine = lk.find("inertial")
        if tr is None or ine is None:
            continue
        for e in list(ine):
            ine.remove(e)
        ET.SubElement(ine, "origin", xyz=" ".join(repr(float(x)) for x in tr["com"]), rpy="0 0 0")
        ET.SubElement(ine, "mass", value=repr(float(tr["mass"])))
        I = np.asarray(tr["inertia"], dtype=float)
        ET.SubElement(
            ine,
            "inertia",
            ixx=repr(float(I[0, 0])),
            ixy=repr(float(I[0, 1])),
            ixz=repr(float(I[0, 2])),
            iyy=repr(float(I[1, 1])),
            iyz=repr(float(I[1, 2])),
            izz=repr(float(I[2, 2])),
        )
    for mesh in root.iter("mesh"):
        mesh.set("filename", resolve_package_uri(mesh.get("filename", ""), src))
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "true_robot.urdf"
    path.write_text(ET.tostring(root, encoding="unicode"))
    robot = RobotModel.from_urdf(path, name=nominal.name, srdf=nominal.srdf_path, feet=nominal.feet)
    fr = me["friction"]
    cal = RobotCalibration(
        np.array([fr["viscous"][j] for j in robot.joint_names]),
        np.array([fr["coulomb"][j] for j in robot.joint_names]),
        float(fr["velocity_scale"]),
        {f: (np.array(v["force"]), np.array(v["moment"])) for f, v in me["ft_offsets"].items()},
    )
    return replace(robot, calibration=cal)
