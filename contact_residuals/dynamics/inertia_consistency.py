"""Negligible inertia inconsistencies: the nearest consistent inertia and its effect on the
joint-space inertia and on the joint torques, for the links of a URDF whose inertia is not
physically consistent.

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

**Effect on the joint torques** (the absolute arm): ΔI has no mass and keeps the CoM, so by
Euler's equation it changes the moment the body needs by ``Δn = ΔI α + ω × (ΔI ω)`` (ω, α: the
body's angular velocity and acceleration, body frame) and nothing else; the generalized
forces of inverse dynamics change by exactly ``Δτ = Σ_l J_ω,lᵀ Δn_l``. Under the stated motion
bound ``‖ω‖ ≤`` :data:`MOTION_ANGULAR_VELOCITY` (5 rad/s), ``‖α‖ ≤``
:data:`MOTION_ANGULAR_ACCELERATION` (50 rad/s²) for every body,

    |Δτ_i| ≤ Σ_l ‖J_ω,l[:, i]‖ τ_l,   τ_l = ‖ΔI_l‖₂ ᾱ + ½ (λ_max − λ_min)(ΔI_l) ω̄²

(:func:`torque_bound`; ‖ΔI‖₂ = max |λ(ΔI)|, and ``max_{‖u‖=1} ‖u × A u‖ = ½ (λ_max − λ_min)(A)``
for a symmetric A; a column norm is 1 for every revolute joint the link hangs from, the
floating base's rotation included, and 0 otherwise; it is taken over q like δ). The residuals
(eq. 11, 16) low-pass the inverse-dynamics error with unit DC gain, so they change by at most
the same amount.

**Rule**: a link's correction is *negligible* when one of two arms accepts it, and is then
projected for the estimator:

1. *absolute*: the links are taken in increasing τ_l while the combined bound
   ``max_i Σ_l ‖J_ω,l[:, i]‖ τ_l`` of the links taken so far is ≤ :data:`NEGLIGIBLE_TORQUE`
   (5e-3 N·m, 1/10 of the standard joint-torque noise of DESIGN.md, 0.05 N·m): no torque sensor
   can see it;
2. *relative*: of the remaining links, those taken in increasing δ while the combined δ of the
   links taken on this arm is ≤ :data:`NEGLIGIBLE_EFFECT` (1 %).

The whole correction then changes the generalized forces by at most NEGLIGIBLE_TORQUE (under
the motion bound) plus what a 1 % change of M makes of the inertial forces. The others stay
what they were (errors, or inconsistencies kept only on request).

The motion bound is a stated assumption, not a measurement: it is ~6× the joint velocities of
the bundled scenarios (squats and presses at 0.25-0.5 Hz, ≤ 0.8 rad/s) and covers manipulation
and walking at human speeds; a faster robot (a quadruped's legs at 20 rad/s) exceeds it. τ is
linear in ᾱ + ω̄², so the 1/10 fraction leaves a 10× margin on that sum: the change reaches
one per-sample noise σ (0.05 N·m) only at ᾱ + ω̄² = 750 (27 rad/s, or 750 rad/s²). The
residual averages the noise: with K = 50 s⁻¹ at 1 kHz its std from joint noise is ≈ 6e-3 N·m,
so a correction at the bound, under the worst motion at every instant, would be ≈ 0.9 of it;
on a hand moving within the bound the change measured is 0.2 of the bound
(tests/test_inertia_consistency.py).

On example-robot-data the placeholders fall under one arm or the other, and so do Allegro's
finger links (3.2e-4 N·m in all, δ 2.4-6.7 %). The wrong inertias of real links are visible
on both: PR2's sensor mount (0.2 N·m, δ 5 %), Romeo's arms (0.04-0.13 N·m, δ ≥ 38 %) and body
(1.7 N·m, δ 10 %); Alex's four Psyonic hand links are 3.1e-3 N·m each (δ ≈ 3 %), but
1.2e-2 N·m together on the base's rotation and 6.2e-3 N·m on each arm's joints, so one is taken.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass, replace
from itertools import combinations
from typing import Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.dynamics.rotations import rpy_to_matrix
from contact_residuals.dynamics.validation import ModelProblem

__all__ = [
    "EFFECT_CONFIGURATIONS",
    "MOTION_ANGULAR_ACCELERATION",
    "MOTION_ANGULAR_VELOCITY",
    "NEGLIGIBLE_EFFECT",
    "NEGLIGIBLE_TORQUE",
    "InertiaCorrection",
    "apply_corrections",
    "effect_configurations",
    "inertia_corrections",
    "nearest_consistent_inertia",
    "project_negligible",
    "torque_bound",
]

Array = NDArray[np.float64]

NEGLIGIBLE_EFFECT = 1e-2  # relative change of the kinetic energy accepted (see module doc)
# the absolute arm (module doc): generalized-force change accepted, N m, under the motion bound
NEGLIGIBLE_TORQUE = 0.1 * 0.05  # 1/10 of the standard joint-torque noise (DESIGN.md tau_motor)
MOTION_ANGULAR_VELOCITY = 5.0  # rad/s, largest angular velocity of any body
MOTION_ANGULAR_ACCELERATION = 50.0  # rad/s^2, largest angular acceleration of any body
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
        torque: the bound on the generalized-force change of the correction alone under the
            motion bound (module docstring), N·m.
        arm: which arm accepted it, ``"torque"`` (absolute) or ``"energy"`` (relative);
            ``""`` if neither did.
    """

    link: str
    problem: str
    mass: float
    moments: Array
    projected: Array
    joint: int
    delta_joint: Array
    effect: float
    torque: float = 0.0
    arm: str = ""

    def report(self) -> str:
        """One line for ``inspect``: the problem as found, what was done and which arm
        accepted it."""
        after = ", ".join(f"{v:.4g}" for v in self.projected)
        by = {
            "torque": f"accepted on the joint torques, <= {NEGLIGIBLE_TORQUE:g} N m",
            "energy": f"accepted on the kinetic energy, <= {NEGLIGIBLE_EFFECT:g}",
        }[self.arm]
        return (
            f"link {self.link!r}: {self.problem}: negligible, projected onto the nearest "
            f"consistent inertia (principal moments {after} kg m^2; joint torques changed by "
            f"at most {self.torque:.1e} N m {_MOTION}, kinetic energy by at most "
            f"{self.effect:.1e}; {by})"
        )


