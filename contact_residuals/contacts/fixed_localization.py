"""Single-contact localization on a fixed base (§VI with the residual of eq. 7 alone).

On a fixed base the mount takes every wrench on F0: there is no r_ext, so no line of action
to cast (eq. 21-22). The contact is found from ``r = J_pᵀ f`` alone (fixed-base Jacobian of
the point p): candidate points sampled uniformly (by area) on every body's collision
surface, each with the force that fits it best,

    f_p = argmin ‖W (r − J_pᵀ f)‖²,    cost_p = ‖W (r − J_pᵀ f_p)‖²,

(``W`` = 1/σ of the residual channels; row j of ``J_pᵀ`` is ``(v_j + ω_j × p)ᵀ`` for the
joints j that move the body, the joint axes in F0), and the point of least cost wins among
those where ``f_p`` pushes (``−n·f_p ≥ |f_p| cos(friction cone)``, n the outward normal).
Then the line of action is solved for on the winning body's chain: with 6 joints the 6-D
wrench ``w = argmin ‖W (r − A_b w)‖`` (``A_b = mask_b ⊙ J_0ᵀ``) is unique; with 5 it is
``w0 + λ z`` and a pure force (Plücker ``m·f = 0``) leaves at most two λ. A line whose pushing
entry on the body exists replaces the sample (point and force; its first entry along the
line, where a pusher comes from; of two lines, the entry nearer the sample), as on a
floating base. With fewer joints the sampled point is the estimate (its
spacing bounds the error; a body moved by fewer than 3 joints cannot be localized on it).
All candidates of all bodies are scored at once (vectorized, O(points × n)).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.contacts.geometry import RobotGeometry
from contact_residuals.contacts.raycast import PosedRobot, line_of_action_kernel

Array = NDArray[np.float64]

__all__ = ["SurfaceSamples", "surface_samples", "localize_fixed"]


class SurfaceSamples:
    """Points (body frame) and outward normals sampled by area on each body's collision
    surface; ``body`` (N,), ``geom`` (N,), ``point`` (N, 3), ``normal`` (N, 3)."""

    def __init__(self, body: Any, geom: Any, point: Array, normal: Array) -> None:
        self.body = np.asarray(body, dtype=np.int64)
        self.geom = np.asarray(geom, dtype=np.int64)
        self.point = point
        self.normal = normal


def surface_samples(
    geo: RobotGeometry, per_body: int = 400, seed: int = 0, bodies: Any = None
) -> SurfaceSamples:
    """``per_body`` points uniform by area on each body's collision triangles (fixed seed)."""
    rng = np.random.default_rng(seed)
    tri_geom = np.repeat(np.arange(geo.n_geometries), np.diff(geo.tri_start))
    tri_body = geo.geom_body[tri_geom]
    out_b, out_g, out_p, out_n = [], [], [], []
    for b in np.unique(tri_body):
        if bodies is not None and not bodies[b]:
            continue
        idx = np.flatnonzero(tri_body == b)
        w = geo.area[idx]
        if w.sum() <= 0:
            continue
        pick = idx[rng.choice(idx.size, size=per_body, p=w / w.sum())]
        u, v = rng.random(per_body), rng.random(per_body)
        flip = u + v > 1.0
        u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
        out_p.append(geo.v0[pick] + u[:, None] * geo.e1[pick] + v[:, None] * geo.e2[pick])
        out_n.append(geo.normal[pick])
        out_b.append(np.full(per_body, b))
        out_g.append(tri_geom[pick])
    if not out_p:
        z = np.zeros((0, 3))
        return SurfaceSamples(np.zeros(0), np.zeros(0), z, z)
    return SurfaceSamples(
        np.concatenate(out_b), np.concatenate(out_g), np.vstack(out_p), np.vstack(out_n)
    )


