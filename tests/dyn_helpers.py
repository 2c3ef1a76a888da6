"""Random states and Pinocchio reference quantities in the project's conventions."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

import contact_residuals as cr
from contact_residuals.dynamics.spatial import from_pinocchio_order, matrix_from_pinocchio_order


def random_state(
    robot: cr.RobotModel, rng: np.random.Generator, scale: float = 1.0
) -> cr.RobotState:
    n = robot.n
    quat = rng.normal(size=4)
    quat /= np.linalg.norm(quat)
    lo = np.where(np.isfinite(robot.lower_limit), robot.lower_limit, -np.pi)
    hi = np.where(np.isfinite(robot.upper_limit), robot.upper_limit, np.pi)
    q = rng.uniform(lo, hi) if robot.n else np.zeros(0)
    return cr.RobotState(
        q,
        scale * rng.normal(size=n),
        quat,
        scale * rng.normal(size=3),
        scale * rng.normal(size=3),
        rng.normal(size=3),
    )


def pinocchio_reference(robot: cr.RobotModel, state: cr.RobotState) -> dict[str, np.ndarray]:
    """M, nle, Ṁ = C + Cᵀ of Pinocchio, reordered to [angular; linear] base blocks."""
    pm = robot.pinocchio_model
    pd = pm.createData()
    q, v = robot.pinocchio_configuration(state)
    M = pin.crba(pm, pd, q)
    M = np.triu(M) + np.triu(M, 1).T
    nle = pin.nonLinearEffects(pm, pd, q, v).copy()
    C = pin.computeCoriolisMatrix(pm, pd, q, v).copy()
    return {
        "M": matrix_from_pinocchio_order(M),
        "nle": np.concatenate([from_pinocchio_order(nle[:6]), nle[6:]]),
        "Mdot": matrix_from_pinocchio_order(C + C.T),
        "q": q,
        "v": v,
    }


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    """max |a − b| / max |b| (absolute when b is zero)."""
    scale = max(float(np.abs(b).max()) if np.size(b) else 0.0, 1e-12)
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / scale) if np.size(b) else 0.0