_MOTION = (
    f"while every body turns at <= {MOTION_ANGULAR_VELOCITY:g} rad/s and "
    f"<= {MOTION_ANGULAR_ACCELERATION:g} rad/s^2"
)


def torque_bound(delta: Array) -> float:
    """Largest ``‖ΔI α + ω × (ΔI ω)‖`` over ``‖ω‖ ≤`` :data:`MOTION_ANGULAR_VELOCITY`,
    ``‖α‖ ≤`` :data:`MOTION_ANGULAR_ACCELERATION` (bounded as in the module docstring), N·m.

    Args:
        delta: (3, 3) symmetric ΔI, kg·m², in any frame.
    """
    lam = np.linalg.eigvalsh(0.5 * (delta + delta.T))
    return float(
        np.max(np.abs(lam)) * MOTION_ANGULAR_ACCELERATION
        + 0.5 * (lam[-1] - lam[0]) * MOTION_ANGULAR_VELOCITY**2
    )


def _link_inertial(link: ET.Element) -> tuple[float, Array, Array]:
    """(mass, link_R_inertial, inertia in the inertial frame) of a validated ``<link>``."""
    ine = link.find("inertial")
    assert ine is not None
    m_el, i_el, org = ine.find("mass"), ine.find("inertia"), ine.find("origin")
    mass = float(m_el.get("value", "0")) if m_el is not None else 0.0
    rpy = org.get("rpy") if org is not None else None
    R = rpy_to_matrix(np.array([float(t) for t in rpy.split()])) if rpy else np.eye(3)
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
) -> tuple[list[InertiaCorrection], list[InertiaCorrection], float, float]:
    """Project the inertia of each of ``links`` and split them into negligible and not.

    Args:
        pm: the Pinocchio model parsed from the URDF (not modified).
        xml: the validated ``<robot>`` element.
        links: ``{link name: problem}`` for the links whose inertia is inconsistent.

    Returns:
        (negligible, others, combined δ of the negligible ones accepted on the kinetic energy,
        combined torque bound of those accepted on the joint torques, N·m): the negligible
        ones first those on the torques in increasing torque, then those on the energy in
        increasing δ, each with its ``arm``; the others in increasing δ. The combined values
        are ≤ :data:`NEGLIGIBLE_EFFECT` and :data:`NEGLIGIBLE_TORQUE` (module docstring).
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
    columns = np.zeros((len(raw), pm.nv))  # max over q of ‖J_ω,l[:, i]‖ (0 or 1 in practice)
    for q in effect_configurations(pm):
        pin.computeJointJacobians(pm, data, q)
        J = np.zeros((L3, pm.nv))
        for k, r in enumerate(raw):
            J[3 * k : 3 * k + 3] = np.array(
                pin.getJointJacobian(pm, data, r[4], pin.ReferenceFrame.LOCAL)
            )[3:]
        columns = np.maximum(columns, np.linalg.norm(J.reshape(len(raw), 3, pm.nv), axis=1))
        inverse_inertias.append(_link_inverse_inertia(_crba(ref, ref_data, q), J))
    bounds = np.array([torque_bound(r[5]) for r in raw])

    def torque(chosen: list[int]) -> float:
        """max_i Σ_l ‖J_ω,l[:, i]‖ τ_l: the bound on |Δτ_i| (module docstring)."""
        return float(np.max(bounds[chosen] @ columns[chosen])) if pm.nv else 0.0

    def effect(chosen: list[int]) -> float:
        idx = np.concatenate([np.arange(3 * k, 3 * k + 3) for k in chosen])
        D = np.zeros((idx.size, idx.size))
        for i, k in enumerate(chosen):
            D[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = raw[k][5]
        return max(_effect(G[np.ix_(idx, idx)], D) for G in inverse_inertias)

    corrections = [
        InertiaCorrection(name, links[name], mass, lam, lam_p, j, dJ, effect([k]), torque([k]))
        for k, (name, mass, lam, lam_p, j, dJ) in enumerate(raw)
    ]

    def arm(
        candidates: list[int], size: Callable[[list[int]], float], bound: float
    ) -> tuple[list[int], list[int], float]:
        """(taken, left, combined): the prefix in increasing single size whose combined size
        stays ≤ bound."""
        taken: list[int] = []
        combined = 0.0
        order = sorted(candidates, key=lambda i: size([i]))
        for n, i in enumerate(order):
            trial = size([*taken, i])
            if trial > bound:
                return taken, order[n:], combined
            taken.append(i)
            combined = trial
        return taken, [], combined

    on_torque, rest, combined_torque = arm(list(range(len(raw))), torque, NEGLIGIBLE_TORQUE)
    on_energy, left, combined_effect = arm(rest, effect, NEGLIGIBLE_EFFECT)
    negligible = [replace(corrections[i], arm="torque") for i in on_torque]
    negligible += [replace(corrections[i], arm="energy") for i in on_energy]
    others = sorted((corrections[i] for i in left), key=lambda c: c.effect)
    return negligible, others, combined_effect, combined_torque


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
    negligible, _, combined_effect, combined_torque = inertia_corrections(
        pm, xml, {k: "; ".join(v) for k, v in found.items()}
    )
    if not negligible:
        return problems, (), ""
    apply_corrections(pm, negligible)
    done = {c.link for c in negligible}
    k = len(negligible)
    links = ", ".join(repr(c.link) for c in negligible)
    parts = []
    for name, text in (
        ("torque", f"joint torques changed by at most {combined_torque:.1e} N m {_MOTION} "
                   f"(accepted up to {NEGLIGIBLE_TORQUE:g} N m)"),
        ("energy", f"kinetic energy changed by at most {combined_effect:.1e} "
                   f"(accepted up to {NEGLIGIBLE_EFFECT:g})"),
    ):  # fmt: skip
        on = [repr(c.link) for c in negligible if c.arm == name]
        if len(on) == k:  # one arm: the links are named once
            parts.append(text)
        elif on:
            parts.append(f"{text} by {', '.join(on)}")
    clause = (
        f"projected the inertia of {k} link{'s' if k > 1 else ''} ({links}) onto the nearest "
        f"physically consistent inertia for the estimator, a negligible inconsistency: "
        f"{'; '.join(parts)}; see inspect"
    )
    return [p for p in problems if p.link not in done], tuple(negligible), clause
