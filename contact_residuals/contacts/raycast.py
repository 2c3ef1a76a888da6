"""Lines of action against the collision geometry (§VI, eq. 22, Fig. 9 step 1).

Body poses in F0 (:func:`pose_kernel`), the line of action of a wrench (eq. 22), a line
cast against the triangles of every body (stored in body frames; the line is moved, never
the geometry; clustered bounding boxes, slab test), the inside-a-closed-surface parity test
and the choice of the entry point on a body (push cone, clearance, contact-model prior).
Compiled kernels shared by the single- and two-contact searches.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from contact_residuals.dynamics import kernels as K

Array = NDArray[np.float64]

__all__ = ["PosedRobot", "LineHits", "line_of_action"]


# ---------------------------------------------------------------------------- kernels
@njit(cache=True)
def pose_into(ti, tf, q, mass, com, icom, R0, p0, S0, E, r, m, mc, Ib, cb, F, I0c):  # type: ignore[no-untyped-def]
    """Body poses R0, p0 in F0, joint axes S0 in F0 (6, n), F (6, n) and I0c (6, 6) (Alg. 2,
    in F0) into the given buffers (E (9,), r (3,), m (nb,), mc (nb, 3), Ib (nb, 3, 3), cb (3,)
    scratch): allocation-free.

    Composite inertias are accumulated directly in F0 as (m, m·c, Ī about F0's origin), so
    that ``F_i = Ic_i S0_i`` needs no transforms.
    """
    nb = ti.shape[0]
    for a in range(3):
        for b in range(3):
            R0[0, a, b] = 1.0 if a == b else 0.0
        p0[0, a] = 0.0
    for i in range(1, nb):
        K.jcalc(ti, tf, i, q[i - 1], E, r)
        lam = ti[i, 0]
        for a in range(3):
            acc = 0.0
            for b in range(3):
                acc += R0[lam, a, b] * r[b]
            p0[i, a] = p0[lam, a] + acc
            for b in range(3):  # R0[i] = R0[lam] @ Eᵀ
                sacc = 0.0
                for c in range(3):
                    sacc += R0[lam, a, c] * E[3 * b + c]
                R0[i, a, b] = sacc
        w0 = R0[i, 0, 0] * tf[i, 0] + R0[i, 0, 1] * tf[i, 1] + R0[i, 0, 2] * tf[i, 2]
        w1 = R0[i, 1, 0] * tf[i, 0] + R0[i, 1, 1] * tf[i, 1] + R0[i, 1, 2] * tf[i, 2]
        w2 = R0[i, 2, 0] * tf[i, 0] + R0[i, 2, 1] * tf[i, 1] + R0[i, 2, 2] * tf[i, 2]
        l0 = R0[i, 0, 0] * tf[i, 3] + R0[i, 0, 1] * tf[i, 4] + R0[i, 0, 2] * tf[i, 5]
        l1 = R0[i, 1, 0] * tf[i, 3] + R0[i, 1, 1] * tf[i, 4] + R0[i, 1, 2] * tf[i, 5]
        l2 = R0[i, 2, 0] * tf[i, 3] + R0[i, 2, 1] * tf[i, 4] + R0[i, 2, 2] * tf[i, 5]
        c0, c1, c2 = K.cross(p0[i, 0], p0[i, 1], p0[i, 2], w0, w1, w2)
        S0[0, i - 1] = w0
        S0[1, i - 1] = w1
        S0[2, i - 1] = w2
        S0[3, i - 1] = l0 + c0
        S0[4, i - 1] = l1 + c1
        S0[5, i - 1] = l2 + c2
    for i in range(nb):
        for a in range(3):
            cb[a] = (
                R0[i, a, 0] * com[i, 0]
                + R0[i, a, 1] * com[i, 1]
                + R0[i, a, 2] * com[i, 2]
                + p0[i, a]
            )
        m[i] = mass[i]
        cc = cb[0] * cb[0] + cb[1] * cb[1] + cb[2] * cb[2]
        for a in range(3):
            mc[i, a] = mass[i] * cb[a]
            for b in range(3):
                sacc = 0.0
                for u in range(3):
                    t = R0[i, a, u]
                    if t != 0.0:
                        for v in range(3):
                            sacc += t * icom[i, u, v] * R0[i, b, v]
                Ib[i, a, b] = sacc + mass[i] * ((cc if a == b else 0.0) - cb[a] * cb[b])
    for i in range(nb - 1, 0, -1):
        w0, w1, w2 = S0[0, i - 1], S0[1, i - 1], S0[2, i - 1]
        v0, v1, v2 = S0[3, i - 1], S0[4, i - 1], S0[5, i - 1]
        x0, x1, x2 = K.cross(mc[i, 0], mc[i, 1], mc[i, 2], v0, v1, v2)
        y0, y1, y2 = K.cross(mc[i, 0], mc[i, 1], mc[i, 2], w0, w1, w2)
        for a in range(3):
            F[a, i - 1] = Ib[i, a, 0] * w0 + Ib[i, a, 1] * w1 + Ib[i, a, 2] * w2
        F[0, i - 1] += x0
        F[1, i - 1] += x1
        F[2, i - 1] += x2
        F[3, i - 1] = m[i] * v0 - y0
        F[4, i - 1] = m[i] * v1 - y1
        F[5, i - 1] = m[i] * v2 - y2
        lam = ti[i, 0]
        m[lam] += m[i]
        for a in range(3):
            mc[lam, a] += mc[i, a]
            for b in range(3):
                Ib[lam, a, b] += Ib[i, a, b]
    for a in range(6):
        for b in range(6):
            I0c[a, b] = 0.0
    for a in range(3):
        for b in range(3):
            I0c[a, b] = Ib[0, a, b]
        I0c[3 + a, 3 + a] = m[0]
    x, y, z = mc[0, 0], mc[0, 1], mc[0, 2]
    I0c[0, 4], I0c[0, 5], I0c[1, 3], I0c[1, 5], I0c[2, 3], I0c[2, 4] = -z, y, z, -x, -y, x
    for a in range(3):
        for b in range(3):
            I0c[3 + b, a] = I0c[a, 3 + b]


@njit(cache=True)
def pose_kernel(ti, tf, q, mass, com, icom, R0, p0, S0, G):  # type: ignore[no-untyped-def]
    """Body poses in F0, joint axes in F0 (6, n) and G = Fᵀ I0c⁻¹ (n, 6) (Alg. 2, in F0):
    :func:`pose_into` on fresh buffers, then ``G`` by a linear solve."""
    nb = ti.shape[0]
    n = nb - 1
    F = np.empty((6, n))
    I0c = np.empty((6, 6))
    pose_into(ti, tf, q, mass, com, icom, R0, p0, S0, np.empty(9), np.empty(3), np.empty(nb),
              np.empty((nb, 3)), np.zeros((nb, 3, 3)), np.empty(3), F, I0c)  # fmt: skip
    X = np.linalg.solve(I0c, F)  # I0c⁻¹ F, so Fᵀ I0c⁻¹ = Xᵀ (I0c symmetric)
    for j in range(n):
        for a in range(6):
            G[j, a] = X[a, j]


@njit(cache=True, inline="always")
def line_crosses_box(o, d, bmin, bmax):  # type: ignore[no-untyped-def]
    """True when the infinite line ``o + t d`` crosses the box [bmin, bmax]."""
    tmin = -1e30
    tmax = 1e30
    for a in range(3):
        if abs(d[a]) < 1e-12:
            if o[a] < bmin[a] or o[a] > bmax[a]:
                return False
        else:
            t1 = (bmin[a] - o[a]) / d[a]
            t2 = (bmax[a] - o[a]) / d[a]
            if t1 > t2:
                t1, t2 = t2, t1
            if t1 > tmin:
                tmin = t1
            if t2 < tmax:
                tmax = t2
    return tmin <= tmax


@njit(cache=True, inline="always")
def line_into_body(R0, p0, b, point, direction, o, d):  # type: ignore[no-untyped-def]
    """The line ``point + t direction`` (F0) in body b's frame: ``o = R0[b]ᵀ (point − p0[b])``,
    ``d = R0[b]ᵀ direction`` (R0[b] = 0_R_b, p0[b] the body origin in F0)."""
    for a in range(3):
        so = 0.0
        sd = 0.0
        for c in range(3):
            so += R0[b, c, a] * (point[c] - p0[b, c])
            sd += R0[b, c, a] * direction[c]
        o[a] = so
        d[a] = sd


@njit(cache=True, inline="always")
def line_near_box(o, d, bmin, bmax, radius, lo, hi):  # type: ignore[no-untyped-def]
    """True when the line ``o + t d`` passes within ``radius`` of the box [bmin, bmax] (its
    box grown by ``radius``; ``lo``, ``hi`` (3,) scratch)."""
    for a in range(3):
        lo[a] = bmin[a] - radius
        hi[a] = bmax[a] + radius
    return line_crosses_box(o, d, lo, hi)


@njit(cache=True)
def cast_kernel(R0, p0, point, direction, body_ok, geom, out_t, out_g, out_cos):  # type: ignore[no-untyped-def]
    """All intersections of the line ``point + t·direction`` (F0, |direction| = 1) with the
    triangles of the geometries whose body is allowed; returns the hit count. ``geom`` is
    :attr:`RobotGeometry.packed`.

    The line is moved into each body's frame; infinite-line slab tests on each geometry's
    bounding box, then on its triangle clusters' boxes, cull most triangles; Möller-Trumbore
    on the rest. ``out_cos`` is ``dot(outward normal, direction)`` (negative: the line enters
    the surface there).
    """
    geom_body, amin, amax, geom_cluster, cluster_start, cmin, cmax, v0, e1, e2, normal = geom
    G = geom_body.shape[0]
    cap = out_t.shape[0]
    count = 0
    last_body = -1
    o = np.empty(3)
    d = np.empty(3)
    for g in range(G):
        b = geom_body[g]
        if not body_ok[b]:
            continue
        if b != last_body:
            line_into_body(R0, p0, b, point, direction, o, d)
            last_body = b
        if not line_crosses_box(o, d, amin[g], amax[g]):
            continue
        for cl in range(geom_cluster[g], geom_cluster[g + 1]):
            if not line_crosses_box(o, d, cmin[cl], cmax[cl]):
                continue
            for k in range(cluster_start[cl], cluster_start[cl + 1]):
                # Möller-Trumbore
                p_0 = d[1] * e2[k, 2] - d[2] * e2[k, 1]
                p_1 = d[2] * e2[k, 0] - d[0] * e2[k, 2]
                p_2 = d[0] * e2[k, 1] - d[1] * e2[k, 0]
                det = e1[k, 0] * p_0 + e1[k, 1] * p_1 + e1[k, 2] * p_2
                if abs(det) < 1e-18:
                    continue
                inv = 1.0 / det
                s0 = o[0] - v0[k, 0]
                s1 = o[1] - v0[k, 1]
                s2 = o[2] - v0[k, 2]
                u = (s0 * p_0 + s1 * p_1 + s2 * p_2) * inv
                if u < 0.0 or u > 1.0:
                    continue
                q0 = s1 * e1[k, 2] - s2 * e1[k, 1]
                q1 = s2 * e1[k, 0] - s0 * e1[k, 2]
                q2 = s0 * e1[k, 1] - s1 * e1[k, 0]
                v = (d[0] * q0 + d[1] * q1 + d[2] * q2) * inv
                if v < 0.0 or u + v > 1.0:
                    continue
                t = (e2[k, 0] * q0 + e2[k, 1] * q1 + e2[k, 2] * q2) * inv
                if count < cap:
                    out_t[count] = t
                    out_g[count] = g
                    out_cos[count] = normal[k, 0] * d[0] + normal[k, 1] * d[1] + normal[k, 2] * d[2]
                count += 1
    return count


@njit(cache=True)
def is_buried(count, hit_t, hit_g, t, parity):  # type: ignore[no-untyped-def]
    """True when the point at ``t`` on the line lies inside a closed surface: some geometry
    is crossed an odd number of times upstream (``parity``: scratch of one byte per
    geometry)."""
    parity[:] = 0
    for k in range(count):
        if hit_t[k] < t - 1e-7:
            parity[hit_g[k]] ^= 1
    for g in range(parity.shape[0]):
        if parity[g]:
            return True
    return False


@njit(cache=True)
def choose_entry_kernel(  # type: ignore[no-untyped-def]
    count,
    hit_t,
    hit_g,
    hit_cos,
    geom_body,
    body,
    cos_cone,
    cos_push,
    clearance,
    prior,
    mode,
    parity,
):
    """The hit of ``body`` taken as the contact point (the same-body tie-break), with its tier
    and score: ``(hit index or -1, tier 0-2 or 3, score)``.

    Among the body's entries (``cos ≤ −cos_cone``) tiers are tried in order: reachable and
    inside the push cone (``cos ≤ −cos_push``), reachable, any. Reachable: not inside a closed
    surface (:func:`is_buried`) and ``clearance`` of free line upstream (the pusher needs
    room). Within a tier, ``mode`` 0 takes the largest ``prior[g] / |cos|`` (the density of
    a point drawn uniformly on the surface of a uniformly drawn link, seen along the line:
    ``prior[g] = 1 / area(link of g)``), mode 1 the first entry along the line.
    """
    best = -1
    best_tier = 3
    best_score = -np.inf
    for h in range(count):
        g = hit_g[h]
        if geom_body[g] != body or hit_cos[h] > -cos_cone:
            continue
        t = hit_t[h]
        clear = True
        if clearance > 0.0:
            for k in range(count):
                if t - clearance < hit_t[k] < t - 1e-7:
                    clear = False
                    break
        if clear:
            clear = not is_buried(count, hit_t, hit_g, t, parity)
        tier = 2
        if clear:
            tier = 0 if hit_cos[h] <= -cos_push else 1
        score = prior[g] / -hit_cos[h] if mode == 0 else -t
        if tier < best_tier or (tier == best_tier and score > best_score):
            best, best_tier, best_score = h, tier, score
    return best, best_tier, best_score


# ---------------------------------------------------------------------------- data types
@dataclass(frozen=True)
class PosedRobot:
    """What a localization query needs of one state (cheap to build: one O(n) kernel).

    Attributes:
        body_R: 0_R_i (n+1, 3, 3); body_p: body origins in F0 (n+1, 3).
        joint_axes: joint motion axes in F0, the columns of J_0 (6, n).
        G: Fᵀ I0c⁻¹ (n, 6), so that ``J_fbᵀ w = mask_b ⊙ (J_0ᵀ w) − G w`` (eq. 9).
        world_R_base: base orientation (3, 3); base_position: F0's origin in the world (3,).
    """

    body_R: Array
    body_p: Array
    joint_axes: Array
    G: Array
    world_R_base: Array
    base_position: Array

    def to_world(self, point_F0: Array) -> Array:
        return self.world_R_base @ point_F0 + self.base_position


@dataclass(frozen=True)
class LineHits:
    """Intersections of a line with the collision geometry, sorted along the line.

    Attributes:
        t: line parameter of each hit (m, along the unit direction) (h,).
        geometry: index into :class:`RobotGeometry` (h,).
        body: moving body (h,).
        cos: dot(outward normal, direction) (h,); < 0 where the line enters the surface.
        points_F0: hit points in F0 (h, 3).
    """

    t: Array
    geometry: NDArray[np.int64]
    body: NDArray[np.int64]
    cos: Array
    points_F0: Array


@njit(cache=True)
def line_of_action_kernel(w):  # type: ignore[no-untyped-def]
    """:func:`line_of_action` of a (6,) float array (NaN line when f = 0)."""
    f0, f1, f2 = w[3], w[4], w[5]
    ff = f0 * f0 + f1 * f1 + f2 * f2
    p = np.full(3, np.nan)
    d = np.full(3, np.nan)
    if ff == 0.0:
        return p, d, 0.0
    norm = np.sqrt(ff)
    c0, c1, c2 = K.cross(f0, f1, f2, w[0], w[1], w[2])
    p[0], p[1], p[2] = c0 / ff, c1 / ff, c2 / ff
    d[0], d[1], d[2] = f0 / norm, f1 / norm, f2 / norm
    return p, d, norm


def line_of_action(r_ext: ArrayLike) -> tuple[Array, Array, float]:
    """Eq. 22 in F0: ``(point closest to F0's origin, unit direction, |f|)`` of r_ext."""
    w = np.asarray(r_ext, dtype=float).reshape(6)
    m, f = w[:3], w[3:]
    ff = float(f @ f)
    if ff == 0.0:
        return np.full(3, np.nan), np.full(3, np.nan), 0.0
    norm = float(np.sqrt(ff))
    fxm = np.array(
        [f[1] * m[2] - f[2] * m[1], f[2] * m[0] - f[0] * m[2], f[0] * m[1] - f[1] * m[0]]
    )
    return fxm / ff, f / norm, norm
