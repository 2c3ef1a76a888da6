"""Physical consistency of inertial parameters and their log-Cholesky parametrization.

A body's 10 parameters π = [m, h = m c, Ī (about the origin)] are physically consistent
(some mass density produces them: m > 0, Ī_c ≻ 0 and the triangle inequalities of its
principal moments) exactly when the 4×4 pseudo-inertia (Wensing, Kim, Slotine 2017)

    J(π) = [[Σ, h], [hᵀ, m]],    Σ = ½ tr(Ī) 1 − Ī  (the density's second moment)

is positive definite. Rucker & Wensing (2022) parametrize every such J by 10 unconstrained
numbers ψ = (α, d1, d2, d3, s12, s23, s13, t1, t2, t3) through ``J = U Uᵀ`` with

    U = e^α [[e^d1, s12, s13, t1], [0, e^d2, s23, t2], [0, 0, e^d3, t3], [0, 0, 0, 1]],

so an optimizer over ψ can only return consistent parameters.

Arrays of bodies are (nb, 10), parameter order of :data:`regressor.PARAM_NAMES`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "params_from_inertia",
    "inertia_from_params",
    "pseudo_inertia",
    "params_from_pseudo_inertia",
    "log_cholesky_to_params",
    "params_to_log_cholesky",
    "consistency_margin",
    "project_consistent",
    "is_physically_consistent",
    "robot_parameters",
]

Array = NDArray[np.float64]

_SYM = ((0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2))  # Ixx Ixy Iyy Ixz Iyz Izz


def params_from_inertia(mass: Array, com: Array, inertia_com: Array) -> Array:
    """π (..., 10) from mass (...,), CoM (..., 3) and inertia about the CoM (..., 3, 3)."""
    m = np.asarray(mass, dtype=float)
    c = np.asarray(com, dtype=float)
    Ic = np.asarray(inertia_com, dtype=float)
    cc = np.einsum("...i,...i->...", c, c)
    I0 = Ic + m[..., None, None] * (
        cc[..., None, None] * np.eye(3) - np.einsum("...i,...j->...ij", c, c)
    )
    out = np.empty(m.shape + (10,))
    out[..., 0] = m
    out[..., 1:4] = m[..., None] * c
    for k, (i, j) in enumerate(_SYM):
        out[..., 4 + k] = I0[..., i, j]
    return out


def _inertia_origin(pi: Array) -> Array:
    I = np.empty(pi.shape[:-1] + (3, 3))
    for k, (i, j) in enumerate(_SYM):
        I[..., i, j] = pi[..., 4 + k]
        I[..., j, i] = pi[..., 4 + k]
    return I


def inertia_from_params(pi: Array) -> tuple[Array, Array, Array]:
    """(mass (...,), CoM (..., 3), inertia about the CoM (..., 3, 3)) of π (..., 10).

    The CoM of a zero mass is returned as 0.
    """
    pi = np.asarray(pi, dtype=float)
    m = pi[..., 0]
    safe = np.where(np.abs(m) > 0, m, 1.0)
    c = np.where((np.abs(m) > 0)[..., None], pi[..., 1:4] / safe[..., None], 0.0)
    I0 = _inertia_origin(pi)
    cc = np.einsum("...i,...i->...", c, c)
    Ic = I0 - m[..., None, None] * (
        cc[..., None, None] * np.eye(3) - np.einsum("...i,...j->...ij", c, c)
    )
    return m, c, Ic


def pseudo_inertia(pi: Array) -> Array:
    """J(π) (..., 4, 4) (module docstring)."""
    pi = np.asarray(pi, dtype=float)
    I0 = _inertia_origin(pi)
    tr = np.trace(I0, axis1=-2, axis2=-1)
    J = np.zeros(pi.shape[:-1] + (4, 4))
    J[..., :3, :3] = 0.5 * tr[..., None, None] * np.eye(3) - I0
    J[..., :3, 3] = pi[..., 1:4]
    J[..., 3, :3] = pi[..., 1:4]
    J[..., 3, 3] = pi[..., 0]
    return J


def params_from_pseudo_inertia(J: Array) -> Array:
    """π (..., 10) of a pseudo-inertia J (..., 4, 4): Ī = tr(Σ) 1 − Σ."""
    J = np.asarray(J, dtype=float)
    Sig = J[..., :3, :3]
    I0 = np.trace(Sig, axis1=-2, axis2=-1)[..., None, None] * np.eye(3) - Sig
    out = np.empty(J.shape[:-2] + (10,))
    out[..., 0] = J[..., 3, 3]
    out[..., 1:4] = J[..., :3, 3]
    for k, (i, j) in enumerate(_SYM):
        out[..., 4 + k] = I0[..., i, j]
    return out


def _upper(psi: Array) -> Array:
    psi = np.asarray(psi, dtype=float)
    U = np.zeros(psi.shape[:-1] + (4, 4))
    U[..., 0, 0] = np.exp(psi[..., 1])
    U[..., 1, 1] = np.exp(psi[..., 2])
    U[..., 2, 2] = np.exp(psi[..., 3])
    U[..., 0, 1] = psi[..., 4]
    U[..., 1, 2] = psi[..., 5]
    U[..., 0, 2] = psi[..., 6]
    U[..., :3, 3] = psi[..., 7:10]
    U[..., 3, 3] = 1.0
    return U * np.exp(psi[..., 0])[..., None, None]


def log_cholesky_to_params(psi: Array) -> Array:
    """π (..., 10) of log-Cholesky coordinates ψ (..., 10): always physically consistent."""
    U = _upper(psi)
    return params_from_pseudo_inertia(U @ np.swapaxes(U, -1, -2))


def params_to_log_cholesky(pi: Array, eps: float = 1e-12) -> Array:
    """ψ (..., 10) of consistent parameters π (J ≻ 0; J + eps·trace·1 is used when J is
    only semi-definite, e.g. a point mass)."""
    J = pseudo_inertia(pi)
    P = np.eye(4)[::-1]
    tr = np.trace(J, axis1=-2, axis2=-1)
    Jr = J + (eps * np.maximum(tr, 1e-30))[..., None, None] * np.eye(4)
    L = np.linalg.cholesky(P @ Jr @ P)
    U = P @ L @ P  # upper triangular, U Uᵀ = J
    a = U[..., 3, 3]
    Un = U / a[..., None, None]
    psi = np.empty(J.shape[:-2] + (10,))
    psi[..., 0] = np.log(a)
    psi[..., 1] = np.log(Un[..., 0, 0])
    psi[..., 2] = np.log(Un[..., 1, 1])
    psi[..., 3] = np.log(Un[..., 2, 2])
    psi[..., 4] = Un[..., 0, 1]
    psi[..., 5] = Un[..., 1, 2]
    psi[..., 6] = Un[..., 0, 2]
    psi[..., 7:10] = Un[..., :3, 3]
    return psi


def project_consistent(pi: Array, margin: float = 1e-8) -> Array:
    """π with J(π)'s eigenvalues raised to at least ``margin`` × trace (...,10): the nearest
    (Frobenius in J) strictly consistent parameters; unchanged when already that far inside."""
    J = pseudo_inertia(pi)
    w, Q = np.linalg.eigh(J)
    floor = margin * np.maximum(np.abs(w).sum(axis=-1), 1e-300)
    if np.all(w[..., 0] >= floor):
        return np.asarray(pi, dtype=float).copy()
    w2 = np.maximum(w, floor[..., None])
    J2 = np.einsum("...ij,...j,...kj->...ik", Q, w2, Q)
    out = params_from_pseudo_inertia(J2)
    ok = w[..., 0] >= floor
    return np.where(ok[..., None], pi, out)


def consistency_margin(pi: Array) -> Array:
    """Smallest eigenvalue of J(π) divided by its trace (...,): > 0 iff consistent."""
    J = pseudo_inertia(pi)
    w = np.linalg.eigvalsh(J)
    tr = np.trace(J, axis1=-2, axis2=-1)
    return np.asarray(w[..., 0] / np.where(np.abs(tr) > 0, np.abs(tr), 1.0))


def is_physically_consistent(pi: Array, tol: float = 0.0) -> NDArray[np.bool_]:
    """Per body: m > 0, inertia about the CoM positive definite, triangle inequalities
    (equivalently J(π) ≻ 0; ``tol`` is a relative margin on its smallest eigenvalue)."""
    pi = np.asarray(pi, dtype=float)
    m, _, Ic = inertia_from_params(pi)
    ok = m > 0
    w = np.linalg.eigvalsh(0.5 * (Ic + np.swapaxes(Ic, -1, -2)))
    ok &= w[..., 0] > 0
    ok &= w[..., 0] + w[..., 1] >= w[..., 2] * (1 - 1e-12)
    ok &= consistency_margin(pi) > tol
    return np.asarray(ok)


def robot_parameters(mass: Array, com: Array, inertia_com: Array) -> Array:
    """π of every body of a model (nb, 10) from its ``mass``, ``com``, ``inertia_com``."""
    return params_from_inertia(mass, com, inertia_com)
