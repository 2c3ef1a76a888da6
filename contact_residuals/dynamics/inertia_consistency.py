"""Negligible inertia inconsistencies: the nearest consistent inertia and its effect on the
joint-space inertia, for the links of a URDF whose inertia is not physically consistent.

A rigid body's rotational inertia about its centre of mass I (3×3, symmetric) is physically
consistent when its principal moments λ satisfy the triangle inequalities
``λ_i + λ_j ≥ λ_k`` (which imply λ ≥ 0), i.e. when ``Σ = ½ tr(I)·1 − I ⪰ 0`` (Σ is the
body's second moment of mass); a body without mass has I = 0. Shipped URDFs carry
placeholders that break this (ANYmal C's depth cameras, a 1e-6 kg ``base`` link with six
entries of 1e-6, massless feet with an inertia, antennas at −3.5e-8 kg·m²).

**Nearest consistent inertia** (:func:`nearest_consistent_inertia`): the closest tensor in the
Frobenius norm. The consistent set is a convex spectral set (a linear image of the PSD cone),
so the nearest point keeps I's principal axes and projects λ onto the polyhedral cone
``{λ : λ_i + λ_j ≥ λ_k}`` (A. S. Lewis, "Convex analysis on the Hermitian matrices", 1996);
the cone's faces are enumerated (3 coordinates, 2^3 active sets). Mass and CoM are unchanged,
so the correction ``ΔI = P(I) − I`` changes nothing but the rotational inertia.

**Effect on the dynamics** (:func:`inertia_corrections`): a link's ΔI, rotated into the frame
of the moving body that carries it, changes the joint-space inertia by ``ΔM(q) = J_ωᵀ ΔI J_ω``
(J_ω: the body's angular Jacobian in its own frame; ΔI has no mass). Its size is measured by

    δ = max_q max_{v ≠ 0} |vᵀ ΔM(q) v| / vᵀ M(q) v,

the largest relative change of the kinetic energy ½ vᵀ M v over every generalized velocity
(floating base included). δ bounds the relative change of every entry of M
(``|ΔM_ij| ≤ δ √(M_ii M_jj)``, so of the smallest joint-space inertia the link touches), of the
generalized momentum p = M v and of the inertial torques in the M⁻¹ norm, hence of what the
residuals (eq. 11, 16) see. M is the model with every inconsistent link projected; q runs
over the neutral configuration and :data:`EFFECT_CONFIGURATIONS` seeded random configurations
within the joint limits (±π where a joint is unbounded).

**Rule**: the links are taken in increasing δ while the combined correction of the links
taken so far has δ ≤ :data:`NEGLIGIBLE_EFFECT` (1 %); those are *negligible* and projected
for the estimator. The others stay what they were (errors, or inconsistencies kept only on
request). On example-robot-data, the placeholders fall below the bound (δ ≤ 2.4e-3), the
wrong inertias of real links above it (δ ≥ 2.4e-2).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from itertools import combinations
from typing import Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.dynamics.validation import ModelProblem

__all__ = [
    "EFFECT_CONFIGURATIONS",
    "NEGLIGIBLE_EFFECT",
    "InertiaCorrection",
    "apply_corrections",
    "effect_configurations",
    "inertia_corrections",
    "nearest_consistent_inertia",
    "project_negligible",
]

Array = NDArray[np.float64]

NEGLIGIBLE_EFFECT = 1e-2  # relative change of the kinetic energy accepted (see module doc)
EFFECT_CONFIGURATIONS = 8  # random configurations besides the neutral one
_SEED = 26

# triangle inequalities on sorted or unsorted λ: rows a with a·λ ≥ 0
_TRIANGLE = np.array([[1.0, 1.0, -1.0], [1.0, -1.0, 1.0], [-1.0, 1.0, 1.0]])


def _project_moments(lam: Array) -> Array:
    """Euclidean projection of λ (3,) onto the cone {λ : λ_i + λ_j ≥ λ_k}.

    The projection onto a polyhedral cone is the projection onto the linear span of one of its
    faces: every active set is tried and the closest feasible candidate is the answer (the true
    projection is feasible and no feasible point is closer).
    """
    scale = max(float(np.max(np.abs(lam))), 1e-300)
    best, best_d = np.zeros(3), math.inf  # the apex 0 is always feasible
    for k in range(3):
        for active in combinations(range(3), k):
            x = lam.copy()
            if active:
                A = _TRIANGLE[list(active)]
                x = lam - A.T @ np.linalg.solve(A @ A.T, A @ lam)
            if np.all(_TRIANGLE @ x >= -1e-12 * scale):
                d = float(np.linalg.norm(x - lam))
                if d < best_d:
                    best, best_d = x, d
    return best


def nearest_consistent_inertia(mass: float, inertia: Array) -> Array:
    """The physically consistent rotational inertia nearest to ``inertia`` (Frobenius norm).

    Args:
        mass: kg (≥ 0); a body without mass has the zero inertia.
        inertia: (3, 3) symmetric rotational inertia about the CoM, kg·m², in any frame.

    Returns:
        (3, 3) consistent inertia in the same frame, same principal axes.
    """
    if mass == 0.0:
        return np.zeros((3, 3))
    sym = 0.5 * (inertia + inertia.T)
    lam, Q = np.linalg.eigh(sym)
    out: Array = (Q * _project_moments(lam)) @ Q.T
    return 0.5 * (out + out.T)


@dataclass(frozen=True)
class InertiaCorrection:
    """The projection of one URDF link's inertia and its effect on the joint-space inertia.

    Attributes:
        link: URDF link name.
        problem: what the validator found, e.g. ``"inertia violates the triangle inequality
            (...)"``.
        mass: the link's mass, kg.
        moments: principal moments as written (3,), kg·m², ascending.
        projected: principal moments of the nearest consistent inertia (3,), kg·m², ascending.
        joint: index of the Pinocchio joint (moving body) the link is attached to.
        delta_joint: ΔI = P(I) − I in that joint's frame (3, 3), kg·m².
        effect: δ of the correction alone (module docstring), dimensionless.
    """

    link: str
    problem: str
    mass: float
    moments: Array
    projected: Array
    joint: int
    delta_joint: Array
    effect: float

    def report(self) -> str:
        """One line for ``inspect``: the problem as found and what was done."""
        after = ", ".join(f"{v:.4g}" for v in self.projected)
        return (
            f"link {self.link!r}: {self.problem}: negligible, projected onto the nearest "
            f"consistent inertia (principal moments {after} kg m^2; kinetic energy changed by "
            f"at most {self.effect:.1e})"
        )


def _rpy_matrix(rpy: Array) -> Array:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def _link_inertial(link: ET.Element) -> tuple[float, Array, Array]:
    """(mass, link_R_inertial, inertia in the inertial frame) of a validated ``<link>``."""
    ine = link.find("inertial")
    assert ine is not None
    m_el, i_el, org = ine.find("mass"), ine.find("inertia"), ine.find("origin")
    mass = float(m_el.get("value", "0")) if m_el is not None else 0.0
    rpy = org.get("rpy") if org is not None else None
    R = _rpy_matrix(np.array([float(t) for t in rpy.split()])) if rpy else np.eye(3)
    g = {k: float(i_el.get(k, "0")) if i_el is not None else 0.0 for k in _KEYS}
    inertia = np.array(
        [
            [g["ixx"], g["ixy"], g["ixz"]],
            [g["ixy"], g["iyy"], g["iyz"]],
            [g["ixz"], g["iyz"], g["izz"]],
        ]
    )
    return mass, R, inertia


_KEYS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


def effect_configurations(pm: Any, count: int = EFFECT_CONFIGURATIONS) -> list[Array]:
    """The neutral configuration and ``count`` seeded random ones within the joint limits."""
    import pinocchio as pin

    rng = np.random.default_rng(_SEED)
    q0 = np.array(pin.neutral(pm))
    out = [q0]
    for _ in range(count):
        q = q0.copy()
        for jm in list(pm.joints)[1:]:
            iq = jm.idx_q
            if jm.nq == 1:
                lo = max(float(pm.lowerPositionLimit[iq]), -math.pi)
                hi = min(float(pm.upperPositionLimit[iq]), math.pi)
                q[iq] = rng.uniform(lo, hi) if hi > lo else lo
            elif jm.nq == 2:  # continuous joint: (cos, sin)
                a = rng.uniform(-math.pi, math.pi)
                q[iq], q[iq + 1] = math.cos(a), math.sin(a)
            # the free flyer stays at the origin: M in base coordinates ignores the base pose
        out.append(q)
    return out


def _crba(pm: Any, data: Any, q: Array) -> Array:
    import pinocchio as pin

    M = np.array(pin.crba(pm, data, q))
    return np.triu(M) + np.triu(M, 1).T


def _link_inverse_inertia(M: Array, J: Array) -> Array:
    """``G = J M⁻¹ Jᵀ`` for the stacked angular Jacobians J (3L, nv) of the corrected links.

    M is regularized at 1e-12 of its largest diagonal: a change where M has no inertia at all
    is then a huge relative change.
    """
    reg = 1e-12 * max(float(np.max(np.diag(M))), 1e-300)
    L = np.linalg.cholesky(M + reg * np.eye(M.shape[0]))
    B = np.linalg.solve(L, J.T)  # L⁻¹ Jᵀ
    return np.asarray(B.T @ B)


def _effect(G: Array, D: Array) -> float:
    """max_v |vᵀ Jᵀ D J v| / vᵀ M v = max |eig(G^½ D G^½)| with G = J M⁻¹ Jᵀ (Jᵀ D J has rank
    ≤ 3L: the eigenproblem shrinks from nv to 3L)."""
    w, V = np.linalg.eigh(G)
    root = (V * np.sqrt(np.maximum(w, 0.0))) @ V.T
    return float(np.max(np.abs(np.linalg.eigvalsh(root @ D @ root))))


def inertia_corrections(
    pm: Any, xml: ET.Element, links: dict[str, str]
) -> tuple[list[InertiaCorrection], list[InertiaCorrection], float]:
    """Project the inertia of each of ``links`` and split them into negligible and not.

    Args:
        pm: the Pinocchio model parsed from the URDF (not modified).
        xml: the validated ``<robot>`` element.
        links: ``{link name: problem}`` for the links whose inertia is inconsistent.

    Returns:
        (negligible, others, combined effect of the negligible ones), each list in increasing
        effect; the combined effect is ≤ :data:`NEGLIGIBLE_EFFECT` (module docstring).
    """
    import pinocchio as pin

    link_el = {lk.get("name", ""): lk for lk in xml.findall("link")}
    raw: list[tuple[str, float, Array, Array, int, Array]] = []
    for name in links:
        mass, R_li, inertia = _link_inertial(link_el[name])
        frame = pm.frames[pm.getFrameId(name, pin.FrameType.BODY)]
        joint_R_inertial = np.array(frame.placement.rotation) @ R_li
        written = 0.5 * (inertia + inertia.T)
        nearest = nearest_consistent_inertia(mass, inertia)
        dI = joint_R_inertial @ (nearest - written) @ joint_R_inertial.T  # in the joint frame
        lam = np.asarray(np.linalg.eigvalsh(written), dtype=np.float64)
        lam_p = np.sort(_project_moments(lam)) if mass > 0 else np.zeros(3)  # exact zeros
        raw.append((name, mass, lam, lam_p, int(frame.parentJoint), dI))
    ref = pin.Model(pm)  # every inconsistent link projected: the metric M(q)
    for _, _, _, _, j, dJ in raw:
        _add_rotational_inertia(ref, j, dJ)
    # ΔM(q) = Σ_l J_lᵀ ΔI_l J_l with J_l the angular rows of the link's body Jacobian in the
    # body frame (the body's angular velocity is J_l v): the effect needs only G = J M⁻¹ Jᵀ
    L3 = 3 * len(raw)
    inverse_inertias = []
    ref_data, data = ref.createData(), pm.createData()
    for q in effect_configurations(pm):
        pin.computeJointJacobians(pm, data, q)
        J = np.zeros((L3, pm.nv))
        for k, r in enumerate(raw):
            J[3 * k : 3 * k + 3] = np.array(
                pin.getJointJacobian(pm, data, r[4], pin.ReferenceFrame.LOCAL)
            )[3:]
        inverse_inertias.append(_link_inverse_inertia(_crba(ref, ref_data, q), J))

    def effect(chosen: list[int]) -> float:
        idx = np.concatenate([np.arange(3 * k, 3 * k + 3) for k in chosen])
        D = np.zeros((idx.size, idx.size))
        for i, k in enumerate(chosen):
            D[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = raw[k][5]
        return max(_effect(G[np.ix_(idx, idx)], D) for G in inverse_inertias)

    corrections = [
        InertiaCorrection(name, links[name], mass, lam, lam_p, j, dJ, effect([k]))
        for k, (name, mass, lam, lam_p, j, dJ) in enumerate(raw)
    ]
    order = sorted(range(len(corrections)), key=lambda i: corrections[i].effect)
    negligible: list[InertiaCorrection] = []
    others: list[InertiaCorrection] = []
    taken: list[int] = []
    combined = 0.0
    for i in order:
        trial_effect = effect([*taken, i])
        if not others and trial_effect <= NEGLIGIBLE_EFFECT:
            negligible.append(corrections[i])
            taken.append(i)
            combined = trial_effect
        else:
            others.append(corrections[i])
    return negligible, others, combined


def apply_corrections(pm: Any, corrections: list[InertiaCorrection]) -> None:
    """Add each correction's ΔI to the inertia of its moving body in ``pm`` (in place).

    Mass and CoM are unchanged (ΔI has no mass), so the body's rotational inertia about its
    CoM changes by exactly the rotated ΔI (Pinocchio merges fixed links the same way).
    """
    for c in corrections:
        _add_rotational_inertia(pm, c.joint, c.delta_joint)


def _add_rotational_inertia(pm: Any, joint: int, delta: Array) -> None:
    """``pm.inertias[joint]`` += a massless rotational inertia about its CoM. (The attribute
    is set on a copy: Pinocchio's constructor refuses a moment of −1e-22 kg·m², which the
    validator accepts as round-off.)"""
    import pinocchio as pin

    Y = pin.Inertia(pm.inertias[joint])
    Y.inertia = np.array(Y.inertia) + delta
    pm.inertias[joint] = Y


def project_negligible(
    pm: Any, xml: ET.Element, problems: list[ModelProblem]
) -> tuple[list[ModelProblem], tuple[InertiaCorrection, ...], str]:
    """Project the negligible link inertia inconsistencies among ``problems`` in ``pm``.

    Args:
        pm: the Pinocchio model parsed from the URDF (modified in place).
        xml: the validated ``<robot>`` element.
        problems: the validator's problems (those with a ``link`` are candidates).

    Returns:
        (the problems that remain, the corrections applied, one clause saying what was done
        for the warning line, '' when nothing was projected).
    """
    found: dict[str, list[str]] = {}
    for p in problems:
        if p.link:
            found.setdefault(p.link, []).append(p.problem)
    if not found:
        return problems, (), ""
    negligible, _, combined = inertia_corrections(
        pm, xml, {k: "; ".join(v) for k, v in found.items()}
    )
    if not negligible:
        return problems, (), ""
    apply_corrections(pm, negligible)
    done = {c.link for c in negligible}
    k = len(negligible)
    links = ", ".join(repr(c.link) for c in negligible)
    clause = (
        f"projected the inertia of {k} link{'s' if k > 1 else ''} ({links}) onto the nearest "
        f"physically consistent inertia for the estimator: a negligible inconsistency "
        f"(kinetic energy changed by at most {combined:.1e}, accepted up to "
        f"{NEGLIGIBLE_EFFECT:g}; see inspect)"
    )
    return [p for p in problems if p.link not in done], tuple(negligible), clause