def localize_fixed(
    samples: SurfaceSamples,
    posed: PosedRobot,
    ancestors: NDArray[np.bool_],
    r: Array,
    weights: Array,
    cos_cone: float,
    cast: Any,
) -> tuple[int, int, Array, Array, float, float, Array, Array]:
    """The best candidate (module docstring).

    Args:
        samples: the surface samples.
        posed: the posed robot (body poses and joint axes in F0).
        ancestors: (n+1, n) joint mask of each body.
        r: the residual of eq. 7 (n,).
        weights: 1/σ per joint channel (n,).
        cos_cone: cosine of the friction cone about the inward normal.
        cast: ``cast(point_F0, direction_F0, body) -> (hit point F0, geometry) or None``, the
            entry of a line on a body (the localizer's ray casting).

    Returns:
        ``(body, geometry, point_F0, force_F0, cost, second_cost, line_point, line_dir)``;
        body −1 when no candidate pushes.
    """
    S0 = posed.joint_axes  # (6, n): [ω; v] of each joint in F0
    R = posed.body_R[samples.body]
    P = np.einsum("kij,kj->ki", R, samples.point) + posed.body_p[samples.body]
    Nrm = np.einsum("kij,kj->ki", R, samples.normal)
    # J_pᵀ rows: v_j + ω_j × p (N, n, 3), masked by the joints moving each body
    U = S0[3:].T[None, :, :] + np.cross(S0[:3].T[None, :, :], P[:, None, :])
    U *= ancestors[samples.body][:, :, None]
    Uw = U * weights[None, :, None]
    rw = r * weights
    A = np.einsum("kja,kjb->kab", Uw, Uw)  # (N, 3, 3)
    bvec = np.einsum("kja,j->ka", Uw, rw)
    A += 1e-9 * np.trace(A, axis1=1, axis2=2)[:, None, None] * np.eye(3) + 1e-12 * np.eye(3)
    f = np.linalg.solve(A, bvec[:, :, None])[:, :, 0]
    pred = np.einsum("kja,ka->kj", Uw, f)
    cost = ((rw[None, :] - pred) ** 2).sum(axis=1)
    fn = np.linalg.norm(f, axis=1)
    pushing = -(Nrm * f).sum(axis=1) >= cos_cone * fn
    cost = np.where(pushing & (fn > 0), cost, np.inf)
    order = np.argsort(cost)
    k = int(order[0])
    if not np.isfinite(cost[k]):
        nan3 = np.full(3, np.nan)
        return -1, -1, nan3, nan3, np.inf, np.inf, nan3, nan3
    b = int(samples.body[k])
    other = order[samples.body[order] != b]
    second = float(cost[other[0]]) if other.size else np.inf
    point, geom, force = P[k].copy(), int(samples.geom[k]), f[k].copy()
    line_p, line_d = point.copy(), force / max(float(np.linalg.norm(force)), 1e-300)
    mask = ancestors[b]
    best_d = np.inf
    sample = P[k]
    for lp, ld, w in _wrench_lines(S0, mask, weights, rw):
        hit = cast(lp, ld, b, sample)
        if hit is None:
            continue
        dist = float(np.linalg.norm(hit[0] - sample))
        if dist < best_d:
            best_d = dist
            point, geom = hit
            line_p, line_d = lp, ld
            force = w[3:].copy()
    return b, geom, point, force, float(cost[k]), second, line_p, line_d


def _wrench_lines(S0: Array, mask: Array, weights: Array, rw: Array) -> list[tuple[Any, ...]]:
    """Lines of action of the pure forces (``m·f = 0`` about F0) that fit ``r`` on a chain
    of rank 6 (the wrench is unique) or 5 (``w = w0 + λ z``: the Plücker constraint is a
    quadratic in λ, up to two lines); nearest the sampled point first is the caller's."""
    Ab = (S0.T * mask[:, None]) * weights[:, None]  # (n, 6)
    U, sv, Vt = np.linalg.svd(Ab, full_matrices=True)
    if sv.size < 5 or sv[0] <= 0:
        return []
    rank = int((sv > 1e-9 * sv[0]).sum())
    w0 = Vt[:rank].T @ ((U[:, :rank].T @ rw) / sv[:rank])
    cands = []
    if rank == 6:
        cands = [w0]
    elif rank == 5:
        z = Vt[5]
        # (m0 + λ mz)·(f0 + λ fz) = 0
        a = float(z[:3] @ z[3:])
        b = float(w0[:3] @ z[3:] + z[:3] @ w0[3:])
        c = float(w0[:3] @ w0[3:])
        if abs(a) > 1e-12:
            disc = b * b - 4 * a * c
            if disc >= 0:
                cands = [
                    w0 + lam * z for lam in ((-b + sg * np.sqrt(disc)) / (2 * a) for sg in (1, -1))
                ]
        elif abs(b) > 1e-12:
            cands = [w0 - (c / b) * z]
    out = []
    for w in cands:
        lp, ld, fnorm = line_of_action_kernel(w)
        if fnorm > 0:
            out.append((lp, ld, w))
    return out
