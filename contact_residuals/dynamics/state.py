"""RobotState: one proprioceptive sample of a floating-base robot.

Conventions (DESIGN.md): quaternion (x, y, z, w) is world_R_base; base velocities are in the
base frame F0; ``v0 = [ω0; v_lin]`` ([angular; linear]).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_residuals.errors import ContactResidualsError

__all__ = ["RobotState", "check_vector"]

Array = NDArray[np.float64]

QUATERNION_TOLERANCE = 1e-3


def check_vector(name: str, value: ArrayLike, size: int) -> Array:
    """A finite float vector of a given size, or a one-line ContactResidualsError."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ContactResidualsError(f"{name} must be numeric") from None
    if a.shape != (size,):
        raise ContactResidualsError(f"{name} must have shape ({size},), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ContactResidualsError(f"{name} contains NaN or Inf")
    return a


@dataclass(frozen=True)
class RobotState:
    """Joint and base state at one instant.

    Attributes:
        q: joint positions (n,), rad or m, in the robot's joint order.
        dq: joint velocities (n,).
        base_quaternion: world_R_base as (x, y, z, w), unit norm.
        base_angular_velocity: ω0 in F0 (3,), rad/s.
        base_linear_velocity: velocity of F0's origin in F0 (3,), m/s.
        base_position: world position of F0's origin (3,), optional (unused by residuals).
    """

    q: Array
    dq: Array
    base_quaternion: Array
    base_angular_velocity: Array
    base_linear_velocity: Array
    base_position: Array | None = None
    # [quaternion (4) | ω0 (3) | v_lin (3)]: the base attributes are views into it, so that
    # the compiled observer receives the base state as one array
    packed_base: Array = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        q = np.asarray(self.q, dtype=float)
        if q.ndim != 1:
            raise ContactResidualsError(f"q must be a vector, got shape {q.shape}")
        n = q.shape[0]
        object.__setattr__(self, "q", check_vector("q", q, n))
        object.__setattr__(self, "dq", check_vector("dq", self.dq, n))
        quat = check_vector("base_quaternion", self.base_quaternion, 4)
        norm = float(np.linalg.norm(quat))
        if abs(norm - 1.0) > QUATERNION_TOLERANCE:
            raise ContactResidualsError(
                f"base_quaternion must have unit norm (x, y, z, w), got norm {norm:.6g}"
            )
        packed = np.empty(10)
        packed[:4] = quat / norm
        packed[4:7] = check_vector("base_angular_velocity", self.base_angular_velocity, 3)
        packed[7:10] = check_vector("base_linear_velocity", self.base_linear_velocity, 3)
        object.__setattr__(self, "packed_base", packed)
        object.__setattr__(self, "base_quaternion", packed[:4])
        object.__setattr__(self, "base_angular_velocity", packed[4:7])
        object.__setattr__(self, "base_linear_velocity", packed[7:10])
        if self.base_position is not None:
            object.__setattr__(
                self, "base_position", check_vector("base_position", self.base_position, 3)
            )

    @property
    def n(self) -> int:
        return int(self.q.shape[0])

    @property
    def v0(self) -> Array:
        """Base spatial velocity in F0, [ω0; v_lin] (6,)."""
        return np.concatenate([self.base_angular_velocity, self.base_linear_velocity])

    @classmethod
    def zero(cls, n: int) -> RobotState:
        """A state at rest: zero joints, identity orientation."""
        return cls(np.zeros(n), np.zeros(n), np.array([0, 0, 0, 1.0]), np.zeros(3), np.zeros(3))

    def check_robot(self, n: int) -> None:
        """Raise when the state does not have the robot's number of joints."""
        if self.n != n:
            raise ContactResidualsError(f"state has {self.n} joints, the robot has {n}")
