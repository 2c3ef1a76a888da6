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

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["ModelError", "perturb_inertials", "friction_torque"]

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
