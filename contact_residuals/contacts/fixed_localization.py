"""Single-contact localization on a fixed base (§VI with the residual of eq. 7 alone).

On a fixed base the mount takes every wrench on F0: there is no r_ext, so no line of action
to cast (eq. 21-22). The contact is found from ``r = J_pᵀ f`` alone (fixed-base Jacobian of
the point p): candidate points sampled uniformly (by area) on every body's collision
surface, each with the force that fits it best,

    f_p = argmin ‖W (r − J_pᵀ f)‖²,    cost_p = ‖W (r − J_pᵀ f_p)‖²,

(``W`` = 1/σ of the residual channels; row j of ``J_pᵀ`` is ``(v_j + ω_j × p)ᵀ`` for the
joints j that move the body, the joint axes in F0), and the point of least cost wins among
those where ``f_p`` pushes (``−n·f_p ≥ |f_p| cos(friction cone)``, n the outward normal).
On every body moved by at least 5 joints the line of action is also solved for: with 6
joints the 6-D wrench ``w = argmin ‖W (r − A_b w)‖`` (``A_b = mask_b ⊙ J_0ᵀ``) is unique; with
5 it is ``w0 + λ z`` and a pure force (Plücker ``m·f = 0``) leaves at most two λ. The line's
first entry on the body (where a pusher comes from), with the cost of the pure force there
(a 6-joint chain fits any wrench exactly; only a force at a point of the body explains r), is that
body's candidate when it fits better than its best sample, as on a floating base; the body
of least cost wins. With fewer joints the sampled point is the estimate (its
spacing bounds the error; a body moved by fewer than 3 joints cannot be localized on it).
All candidates of all bodies are scored in one compiled pass (O(points × n), ≈ 0.1 µs per
point and joint).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from contact_residuals.contacts.geometry import RobotGeometry
from contact_residuals.contacts.raycast import PosedRobot, line_of_action_kernel
from contact_residuals.dynamics import kernels as K

Array = NDArray[np.float64]

__all__ = ["SurfaceSamples", "surface_samples", "localize_fixed", "fit_points_kernel"]


class SurfaceSamples:
    """Points (body frame) and outward normals sampled by area on each body's collision
    surface; ``body`` (N,), ``geom`` (N,), ``point`` (N, 3), ``normal`` (N, 3)."""

    def __init__(self, body: Any, geom: Any, point: Array, normal: Array) -> None:
        self.body = np.asarray(body, dtype=np.int64)
        self.geom = np.asarray(geom, dtype=np.int64)
        self.point = point
        self.normal = normal


def surface_samples(
    geo: RobotGeometry, per_body: int = 1000, seed: int = 0, bodies: Any = None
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
        np.concatenate(out_b),
        np.concatenate(out_g),
        np.ascontiguousarray(np.vstack(out_p)),
        np.ascontiguousarray(np.vstack(out_n)),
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
    N = samples.body.shape[0]
    P = np.empty((N, 3))
    f = np.empty((N, 3))
    cost = np.empty(N)
    rw = r * weights
    fit_points_kernel(
        posed.body_R, posed.body_p, np.ascontiguousarray(S0), ancestors, samples.body,
        samples.point, samples.normal, weights, r, cos_cone, P, f, cost,
    )  # fmt: skip
    # per body: its best sample, then (chains of ≥ 5 joints) the exact line's entry
    cands: list[tuple[float, int, int, Array, Array, Array, Array]] = []
    for b in np.unique(samples.body):
        idx = np.flatnonzero(samples.body == b)
        k = int(idx[np.argmin(cost[idx])])
        best = (float(cost[k]), int(b), int(samples.geom[k]), P[k].copy(), f[k].copy())
        line = (P[k].copy(), f[k] / max(float(np.linalg.norm(f[k])), 1e-300))
        mask = ancestors[b]
        if mask.sum() >= 5:
            Ab = (S0.T * mask[:, None]) * weights[:, None]
            for lp, ld, w in _wrench_lines(S0, mask, weights, rw):
                hit = cast(lp, ld, int(b), P[k])
                if hit is None:
                    continue
                # the pure force at the entry: a 6-joint fit is exact for any wrench, only
                # a force at a point on the body may explain r
                f_line = w[3:]
                c = float(
                    ((rw - Ab @ np.concatenate([np.cross(hit[0], f_line), f_line])) ** 2).sum()
                )
                if c < best[0]:
                    best = (c, int(b), hit[1], hit[0], f_line.copy())
                    line = (lp, ld)
        if np.isfinite(best[0]):
            cands.append((*best, *line))
    if not cands:
        nan3 = np.full(3, np.nan)
        return -1, -1, nan3, nan3, np.inf, np.inf, nan3, nan3
    cands.sort(key=lambda c: c[0])
    c0, b, geom, point, force, line_p, line_d = cands[0]
    second = cands[1][0] if len(cands) > 1 else np.inf
    return b, geom, point, force, c0, second, line_p, line_d


@njit(cache=True, fastmath=K.FASTMATH)
def fit_points_kernel(R0, p0, S0, anc, sb, sp, sn, w, r, cos_cone, P, f, cost):  # type: ignore[no-untyped-def]
    """For every sample: its point in F0 ``P``, the force ``f`` fitted to the weighted residual
    (3×3 normal equations of ``W J_pᵀ``, rows ``v_j + ω_j × p`` for the joints moving its
    body) and the cost ``‖W r‖² − bᵀ f`` (inf where f does not push into the surface)."""
    n = r.shape[0]
    rr = 0.0
    for j in range(n):
        rr += (w[j] * r[j]) ** 2
    for k in range(sb.shape[0]):
        b = sb[k]
        R = R0[b]
        px = R[0, 0] * sp[k, 0] + R[0, 1] * sp[k, 1] + R[0, 2] * sp[k, 2] + p0[b, 0]
        py = R[1, 0] * sp[k, 0] + R[1, 1] * sp[k, 1] + R[1, 2] * sp[k, 2] + p0[b, 1]
        pz = R[2, 0] * sp[k, 0] + R[2, 1] * sp[k, 1] + R[2, 2] * sp[k, 2] + p0[b, 2]
        nx = R[0, 0] * sn[k, 0] + R[0, 1] * sn[k, 1] + R[0, 2] * sn[k, 2]
        ny = R[1, 0] * sn[k, 0] + R[1, 1] * sn[k, 1] + R[1, 2] * sn[k, 2]
        nz = R[2, 0] * sn[k, 0] + R[2, 1] * sn[k, 1] + R[2, 2] * sn[k, 2]
        P[k, 0], P[k, 1], P[k, 2] = px, py, pz
        a00 = a01 = a02 = a11 = a12 = a22 = 0.0
        b0 = b1 = b2 = 0.0
        for j in range(n):
            if not anc[b, j]:
                continue
            c0, c1, c2 = K.cross(S0[0, j], S0[1, j], S0[2, j], px, py, pz)
            ww = w[j] * w[j]
            u0, u1, u2 = S0[3, j] + c0, S0[4, j] + c1, S0[5, j] + c2
            a00 += ww * u0 * u0
            a01 += ww * u0 * u1
            a02 += ww * u0 * u2
            a11 += ww * u1 * u1
            a12 += ww * u1 * u2
            a22 += ww * u2 * u2
            b0 += ww * u0 * r[j]
            b1 += ww * u1 * r[j]
            b2 += ww * u2 * r[j]
        ridge = 1e-9 * (a00 + a11 + a22) + 1e-12
        a00 += ridge
        a11 += ridge
        a22 += ridge
        k00 = a11 * a22 - a12 * a12
        k01 = a02 * a12 - a01 * a22
        k02 = a01 * a12 - a02 * a11
        k11 = a00 * a22 - a02 * a02
        k12 = a01 * a02 - a00 * a12
        k22 = a00 * a11 - a01 * a01
        det = a00 * k00 + a01 * k01 + a02 * k02
        f0 = (k00 * b0 + k01 * b1 + k02 * b2) / det
        f1 = (k01 * b0 + k11 * b1 + k12 * b2) / det
        f2 = (k02 * b0 + k12 * b1 + k22 * b2) / det
        f[k, 0], f[k, 1], f[k, 2] = f0, f1, f2
        fn = np.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
        if fn > 0.0 and -(nx * f0 + ny * f1 + nz * f2) >= cos_cone * fn:
            cost[k] = max(rr - (b0 * f0 + b1 * f1 + b2 * f2), 0.0)
        else:
            cost[k] = np.inf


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
                roots = [(-b + sg * np.sqrt(disc)) / (2 * a) for sg in (1, -1)]
            else:  # noise: no exact pure force, the λ nearest to one
                roots = [-b / (2 * a)]
            cands = [w0 + lam * z for lam in roots]
        elif abs(b) > 1e-12:
            cands = [w0 - (c / b) * z]
    out = []
    for w in cands:
        lp, ld, fnorm = line_of_action_kernel(w)
        if fnorm > 0:
            out.append((lp, ld, w))
    return out
