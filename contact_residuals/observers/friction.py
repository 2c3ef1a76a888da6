"""Joint friction τ_μ (viscous + smoothed Coulomb) subtracted from the motor torques in
τ_m = τ − τ_μ + τ̄_c (eq. 10-11).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from contact_residuals.dynamics.model import RobotModel
from contact_residuals.errors import ContactResidualsError

Array = NDArray[np.float64]

__all__ = ["JointFriction", "default_friction", "friction_array"]


@dataclass(frozen=True)
class JointFriction:
    """Joint friction τ_μ = viscous ⊙ q̇ + coulomb ⊙ tanh(q̇ / velocity_scale), per joint.

    Attributes:
        viscous: N·m·s/rad per joint (n,).
        coulomb: N·m per joint (n,).
        velocity_scale: rad/s, smoothing of the Coulomb sign (> 0).
    """

    viscous: Array
    coulomb: Array
    velocity_scale: float = 1e-3

    @classmethod
    def from_mapping(
        cls,
        robot: RobotModel,
        config: Mapping[str, Mapping[str, float]],
        velocity_scale: float = 1e-3,
    ) -> JointFriction:
        """Build from ``{joint_name: {"viscous": b, "coulomb": c}}`` (missing joints: 0)."""
        visc = np.zeros(robot.n)
        coul = np.zeros(robot.n)
        for name, params in config.items():
            j = robot.joint_index(name)
            unknown = set(params) - {"viscous", "coulomb"}
            if unknown:
                raise ContactResidualsError(
                    f"friction of joint {name!r}: unknown parameter {sorted(unknown)[0]!r}"
                )
            visc[j] = float(params.get("viscous", 0.0))
            coul[j] = float(params.get("coulomb", 0.0))
        if np.any(visc < 0) or np.any(coul < 0):
            raise ContactResidualsError("friction coefficients must be non-negative")
        if velocity_scale <= 0:
            raise ContactResidualsError("friction velocity_scale must be positive")
        return cls(visc, coul, float(velocity_scale))

    def torque(self, dq: Array) -> Array:
        """τ_μ(q̇) (n,)."""
        return self.viscous * dq + self.coulomb * np.tanh(dq / self.velocity_scale)


def default_friction(robot: RobotModel, friction: JointFriction | None) -> JointFriction | None:
    """``friction``, or the calibrated friction of ``robot`` (``robot.calibration``) if None."""
    cal = robot.calibration
    if friction is None and cal is not None:
        return JointFriction(cal.viscous, cal.coulomb, cal.velocity_scale)
    return friction


def friction_array(
    n: int,
    friction: JointFriction | None,
    armature: Array | None = None,
    torque_bias: Array | None = None,
) -> Array:
    """The (5, n) array of the observer kernels: viscous, Coulomb, velocity scale, rotor
    inertia I_a (the momentum is (M + diag(I_a)) q̇) and torque bias τ_0 (τ − τ_0 is applied)
    per joint."""
    fric = np.zeros((5, n))
    fric[2] = 1.0
    for row, a in ((3, armature), (4, torque_bias)):
        if a is not None:
            if np.shape(a) != (n,):
                raise ContactResidualsError(f"drive parameters must have {n} entries per joint")
            fric[row] = a
    if friction is not None:
        for name in ("viscous", "coulomb"):
            if np.shape(getattr(friction, name)) != (n,):
                raise ContactResidualsError(
                    f"friction {name} must have {n} entries (one per joint), "
                    f"got shape {np.shape(getattr(friction, name))}"
                )
        if not friction.velocity_scale > 0:
            raise ContactResidualsError("friction velocity_scale must be positive")
        fric[0] = friction.viscous
        fric[1] = friction.coulomb
        fric[2] = friction.velocity_scale
    return fric
