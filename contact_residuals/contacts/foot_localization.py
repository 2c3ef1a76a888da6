"""Single-contact localization (§VI) on a robot whose feet carry unknown ground reactions.

Without foot F/T the residuals ``y = [r_int; r_ext]`` hold the stance feet's reactions as well
as the unknown contact, so the line of action of ``r_ext`` (eq. 21) is not the contact's. The
candidate contact is instead solved *jointly* with the explaining feet E
(:mod:`~contact_residuals.contacts.foot_reactions`): for a point p on body b with force f,

    y ≈ A_E x_E + A_c(p) f,    A_c(p) = [J_fb,bᵀ ; 1] X_p,   X_p = [p×; 1]  (6×3, eq. 20)

weighted by W = diag(1/σ²). Eliminating x_E projects y and A_c on the W-orthogonal complement
of span(A_E): with ``M_b = P⊥ W^½ [J_fb,bᵀ; 1]`` (n+6 × 6) per body, ``Q_b = M_bᵀ M_b`` and
``g_b = M_bᵀ P⊥ W^½ y``, a candidate's cost is ``‖P⊥ W^½ y‖² − gᵀ X_p (X_pᵀ Q_b X_p)⁻¹ X_pᵀ g``
— 6×6 algebra per body and 3×3 per point. The candidates are the points of every body's
surface cloud (:func:`~contact_residuals.contacts.pair_localization.surface_cloud`, legs and
feet included), coarse first, then dense on the best bodies; a force must push into the
surface (f · outward normal ≤ 0).

**Not separable.** A point contact is localized when the 6-D wrench of its body stays fully
observable once the explaining feet's reactions are unknowns too: the generalized eigenvalues
of the body's projected and unprojected normal matrices (:func:`_kept_dims`) all exceed
:data:`SEPARABLE_RATIO`². Otherwise the fit cannot tell the contact from a ground reaction and
the sample says so (``contact_separable`` False, no link or point; the force at the best
candidate is still given, minimum-norm along what cannot be seen). A push at a stance sole
keeps none of its directions; a push on a stance leg keeps some: on a 6-joint humanoid leg
with a 6-D sole wrench, a shank push leaves 8 equations (the leg's total wrench and the two
ankle torques) for 9 unknowns, a thigh push 9 for 9, so neither point can be found; on a
3-joint leg with a point foot, a shank push leaves the force along the line from the push to
the foot unobservable and the point on a plane through the foot. The trunk, the arms and
the legs of swing feet keep all six.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_residuals.contacts.foot_reactions import FootReactions, FootReactionSolver
from contact_residuals.contacts.localizer import contact_localizer
from contact_residuals.contacts.raycast import PosedRobot
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.dynamics.spatial import skew

Array = NDArray[np.float64]

__all__ = ["FootAwareLocalization", "localize_with_feet", "localize_log_with_feet"]

#: A body wrench direction keeping less than this share of its weighted norm once the feet are
#: projected out is lost in them (structurally zero; the kept ones are >= 0.03 on G1).
SEPARABLE_RATIO = 1e-3
#: Bodies searched densely after the coarse pass.
DENSE_BODIES = 3


@dataclass(frozen=True)
class FootAwareLocalization:
    """One sample's contact solved jointly with the explaining feet.

    Attributes:
        body: moving body (−1: none); link: the link of the geometry hit ('' when none);
            point_F0: contact point in F0 (3,); force_F0 (3,).
        cost: weighted residual of the joint fit; separable: False when the contact cannot be
            told from a ground reaction of the explaining feet.
    """

    body: int
    link: str
    point_F0: Array
    force_F0: Array
    cost: float
    separable: bool


def _entry_point(loc: Any, posed: PosedRobot, body: int, wrench: Array) -> tuple[Array, str] | None:
    """Where the line of action of ``wrench`` ([moment; force] about F0's origin, F0) enters
    ``body``'s collision geometry along the force (eq. 21-22); None when it misses."""
    f, m = wrench[3:], wrench[:3]
    ff = float(f @ f)
    if ff <= 0.0:
        return None
    d = f / np.sqrt(ff)
    p_line = np.cross(f, m) / ff  # the line's point closest to F0's origin
    mask = np.zeros(loc.robot.n + 1, dtype=bool)
    mask[body] = True
    hits = loc.cast_line(posed, p_line, d, mask)
    enter = np.flatnonzero(hits.cos < 0.0)
    if enter.size == 0:
        return None
    i = int(enter[0])
    return hits.points_F0[i], str(loc.link_of_geom[int(hits.geometry[i])])


def _kept_dims(Q: Array, B: Array) -> int:
    """Directions of a body's wrench (6-D) that keep more than ``SEPARABLE_RATIO²`` of their
    weighted energy after the feet's span is projected out: the generalized eigenvalues of
    (Q, B) with Q = MᵀM (projected) and B = BᵀB (unprojected), all in [0, 1]."""
    lam_B, V = np.linalg.eigh(B)
    keep = lam_B > 1e-12 * max(float(lam_B.max()), 1e-300)
    Bh = V[:, keep] / np.sqrt(lam_B[keep])
    lam = np.linalg.eigvalsh(Bh.T @ Q @ Bh)
    return int(np.sum(lam > SEPARABLE_RATIO**2))


def _feet_columns(solver: FootReactionSolver, posed: PosedRobot, expl: ArrayLike) -> Array:
    """A_E (n + 6, m_E): the explaining feet's columns (the kernel's, in numpy)."""
    n = solver.robot.n
    cols: list[Array] = []
    for f in np.flatnonzero(np.asarray(expl, bool)):
        b = int(solver.body[f])
        p = posed.body_R[b] @ solver.fp[f] + posed.body_p[b]
        X = np.vstack([skew(p), np.eye(3)])
        if solver.fm[f] == 6:
            X = np.hstack([np.vstack([np.eye(3), np.zeros((3, 3))]), X])
        JT = posed.joint_axes.T * solver.anc[f][:, None] - posed.G
        cols.append(np.vstack([JT @ X, X]))
    return np.hstack(cols) if cols else np.zeros((n + 6, 0))


def localize_with_feet(
    solver: FootReactionSolver,
    posed: PosedRobot,
    y: ArrayLike,
    weights: ArrayLike,
    explaining: ArrayLike,
) -> FootAwareLocalization:
    """The best single contact on any body, jointly with the explaining feet (module doc).

    Args:
        solver: the feet's constants (robot, foot frames).
        posed: the sample's pose (:meth:`SingleContactLocalizer.pose_arrays`).
        y: residuals ``[r_int; r_ext]`` (n + 6,), F0.
        weights: 1/σ² of the n + 6 channels.
        explaining: (n_feet,) bool, the feet whose reactions are unknowns too.
    """
    robot = solver.robot
    n = robot.n
    loc = contact_localizer(robot)
    cloud = loc.surface_cloud
    sw = np.sqrt(np.asarray(weights, dtype=float))
    A_E = _feet_columns(solver, posed, explaining) * sw[:, None]
    U = np.linalg.qr(A_E)[0] if A_E.shape[1] else np.zeros((n + 6, 0))
    yt = np.asarray(y, dtype=float) * sw
    yp = yt - U @ (U.T @ yt)
    y2 = float(yp @ yp)
    nb = n + 1
    Qs: dict[int, tuple[Array, Array, Array]] = {}

    def body_terms(b: int) -> tuple[Array, Array, Array]:
        if b not in Qs:
            B = np.vstack([posed.joint_axes.T * robot.ancestors[b][:, None] - posed.G, np.eye(6)])
            B = B * sw[:, None]
            M = B - U @ (U.T @ B)
            Qs[b] = (M.T @ M, M.T @ yp, B.T @ B)
        return Qs[b]

    def evaluate(b: int, idx: NDArray[np.int64]) -> tuple[Array, Array, Array]:
        Q, g, _ = body_terms(b)
        P = cloud.points[idx] @ posed.body_R[b].T + posed.body_p[b]
        X = np.zeros((len(idx), 6, 3))
        X[:, 3:, :] = np.eye(3)
        X[:, 0, 1], X[:, 0, 2] = -P[:, 2], P[:, 1]
        X[:, 1, 0], X[:, 1, 2] = P[:, 2], -P[:, 0]
        X[:, 2, 0], X[:, 2, 1] = -P[:, 1], P[:, 0]
        Xt = X.transpose(0, 2, 1)
        N = Xt @ Q @ X
        r = Xt @ g
        N += (1e-9 * np.trace(N, axis1=1, axis2=2) + 1e-300)[:, None, None] * np.eye(3)
        f = np.linalg.solve(N, r[..., None])[..., 0]
        cost = y2 - np.sum(r * f, axis=1)
        nrm = cloud.normals[idx] @ posed.body_R[b].T
        cost = np.where(np.sum(f * nrm, axis=1) > 0.0, np.inf, cost)  # must push in
        return cost, P, f

    best: list[tuple[float, int]] = []
    for b in range(nb):
        s0, s1 = int(cloud.start[b]), int(cloud.start[b + 1])
        if s1 <= s0:
            continue
        idx = np.arange(s0, s0 + max(1, int(cloud.coarse[b])))
        cost, _, _ = evaluate(b, idx)
        best.append((float(np.min(cost)), b))
    best.sort()
    out = FootAwareLocalization(-1, "", np.full(3, np.nan), np.full(3, np.nan), np.inf, True)
    for c0, b in best[:DENSE_BODIES]:
        if not np.isfinite(c0):
            continue
        idx = np.arange(int(cloud.start[b]), int(cloud.start[b + 1]))
        cost, P, f = evaluate(b, idx)
        i = int(np.argmin(cost))
        if cost[i] < out.cost:
            link = str(loc.link_of_geom[int(cloud.geometry[idx[i]])])
            out = FootAwareLocalization(b, link, P[i], f[i], float(cost[i]), True)
    if out.body >= 0:
        Q, _, BB = body_terms(out.body)
        sep = _kept_dims(Q, BB) == 6
        force, point, link = out.force_F0, out.point_F0, out.link
        if sep:  # the body's wrench is observable: its line of action meets the body (§VI)
            w = np.asarray(np.linalg.solve(Q, body_terms(out.body)[1]), dtype=np.float64)
            force = w[3:]
            hit = _entry_point(loc, posed, out.body, w)
            if hit is not None:
                point, link = hit
        out = FootAwareLocalization(out.body, link, point, force, out.cost, sep)
    return out


def localize_log_with_feet(
    robot: RobotModel,
    log: Any,
    est: Mapping[str, NDArray[Any]],
    feet: FootReactions,
    solver: FootReactionSolver,
    flags: ArrayLike,
    noise_std: ArrayLike | None,
    *,
    window: float = 0.05,
    stride: float = 0.01,
) -> dict[str, NDArray[Any]]:
    """The ``estimate --localize`` keys on a robot without foot F/T, plus
    ``contact_separable`` (T,) bool (False: the contact cannot be told from a ground
    reaction; its link and point are then not reported).

    What each sample's explaining feet leave of the residuals (``feet.unexplained``) is
    averaged over the flagged samples of the last ``window`` s (back to the onset at most) and
    projected again on the complement of the feet's span at the sample; a contact is
    localized at its onset and every ``stride`` s after, and held
    in between.
    """
    n = robot.n
    time = np.asarray(log.time, dtype=float)
    T = time.shape[0]
    flags = np.asarray(flags, bool)
    # the part each sample's feet leave, averaged: the feet's reactions change fast (a robot
    # rocking under a push), their span slowly, so the average stays in the span's complement
    Y = feet.unexplained
    c = np.cumsum(np.vstack([np.zeros((1, n + 6)), Y]), axis=0)
    w = solver.weights(noise_std)
    loc = contact_localizer(robot)
    link = np.full(T, "", dtype=object)
    body = np.full(T, -1, dtype=np.int64)
    point = np.full((T, 3), np.nan)
    force = np.full((T, 3), np.nan)
    separable = np.ones(T, dtype=bool)
    onset, last = -1, -np.inf
    held: tuple[int, str, Array, Array, bool] | None = None
    pos = log.base_position
    for k in range(T):
        if not flags[k]:
            onset, held = -1, None
            continue
        if onset < 0:
            onset, last = k, -np.inf
        if held is None or time[k] - last >= stride - 1e-9:
            k0 = min(k, max(onset, int(np.searchsorted(time, time[k] - window, side="right"))))
            ym = (c[k + 1] - c[k0]) / (k + 1 - k0)
            posed = loc.pose_arrays(
                log.q[k], log.base_quaternion[k], None if pos is None else pos[k]
            )
            res = localize_with_feet(solver, posed, ym, w, feet.explaining[k])
            if res.body >= 0:
                held = (
                    res.body, res.link, posed.to_world(res.point_F0),
                    posed.world_R_base @ res.force_F0, res.separable,
                )  # fmt: skip
            last = time[k]
        if held is None:
            continue
        b, name, p_w, f_w, sep = held
        separable[k] = sep
        if sep:
            body[k], link[k], point[k] = b, name, p_w
        force[k] = f_w
    return {
        "contact_detected": flags,
        "contact_link": link.astype(str),
        "contact_point_world": point,
        "contact_force_world": force,
        "contact_body": body,
        "contact_separable": separable,
    }
