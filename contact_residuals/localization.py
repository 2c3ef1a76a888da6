"""Contact point localization from the two residuals (paper §VI, eq. 21-22, Fig. 9).

One unknown contact force f at an unknown point p gives ``r_ext ≈ [p × f; f]`` (eq. 18, in F0
about F0's origin), so the contact lies on the line of action (eq. 22)

    l(s) = (f × m) / |f|² + s f,     f = r_ext,f,  m = r_ext,m.

The procedure (Fig. 9):

1. cast the line against the robot's collision geometry (:mod:`geometry`, triangles stored in
   the moving bodies' frames: the line is transformed into each body frame, the geometry never
   moves) and keep the *entry* points of a pushing force: the force points into the surface,
   ``dot(outward normal, f) < 0``, and lies in a friction cone about the inward normal;
2. for every rigid body with an entry point, predict the internal residual the force would
   cause there, ``J_fb(p)ᵀ f = A_b w`` with ``A_b = mask_b ⊙ J_0ᵀ − Fᵀ I0c⁻¹`` (eq. 9, 12) and
   ``w = r_ext``, and compare it with the measured ``r_int`` (mismatch ``‖r_int − α A_b w‖``,
   α = 1 or fitted by least squares, α ≥ 0);
3. the best body wins. Points of one rigid body on the same line give the *same* ``J_fbᵀ f``
   (``w`` is the same wrench), so residuals cannot separate them: the tie is broken with
   geometry and the body is reported separately from the point. Entries inside the contact
   model's push cone (``push_cone_deg`` about the inward normal) with ``clearance`` of free
   line upstream (a pusher comes from outside and needs room) are preferred; among those the
   most probable one under the contact model (a uniformly drawn link, a uniform point on its
   surface: weight ``1 / (area(link) |cos θ|)``, the surface density seen along the line), or
   the first along the line (``entry_prior="first"``). Reachable also means *not inside a
   closed surface* (an odd number of crossings of some mesh upstream): links' meshes
   interpenetrate at the joints. On 3000 random reachable Talos contacts with the exact
   line: the first pushing entry 97.4 %, the entry with the inward normal best aligned with
   the push 93.2 %, the first reachable one in the cone 98.5 %, the weighted choice 98.8 %
   (the rest are true ties: several equally valid points, e.g. two facing gripper fingers);
4. with noise levels (``noise_std``, as :func:`localize_log` gives from its calibration
   window, floored by :meth:`ContactLocalizer.effective_noise`), steps 1-3 become one
   search over *every* body b: the wrench fitted to both residuals,
   ``w_b = argmin ‖W_e(r_ext − w)‖² + ‖W_i(r_int − A_b w)‖²`` (one pass down the tree gives
   all of them: the normal equations of a body are its parent's plus one joint's terms);
   ``w_b``'s own line of action (with ``refine``; else the line of r_ext) is cast and its
   entry on b chosen as in step 3; the score is ``½ cost_b² + penalty`` (the entry's tier
   and −log density: the contact model as a prior), and the lowest wins. Bodies are taken
   in increasing cost and the search stops when ``½ cost²`` alone exceeds the best score
   (branch and bound), so 1-3 bodies are cast. Using every body, not only those the r_ext
   line hits, matters under noise: the true body's line may miss its surface by millimetres
   while the fit of both residuals, whose joint channels measure the moments about each
   axis on the chain, puts it back.

Degenerate cases return ``localized = False`` with a reason: force below ``min_force``, a
line that hits no surface, no entry inside the friction cone. Nothing is guessed.

Noise: per-sample lines from a K_ext = 50 s⁻¹ residual scatter by several degrees under the
standard noise profile; :func:`localize_log` therefore localizes from residuals averaged over
the last ``window`` seconds of samples flagged as in contact (see its docstring).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from . import _kernels as K
from .detection import ContactDetector, DetectorConfig, starts_in_contact
from .errors import ContactResidualsError
from .forces import weighted_point_force
from .geometry import RobotGeometry, robot_geometry
from .model import RobotModel
from .spatial import quaternion_to_rotation
from .state import RobotState, check_vector

__all__ = [
    "Localization",
    "PairLocalization",
    "PosedRobot",
    "LineHits",
    "ContactLocalizer",
    "localize_contact",
    "localize_log",
    "line_of_action",
    "contact_localizer",
    "SampledContact",
    "sample_surface_contacts",
]

Array = NDArray[np.float64]


# ---------------------------------------------------------------------------- kernels
@njit(cache=True)
def _pose_kernel(ti, tf, q, mass, com, icom, R0, p0, S0, G):  # type: ignore[no-untyped-def]
    """Body poses in F0, joint axes in F0 (6, n) and G = Fᵀ I0c⁻¹ (n, 6) (Alg. 2, in F0).

    Composite inertias are accumulated directly in F0 as (m, m·c, Ī about F0's origin), so
    that ``F_i = Ic_i S0_i`` needs no transforms. Allocation-light scalar loops.
    """
    nb = ti.shape[0]
    n = nb - 1
    E = np.empty(9)
    r = np.empty(3)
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
    m = np.empty(nb)
    mc = np.empty((nb, 3))
    Ib = np.zeros((nb, 3, 3))
    for i in range(nb):
        c = np.empty(3)
        for a in range(3):
            c[a] = (
                R0[i, a, 0] * com[i, 0]
                + R0[i, a, 1] * com[i, 1]
                + R0[i, a, 2] * com[i, 2]
                + p0[i, a]
            )
        m[i] = mass[i]
        cc = c[0] * c[0] + c[1] * c[1] + c[2] * c[2]
        for a in range(3):
            mc[i, a] = mass[i] * c[a]
            for b in range(3):
                sacc = 0.0
                for u in range(3):
                    t = R0[i, a, u]
                    if t != 0.0:
                        for v in range(3):
                            sacc += t * icom[i, u, v] * R0[i, b, v]
                Ib[i, a, b] = sacc + mass[i] * ((cc if a == b else 0.0) - c[a] * c[b])
    F = np.empty((6, n))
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
    I0c = np.zeros((6, 6))
    for a in range(3):
        for b in range(3):
            I0c[a, b] = Ib[0, a, b]
        I0c[3 + a, 3 + a] = m[0]
    x, y, z = mc[0, 0], mc[0, 1], mc[0, 2]
    I0c[0, 4], I0c[0, 5], I0c[1, 3], I0c[1, 5], I0c[2, 3], I0c[2, 4] = -z, y, z, -x, -y, x
    for a in range(3):
        for b in range(3):
            I0c[3 + b, a] = I0c[a, 3 + b]
    X = np.linalg.solve(I0c, F)  # I0c⁻¹ F, so Fᵀ I0c⁻¹ = Xᵀ (I0c symmetric)
    for j in range(n):
        for a in range(6):
            G[j, a] = X[a, j]


@njit(cache=True, inline="always")
def _slab(o, d, bmin, bmax):  # type: ignore[no-untyped-def]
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


@njit(cache=True)
def _cast_kernel(R0, p0, point, direction, body_ok, geom, out_t, out_g, out_cos):  # type: ignore[no-untyped-def]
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
            for a in range(3):
                so = 0.0
                sd = 0.0
                for c in range(3):
                    so += R0[b, c, a] * (point[c] - p0[b, c])
                    sd += R0[b, c, a] * direction[c]
                o[a] = so
                d[a] = sd
            last_body = b
        if not _slab(o, d, amin[g], amax[g]):
            continue
        for cl in range(geom_cluster[g], geom_cluster[g + 1]):
            if not _slab(o, d, cmin[cl], cmax[cl]):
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
def _select_score_kernel(  # type: ignore[no-untyped-def]
    count,
    hit_t,
    hit_g,
    hit_cos,
    geom_body,
    cos_cone,
    anc,
    S0,
    G,
    w,
    r_int,
    wi,
    fit,
    first_t,
    first_g,
    cand,
    cand_e,
    cand_a,
):
    """Per body: the first entry along the line (inside the friction cone) and the mismatch
    ``‖W(r_int − α A_b w)‖`` of the predicted internal residual (eq. 12). Returns
    ``(number of entries, number of candidate bodies)``; candidates are written unsorted."""
    nb = anc.shape[0]
    n = anc.shape[1]
    for b in range(nb):
        first_t[b] = np.inf
        first_g[b] = -1
    n_ent = 0
    for h in range(count):
        if hit_cos[h] <= -cos_cone:
            n_ent += 1
            b = geom_body[hit_g[h]]
            if hit_t[h] < first_t[b]:
                first_t[b] = hit_t[h]
                first_g[b] = hit_g[h]
    nc = 0
    jw = np.empty(n)
    gw = np.empty(n)
    for j in range(n):
        a = 0.0
        c = 0.0
        for k in range(6):
            a += S0[k, j] * w[k]
            c += G[j, k] * w[k]
        jw[j] = a
        gw[j] = c
    for b in range(nb):
        if first_g[b] < 0:
            continue
        tt = 0.0
        tr = 0.0
        rr = 0.0
        for j in range(n):
            tau = (anc[b, j] * jw[j] - gw[j]) * wi[j]
            rj = r_int[j] * wi[j]
            tt += tau * tau
            tr += tau * rj
            rr += rj * rj
        alpha = 1.0
        if fit:
            alpha = max(tr, 0.0) / tt if tt > 0 else 1.0
        e2 = rr - 2.0 * alpha * tr + alpha * alpha * tt
        cand[nc] = b
        cand_e[nc] = np.sqrt(max(e2, 0.0))
        cand_a[nc] = alpha
        nc += 1
    return n_ent, nc


@njit(cache=True)
def _buried(count, hit_t, hit_g, t, parity):  # type: ignore[no-untyped-def]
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
def _choose_entry_kernel(  # type: ignore[no-untyped-def]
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
    surface (:func:`_buried`) and ``clearance`` of free line upstream (the pusher needs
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
            clear = not _buried(count, hit_t, hit_g, t, parity)
        tier = 2
        if clear:
            tier = 0 if hit_cos[h] <= -cos_push else 1
        score = prior[g] / -hit_cos[h] if mode == 0 else -t
        if tier < best_tier or (tier == best_tier and score > best_score):
            best, best_tier, best_score = h, tier, score
    return best, best_tier, best_score


@njit(cache=True)
def _fused_all_kernel(  # type: ignore[no-untyped-def]
    parent, anc, S0, G, r_ext, r_int, we, wi, N, rhs, cost, W
):
    """For every body b, the wrench fitted to both residuals (eq. 12, 17)

        w_b = argmin ‖W_e(r_ext − w)‖² + ‖W_i(r_int − A_b w)‖²,  A_b = mask_b ⊙ J_0ᵀ − Fᵀ I0c⁻¹,

    and the fit's residual norm, in one pass down the tree: row j of A_b is ``S_jᵀ − G_j`` on
    b's chain and ``−G_j`` elsewhere, so the normal equations of a body are its parent's plus
    the terms of the joint between them (``N_b = N_λ(b) + w_j²(S_j S_jᵀ − S_j G_jᵀ − G_j S_jᵀ)``,
    ``rhs_b = rhs_λ(b) + w_j² r_j S_j``). ``anc`` (nb, n): 1 where joint j is on b's chain.
    Scratch ``N`` (nb, 6, 6), ``rhs`` (nb, 6); outputs ``cost`` (nb,), ``W`` (nb, 6).
    """
    nb = parent.shape[0]
    n = nb - 1
    for a in range(6):
        rhs[0, a] = we[a] * we[a] * r_ext[a]
        for c in range(6):
            N[0, a, c] = 0.0
        N[0, a, a] = we[a] * we[a]
    for j in range(n):
        w2 = wi[j] * wi[j]
        for a in range(6):
            rhs[0, a] -= w2 * r_int[j] * G[j, a]
            for c in range(6):
                N[0, a, c] += w2 * G[j, a] * G[j, c]
    for i in range(1, nb):
        lam = parent[i]
        j = i - 1
        w2 = wi[j] * wi[j]
        for a in range(6):
            rhs[i, a] = rhs[lam, a] + w2 * r_int[j] * S0[a, j]
            for c in range(6):
                N[i, a, c] = N[lam, a, c] + w2 * (
                    S0[a, j] * S0[c, j] - S0[a, j] * G[j, c] - G[j, a] * S0[c, j]
                )
    for b in range(nb):
        K.cholesky_solve(N[b], rhs[b], W[b], 0.0)
    # residual norms, evaluated directly (no cancellation when the fit is exact)
    for b in range(nb):
        e = 0.0
        for a in range(6):
            d = we[a] * (r_ext[a] - W[b, a])
            e += d * d
        for j in range(n):
            pred = 0.0
            for a in range(6):
                pred += (anc[b, j] * S0[a, j] - G[j, a]) * W[b, a]
            d = wi[j] * (r_int[j] - pred)
            e += d * d
        cost[b] = np.sqrt(e)


@njit(cache=True)
def _effective_noise_kernel(noise_std, r_int, r_ext, rho, out):  # type: ignore[no-untyped-def]
    """``out`` = ``noise_std`` with the model-error floor added in quadrature (see
    :meth:`ContactLocalizer.effective_noise`)."""
    n = r_int.shape[0]
    fi = 0.0
    for j in range(n):
        fi = max(fi, abs(r_int[j]))
    fm = np.sqrt(r_ext[0] ** 2 + r_ext[1] ** 2 + r_ext[2] ** 2)
    ff = np.sqrt(r_ext[3] ** 2 + r_ext[4] ** 2 + r_ext[5] ** 2)
    for k in range(n + 6):
        floor = rho * (fi if k < n else (fm if k < n + 3 else ff))
        out[k] = max(np.sqrt(noise_std[k] ** 2 + floor * floor), 1e-12)


@njit(cache=True)
def _fused_search_kernel(  # type: ignore[no-untyped-def]
    R0,
    p0,
    parent,
    anc,
    S0,
    G,
    r_ext,
    r_int,
    noise_std,
    ok_bodies,
    body_ok,
    only,
    geom,
    hit_t,
    hit_g,
    hit_cos,
    parity,
    prior,
    params,
    N,
    rhs,
    cost,
    W,
    out_bodies,
    out_scores,
    out_point,
    out_line,
):
    """Step 4 of the module docstring in one call: :func:`_fused_all_kernel`, then bodies in
    order of ``½ cost²``, each one's line of action cast (first against the body alone, then
    against everything for reachability), scored ``½ cost² + penalty(entry)``; stops when
    ``½ cost²`` of the next body exceeds the best score (branch and bound).

    ``params`` = (min_force, cos_cone, cos_push, clearance, mode, log density ref, tier-1
    penalty, tier-2 penalty, refine, model error); ``noise_std`` before the model-error
    floor. Returns ``(best body or -1, geometry, best score, second score or lower bound,
    number of bodies scored)``; ``out_point`` (3,) the point,
    ``out_line`` (6,) line point and direction, ``W[best]`` the wrench, ``out_bodies`` /
    ``out_scores`` the scored bodies in the order tried.
    """
    geom_body = geom[0]
    n = anc.shape[1]
    sigma = np.empty(n + 6)
    _effective_noise_kernel(noise_std, r_int, r_ext, params[9], sigma)
    we = np.empty(6)
    wi = np.empty(n)
    for a in range(6):
        we[a] = 1.0 / sigma[n + a]
    for j in range(n):
        wi[j] = 1.0 / sigma[j]
    _fused_all_kernel(parent, anc, S0, G, r_ext, r_int, we, wi, N, rhs, cost, W)
    min_force, cos_cone, cos_push, clearance = params[0], params[1], params[2], params[3]
    mode = int(params[4])
    log_ref = params[5]
    refine = params[8] > 0.5
    m = ok_bodies.shape[0]
    c = np.empty(m)
    for k in range(m):
        c[k] = cost[ok_bodies[k]]
    order = np.argsort(c)
    best = -1
    best_g = -1
    best_J = np.inf
    second = np.inf
    scored = 0
    pl, dl, fl = _line_of_action_kernel(r_ext)
    for k in range(m):
        b = ok_bodies[order[k]]
        J0 = 0.5 * cost[b] * cost[b]
        if best >= 0 and J0 >= best_J:
            if J0 < second:
                second = J0  # a lower bound for the bodies not cast
            break
        if refine:
            p, d, fn = _line_of_action_kernel(W[b])
            if not fn >= min_force:
                continue
        else:
            p, d = pl, dl
        only[b] = True
        cnt = _cast_kernel(R0, p0, p, d, only, geom, hit_t, hit_g, hit_cos)
        only[b] = False
        cnt = min(cnt, hit_t.shape[0])
        enters = False
        for h in range(cnt):
            if hit_cos[h] <= -cos_cone:
                enters = True
                break
        if not enters:
            continue
        cnt = _cast_kernel(R0, p0, p, d, body_ok, geom, hit_t, hit_g, hit_cos)
        cnt = min(cnt, hit_t.shape[0])
        h, tier, score = _choose_entry_kernel(
            cnt,
            hit_t,
            hit_g,
            hit_cos,
            geom_body,
            b,
            cos_cone,
            cos_push,
            clearance,
            prior,
            mode,
            parity,
        )
        if h < 0:
            continue
        J = J0 + (0.0 if tier == 0 else params[6] if tier == 1 else params[7])
        if mode == 0:
            J += log_ref - np.log(score)
        out_bodies[scored] = b
        out_scores[scored] = J
        scored += 1
        if J < best_J:
            second = best_J
            best, best_g, best_J = b, hit_g[h], J
            for a in range(3):
                out_point[a] = p[a] + hit_t[h] * d[a]
                out_line[a] = p[a]
                out_line[3 + a] = d[a]
        elif J < second:
            second = J
    return best, best_g, best_J, second, scored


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


@dataclass(frozen=True)
class Localization:
    """Result of one single-contact localization query.

    Attributes:
        localized: True when a contact point was found.
        reason: why not, when ``localized`` is False ('' otherwise).
        link: URDF link of the chosen collision geometry ('' when none).
        body: moving body (rigid body) of the contact, -1 when none. The residuals identify
            the body; the point on it is chosen by geometry (see module docstring).
        point_world, point_base: contact point in the world and in F0 (NaN when none).
        force_world, force_base: contact force (eq. 19, or refined from both residuals);
            also given when the line hits nothing (NaN only below ``min_force``).
        mismatch: ‖r_int − α J_fb(p)ᵀ f‖ of the chosen body; with noise levels, the score
            ``sqrt(cost² + 2·penalty)`` of the fused fit (cost: weighted residual norm of the
            body's wrench fitted to both residuals; penalty: −log prior of its entry point).
        second_mismatch: the same for the best *other* body (inf when there is none; with
            noise levels a lower bound when that body was not cast).
        ambiguity: mismatch / second_mismatch (0: unambiguous, near 1: ambiguous).
        scale: fitted α (1 when the scale is not fitted).
        n_candidates: number of entry points considered; n_bodies: distinct bodies.
        line_point_base, line_direction_base: the line of eq. 22 in F0 (point closest to F0's
            origin, unit direction along f).
        candidate_bodies, candidate_mismatches: all bodies tried and their mismatches.
    """

    localized: bool
    reason: str
    link: str
    body: int
    point_world: Array
    point_base: Array
    force_world: Array
    force_base: Array
    mismatch: float
    second_mismatch: float
    ambiguity: float
    scale: float
    n_candidates: int
    n_bodies: int
    line_point_base: Array
    line_direction_base: Array
    candidate_bodies: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    candidate_mismatches: Array = field(default_factory=lambda: np.zeros(0))


@dataclass(frozen=True)
class PairLocalization:
    """Two simultaneous unknown contacts (beyond the paper).

    Attributes:
        localized: True when a consistent pair was found.
        reason: why not.
        links, bodies: per contact (2,).
        points_world, points_base, forces_world, forces_base: (2, 3).
        mismatch: ``sqrt(r² + 2·penalties)``, r the weighted residual of eq. 20 at the two
            points (see :mod:`contact_residuals.pair_localization`).
        second_mismatch: the same for the best other body pair (a lower bound when that
            pair was not searched).
    """

    localized: bool
    reason: str
    links: tuple[str, str]
    bodies: NDArray[np.int64]
    points_world: Array
    points_base: Array
    forces_world: Array
    forces_base: Array
    mismatch: float
    second_mismatch: float

    @classmethod
    def failed(cls, reason: str) -> PairLocalization:
        """A result with ``localized`` False and NaN points/forces."""
        nan = np.full((2, 3), np.nan)
        return cls(
            False,
            reason,
            ("", ""),
            np.array([-1, -1]),
            nan,
            nan.copy(),
            nan.copy(),
            nan.copy(),
            float("nan"),
            float("nan"),
        )


_NAN3 = np.full(3, np.nan)


@njit(cache=True)
def _line_of_action_kernel(w):  # type: ignore[no-untyped-def]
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


# ---------------------------------------------------------------------------- localizer
class ContactLocalizer:
    """Single (and paired) contact localization for one robot; geometry built once.

    Args:
        robot: floating-base robot model.
        min_force: forces below this (N) are not localized.
        friction_cone_deg: half-angle of the cone about the inward normal in which a pushing
            contact force must lie (entries outside it are discarded); 90 keeps every entry.
        fit_scale: fit α ≥ 0 per candidate body in ``‖r_int − α J_fbᵀ f‖`` (robust to a gain
            difference between the two residuals and to a filtered transient).
        refine: with noise levels, cast each body's own fitted line of action (module
            docstring, step 4); False casts the line of r_ext for every body.
        exclude_bodies: bodies never considered (e.g. bodies whose contacts F/T sensors see).
        push_cone_deg: the contact model's cone about the inward normal (the benchmark's
            pushes lie within 30°): on the chosen body, entries inside it are preferred.
        clearance: entries with this much free line upstream are preferred (the pusher
            needs room), m.
        entry_prior: how to choose among the preferred entries of the chosen body (the
            residuals cannot): ``"link"`` the most probable one for a uniformly drawn link
            and a uniformly drawn point on its surface (weight ``1 / (area(link) |cos|)``),
            ``"first"`` the first along the line.
        model_error: relative floor added to given noise levels (:meth:`effective_noise`).
        max_hits: capacity of the hit buffer.
    """

    def __init__(
        self,
        robot: RobotModel,
        *,
        min_force: float = 2.0,
        friction_cone_deg: float = 60.0,
        fit_scale: bool = True,
        refine: bool = True,
        exclude_bodies: Sequence[int] = (),
        push_cone_deg: float = 30.0,
        clearance: float = 0.05,
        entry_prior: str = "link",
        model_error: float = 2e-3,
        max_hits: int = 4096,
    ) -> None:
        if not robot.floating:
            raise ContactResidualsError(f"robot {robot.name!r} is fixed-base; floating required")
        if not 0 < friction_cone_deg <= 90:
            raise ContactResidualsError("friction_cone_deg must be in (0, 90]")
        self.robot = robot
        self.geometry: RobotGeometry = robot_geometry(robot)
        self.min_force = float(min_force)
        self.cos_cone = float(np.cos(np.radians(friction_cone_deg)))
        self.fit_scale = bool(fit_scale)
        self.refine = bool(refine)
        if not 0 < push_cone_deg <= 90:
            raise ContactResidualsError("push_cone_deg must be in (0, 90]")
        if entry_prior not in ("link", "first"):
            raise ContactResidualsError("entry_prior must be 'link' or 'first'")
        self.cos_push = float(np.cos(np.radians(push_cone_deg)))
        if not model_error >= 0:
            raise ContactResidualsError("model_error must be non-negative")
        self.model_error = float(model_error)
        self._cloud: Any = None
        self.clearance = float(clearance)
        self._prior_mode = 0 if entry_prior == "link" else 1
        geo = self.geometry
        link_area: dict[str, float] = {}
        for g, lk in enumerate(geo.links):
            a = float(geo.area[geo.tri_start[g] : geo.tri_start[g + 1]].sum())
            link_area[lk] = link_area.get(lk, 0.0) + a
        self._parity = np.zeros(geo.n_geometries, dtype=np.uint8)
        self._geom_prior = np.array([1.0 / max(link_area[lk], 1e-12) for lk in geo.links])
        self.body_ok = self.geometry.body_has_geometry.copy()
        for b in exclude_bodies:
            self.body_ok[int(b)] = False
        self.ancestors = robot.ancestors.astype(float)
        self._ti, self._tf = robot.tree_int, robot.tree_float
        self._mass = np.ascontiguousarray(robot.mass)
        self._com = np.ascontiguousarray(robot.com)
        self._icom = np.ascontiguousarray(robot.inertia_com)
        self._t = np.zeros(max_hits)
        self._g = np.zeros(max_hits, dtype=np.int64)
        self._c = np.zeros(max_hits)
        self._link_of_geom = np.array(self.geometry.links)
        nb = robot.n + 1
        self._ones = np.ones(robot.n)
        self._first_t = np.zeros(nb)
        self._first_g = np.zeros(nb, dtype=np.int64)
        self._cand = np.zeros(nb, dtype=np.int64)
        self._cand_e = np.zeros(nb)
        self._cand_a = np.zeros(nb)
        self._parent = np.ascontiguousarray(robot.tree_int[:, 0], dtype=np.int64)
        self._ok_bodies = np.flatnonzero(self.body_ok).astype(np.int64)
        self._N = np.zeros((nb, 6, 6))
        self._rhs = np.zeros((nb, 6))
        self._cost = np.zeros(nb)
        self._W = np.zeros((nb, 6))
        self._density_ref = float(self._geom_prior.max()) / self.cos_cone
        self._only_body = np.zeros(nb, dtype=bool)
        self._point = np.zeros(3)
        self._line = np.zeros(6)
        self._fused_params = np.array(
            [
                self.min_force,
                self.cos_cone,
                self.cos_push,
                self.clearance,
                float(self._prior_mode),
                np.log(self._density_ref),
                self.TIER_PENALTY[1],
                self.TIER_PENALTY[2],
                1.0 if self.refine else 0.0,
                self.model_error,
            ]
        )

    # ------------------------------------------------------------------ kinematics
    def pose(self, state: RobotState) -> PosedRobot:
        """Body poses, joint axes and Fᵀ I0c⁻¹ at a state (one O(n) kernel, ≈ 10 µs)."""
        state.check_robot(self.robot.n)
        return self.pose_arrays(state.q, state.base_quaternion, state.base_position)

    def pose_arrays(
        self, q: Array, base_quaternion: Array, base_position: Array | None = None
    ) -> PosedRobot:
        """:meth:`pose` from raw arrays (no validation; the batch path)."""
        nb = self.robot.n + 1
        R0 = np.empty((nb, 3, 3))
        p0 = np.empty((nb, 3))
        S0 = np.empty((6, nb - 1))
        G = np.empty((nb - 1, 6))
        _pose_kernel(
            self._ti,
            self._tf,
            np.ascontiguousarray(q, dtype=float),
            self._mass,
            self._com,
            self._icom,
            R0,
            p0,
            S0,
            G,
        )
        return PosedRobot(
            body_R=R0,
            body_p=p0,
            joint_axes=S0,
            G=G,
            world_R_base=quaternion_to_rotation(np.asarray(base_quaternion, dtype=float)),
            base_position=np.zeros(3) if base_position is None else np.asarray(base_position),
        )

    # ------------------------------------------------------------------ geometry
    def _cast(
        self, posed: PosedRobot, point_F0: Array, direction_F0: Array, bodies: NDArray[np.bool_]
    ) -> int:
        """Cast a line (F0, unit direction) into the hit buffers; returns the stored count."""
        cnt = _cast_kernel(
            posed.body_R,
            posed.body_p,
            point_F0,
            direction_F0,
            bodies,
            self.geometry.packed,
            self._t,
            self._g,
            self._c,
        )
        return min(int(cnt), self._t.shape[0])

    def cast_line(
        self,
        posed: PosedRobot,
        point_F0: Array,
        direction_F0: Array,
        bodies: NDArray[np.bool_] | None = None,
    ) -> LineHits:
        """All intersections of a line (F0) with the collision geometry, sorted along it."""
        d = np.asarray(direction_F0, dtype=float)
        d = d / np.linalg.norm(d)
        p = np.asarray(point_F0, dtype=float)
        ok = self.body_ok if bodies is None else bodies
        cnt = self._cast(posed, p, d, ok)
        order = np.argsort(self._t[:cnt])
        t = self._t[:cnt][order]
        g = self._g[:cnt][order]
        return LineHits(
            t=t,
            geometry=g,
            body=self.geometry.geom_body[g],
            cos=self._c[:cnt][order],
            points_F0=p[None, :] + t[:, None] * d[None, :],
        )

    # ------------------------------------------------------------------ scoring
    def predicted_internal(self, posed: PosedRobot, wrench_F0: Array) -> Array:
        """``J_fb,bᵀ`` applied to a wrench for every body: (n+1, n) = mask ⊙ J_0ᵀw − G w."""
        jw = posed.joint_axes.T @ wrench_F0
        return self.ancestors * jw[None, :] - (posed.G @ wrench_F0)[None, :]

    def _entries(self, hits: LineHits) -> NDArray[np.bool_]:
        return hits.cos <= -self.cos_cone

    def _choose_entry(self, cnt: int, body: int) -> int:
        """Index into the last cast's hit buffers of the contact point on ``body`` (-1: none)."""
        return int(self._choose_entry_full(cnt, body)[0])

    def _choose_entry_full(self, cnt: int, body: int) -> tuple[int, int, float]:
        h, tier, score = _choose_entry_kernel(
            cnt,
            self._t,
            self._g,
            self._c,
            self.geometry.geom_body,
            body,
            self.cos_cone,
            self.cos_push,
            self.clearance,
            self._geom_prior,
            self._prior_mode,
            self._parity,
        )
        return int(h), int(tier), float(score)

    def entry_on_body(
        self, posed: PosedRobot, point_F0: Array, direction_F0: Array, body: int
    ) -> tuple[Array, int] | None:
        """The contact point the localizer takes on ``body`` for a line of action (F0):
        ``(point in F0, geometry index)``, or None when the line does not enter the body."""
        d = np.asarray(direction_F0, dtype=float)
        d = d / np.linalg.norm(d)
        p = np.asarray(point_F0, dtype=float)
        cnt = self._cast(posed, p, d, self.body_ok)
        h = self._choose_entry(cnt, int(body))
        if h < 0:
            return None
        return p + float(self._t[h]) * d, int(self._g[h])

    def localize_posed(
        self,
        posed: PosedRobot,
        r_int: Array,
        r_ext: Array,
        noise_std: Array | None = None,
    ) -> Localization:
        """Localize one contact at a posed state (see :meth:`localize`)."""
        r_int = np.asarray(r_int, dtype=float)
        r_ext = np.asarray(r_ext, dtype=float)
        p_line, d_line, fnorm = _line_of_action_kernel(r_ext)
        force_base = r_ext[3:].copy()
        force_world = posed.world_R_base @ force_base
        if not fnorm >= self.min_force:
            return self._fail(
                f"force {fnorm:.3g} N below min_force {self.min_force:g} N",
                p_line,
                d_line,
                _NAN3,
                _NAN3,
            )
        if noise_std is not None:
            return self._localize_fused(posed, r_int, r_ext, noise_std, p_line, d_line)
        geo = self.geometry
        cnt = self._cast(posed, p_line, d_line, self.body_ok)
        wi = self._ones
        n_ent, nc = _select_score_kernel(
            cnt,
            self._t,
            self._g,
            self._c,
            geo.geom_body,
            self.cos_cone,
            self.ancestors,
            posed.joint_axes,
            posed.G,
            r_ext,
            r_int,
            wi,
            self.fit_scale,
            self._first_t,
            self._first_g,
            self._cand,
            self._cand_e,
            self._cand_a,
        )
        if nc == 0:
            why = (
                "line of action hits no collision geometry"
                if cnt == 0
                else ("no entry point of a pushing force within the friction cone")
            )
            return self._fail(why, p_line, d_line, force_base, force_world)
        e = self._cand_e[:nc]
        order = np.argsort(e)
        bodies = self._cand[:nc][order]
        e = e[order]
        best = int(bodies[0])
        e_best = float(e[0])
        e_second = float(e[1]) if nc > 1 else float("inf")
        scale = float(self._cand_a[:nc][order[0]])
        h_best = self._choose_entry(cnt, best)
        geom = int(self._g[h_best])
        point_F0 = p_line + float(self._t[h_best]) * d_line
        return Localization(
            localized=True,
            reason="",
            link=str(self._link_of_geom[geom]),
            body=best,
            point_world=posed.to_world(point_F0),
            point_base=point_F0.copy(),
            force_world=force_world,
            force_base=force_base,
            mismatch=e_best,
            second_mismatch=e_second,
            ambiguity=e_best / e_second if np.isfinite(e_second) and e_second > 0 else 0.0,
            scale=scale,
            n_candidates=int(n_ent),
            n_bodies=int(nc),
            line_point_base=p_line,
            line_direction_base=d_line,
            candidate_bodies=bodies.copy(),
            candidate_mismatches=e.copy(),
        )

    #: −log prior of an entry outside the contact model: reachable but outside the push cone
    #: (tier 1), not reachable (tier 2: inside a closed surface or no clearance).
    TIER_PENALTY = (0.0, 8.0, 16.0)

    def _localize_fused(
        self,
        posed: PosedRobot,
        r_int: Array,
        r_ext: Array,
        noise_std: Array,
        p_line: Array,
        d_line: Array,
    ) -> Localization:
        """Step 4 of the module docstring: every body's wrench fitted to both residuals (one
        tree pass), each body's own line of action cast against the robot, the body with the
        smallest ``½ cost² + geometric penalty`` of its entry point wins (branch and bound on
        the sorted costs: a body whose ``½ cost²`` alone exceeds the best score is not cast).
        """
        geo = self.geometry
        b, geom, J, second, scored = _fused_search_kernel(
            posed.body_R,
            posed.body_p,
            self._parent,
            self.ancestors,
            posed.joint_axes,
            posed.G,
            r_ext,
            r_int,
            np.asarray(noise_std, dtype=float),
            self._ok_bodies,
            self.body_ok,
            self._only_body,
            geo.packed,
            self._t,
            self._g,
            self._c,
            self._parity,
            self._geom_prior,
            self._fused_params,
            self._N,
            self._rhs,
            self._cost,
            self._W,
            self._cand,
            self._cand_e,
            self._point,
            self._line,
        )
        if b < 0:
            return self._fail(
                "no body's line of action enters it (no pushing entry point)",
                p_line,
                d_line,
                r_ext[3:].copy(),
                posed.world_R_base @ r_ext[3:],
            )
        w = self._W[b]
        point_F0 = self._point.copy()
        e_best = float(np.sqrt(2.0 * J))
        e_second = float(np.sqrt(2.0 * second)) if np.isfinite(second) else float("inf")
        srt = np.argsort(self._cand_e[:scored])
        return Localization(
            localized=True,
            reason="",
            link=str(self._link_of_geom[geom]),
            body=int(b),
            point_world=posed.to_world(point_F0),
            point_base=point_F0,
            force_world=posed.world_R_base @ w[3:],
            force_base=w[3:].copy(),
            mismatch=e_best,
            second_mismatch=e_second,
            ambiguity=e_best / e_second if np.isfinite(e_second) and e_second > 0 else 0.0,
            scale=1.0,
            n_candidates=int(scored),
            n_bodies=int(scored),
            line_point_base=self._line[:3].copy(),
            line_direction_base=self._line[3:].copy(),
            candidate_bodies=self._cand[:scored][srt].copy(),
            candidate_mismatches=np.sqrt(2.0 * self._cand_e[:scored][srt]),
        )

    def _fail(
        self, reason: str, p_line: Array, d_line: Array, force_base: Array, force_world: Array
    ) -> Localization:
        return Localization(
            localized=False,
            reason=reason,
            link="",
            body=-1,
            point_world=_NAN3.copy(),
            point_base=_NAN3.copy(),
            force_world=np.asarray(force_world, dtype=float).copy(),
            force_base=np.asarray(force_base, dtype=float).copy(),
            mismatch=float("nan"),
            second_mismatch=float("nan"),
            ambiguity=float("nan"),
            scale=float("nan"),
            n_candidates=0,
            n_bodies=0,
            line_point_base=p_line,
            line_direction_base=d_line,
        )

    def localize(
        self,
        state: RobotState,
        r_int: ArrayLike,
        r_ext: ArrayLike,
        noise_std: ArrayLike | None = None,
    ) -> Localization:
        """Localize a single unknown contact (§VI).

        Args:
            state: the robot state of the sample.
            r_int: internal residual (n,) (eq. 11-12), ≈ J_fbᵀ f.
            r_ext: external residual (6,), [moment; force] in F0 about F0's origin (eq. 17).
            noise_std: optional per-channel noise levels of ``[r_int; r_ext]`` (n + 6,), used
                to weight the mismatch and to refine the wrench from both residuals.

        Returns:
            The :class:`Localization` (``localized`` False with a reason when degenerate).
        """
        n = self.robot.n
        ri = _check("r_int", r_int, n)
        re = _check("r_ext", r_ext, 6)
        ns = None if noise_std is None else _check_positive("noise_std", noise_std, n + 6)
        return self.localize_posed(self.pose(state), ri, re, ns)

    # ------------------------------------------------------------------ two contacts
    @property
    def surface_cloud(self) -> Any:
        """Points on every body's surface for the two-contact search (built on first use)."""
        if self._cloud is None:
            from .pair_localization import surface_cloud

            self._cloud = surface_cloud(self)
        return self._cloud

    def localize_pair(
        self,
        state: RobotState | PosedRobot,
        r_int: ArrayLike,
        r_ext: ArrayLike,
        noise_std: ArrayLike | None = None,
    ) -> PairLocalization:
        """Two simultaneous unknown point contacts (beyond the paper; see
        :mod:`contact_residuals.pair_localization` for the method and its limits).

        Args:
            state: state (or a :meth:`pose` result).
            r_int, r_ext, noise_std: as in :meth:`localize` (without ``noise_std`` the
                channels are weighted by the model-error floor alone).
        """
        from .pair_localization import localize_pair

        n = self.robot.n
        ri = _check("r_int", r_int, n)
        re = _check("r_ext", r_ext, 6)
        ns = (
            np.zeros(n + 6) if noise_std is None else _check_positive("noise_std", noise_std, n + 6)
        )
        posed = state if isinstance(state, PosedRobot) else self.pose(state)
        if np.linalg.norm(re[3:]) < self.min_force and np.max(np.abs(ri)) < 0.01 * self.min_force:
            return PairLocalization.failed(
                f"residuals too small for two contacts of at least {self.min_force:g} N"
            )
        return localize_pair(self, posed, ri, re, self.effective_noise(ns, ri, re))

    def effective_noise(self, noise_std: Array, r_int: Array, r_ext: Array) -> Array:
        """Noise levels with the model-error floor added in quadrature: ``model_error`` ×
        max |r_int| for the joints, × |f| for the forces, × |m| for the moments (a residual
        is only as exact as the model and the integration: the calibration window of a
        noise-free log reports a noise far below the error during a push)."""
        out = np.empty(self.robot.n + 6)
        _effective_noise_kernel(
            np.asarray(noise_std, dtype=float),
            np.asarray(r_int, dtype=float),
            np.asarray(r_ext, dtype=float),
            self.model_error,
            out,
        )
        return out


_check = check_vector


def _check_positive(name: str, value: ArrayLike, size: int) -> Array:
    a = _check(name, value, size)
    if np.any(a <= 0):
        raise ContactResidualsError(f"{name} must be positive")
    return a


_LOCALIZERS: dict[int, tuple[RobotModel, ContactLocalizer]] = {}


def contact_localizer(robot: RobotModel) -> ContactLocalizer:
    """A default :class:`ContactLocalizer` for the robot, cached."""
    hit = _LOCALIZERS.get(id(robot))
    if hit is not None and hit[0] is robot:
        return hit[1]
    loc = ContactLocalizer(robot)
    _LOCALIZERS[id(robot)] = (robot, loc)
    return loc


def localize_contact(
    robot: RobotModel,
    state: RobotState,
    r_int: ArrayLike,
    r_ext: ArrayLike,
    noise_std: ArrayLike | None = None,
    **options: Any,
) -> Localization:
    """Localize one unknown contact from one sample of the residuals (§VI, eq. 21-22).

    Args:
        robot: floating-base robot.
        state: the sample's state.
        r_int: internal residual (n,).
        r_ext: external residual (6,), [moment; force] in F0 about F0's origin.
        noise_std: optional noise levels of [r_int; r_ext] (n + 6,).
        **options: :class:`ContactLocalizer` options (a new localizer is built when given).
    """
    loc = ContactLocalizer(robot, **options) if options else contact_localizer(robot)
    return loc.localize(state, r_int, r_ext, noise_std)


def _log_arrays(log: Any) -> dict[str, Any]:
    if isinstance(log, Mapping):
        return dict(log)
    keys = ("time", "q", "base_quaternion", "base_position")
    return {k: getattr(log, k) for k in keys}


def localize_log(
    robot: RobotModel,
    log: Any,
    r_int: ArrayLike | Mapping[str, Any],
    r_ext: ArrayLike | None = None,
    *,
    contact_detected: ArrayLike | None = None,
    detector: ContactDetector | None = None,
    detector_config: DetectorConfig | None = None,
    window: float = 0.15,
    subtract_bias: bool = True,
    use_noise_weights: bool = True,
    localizer: ContactLocalizer | None = None,
    progress: bool | Callable[[int], object] | None = None,
    samples: ArrayLike | None = None,
    residual_noise: ArrayLike | None = None,
    calibration: str = "noise",
    force_window: float | None = None,
) -> dict[str, NDArray[Any]]:
    """Detect and localize a single contact at every sample of a log (DESIGN.md estimate keys).

    With ``residual_noise`` (noise std of the residuals after the detector's smoothing,
    propagated from the sensor noise) the thresholds come from it (no calibration window,
    no bias): a log that starts in contact is flagged from its start (``starts_in_contact``
    and a warning), and later changes are still detected. Without it, the window
    calibration of the first ``calibration_time`` is used; it warns when the window looks
    contaminated. The force at a localized contact is the noise-weighted least squares of
    both residuals at the found point (:func:`~contact_residuals.forces.weighted_point_force`),
    its covariance in ``contact_force_covariance_world``, from residuals averaged over
    ``force_window`` (default: ``window``; the low-noise Kalman residuals need less).

    Detection (:mod:`detection`) runs on ``[r_int, r_ext]`` calibrated on the log's first
    ``calibration_time`` (contact-free). At each flagged sample the residuals are averaged
    over the flagged samples of the last ``window`` seconds (at most back to the onset) and,
    with ``subtract_bias``, the calibration mean (model error) is removed; the detector's
    calibration standard deviations weight the fused per-body fit and the refinement
    (``use_noise_weights``). Averaging 150 samples divides white residual noise by ≈ 12
    (the K = 50 s⁻¹ external residual carries several newtons of per-sample noise from the
    base-velocity noise). On 150 MuJoCo pushes under the standard noise profile (fused
    search of :meth:`ContactLocalizer.localize_posed`): within 2 cm 98.0 % with a 20 ms
    window, 99.3 % with 80 ms and 150 ms (median error 0.9, 0.7, 0.5 mm); the price of a
    long window is a lag of ``window/2`` on moving contacts and a line that settles only
    ``window`` after the onset.

    Args:
        robot: the robot.
        log: a :class:`~contact_residuals.io.RobotLog` or a mapping with ``time``, ``q``,
            ``base_quaternion`` and optionally ``base_position``.
        r_int: (T, n) internal residual, or an estimate mapping with ``r_int``,
            ``r_ext_moment`` and ``r_ext_force`` (then ``r_ext`` is omitted).
        r_ext: (T, 6) [moment; force] in F0.
        contact_detected: precomputed flags (T,); default: detect.
        detector, detector_config: a calibrated detector, or the config to calibrate one.
        window: averaging window, s (0: per-sample residuals).
        subtract_bias: remove the detector's calibration bias before localizing.
        use_noise_weights: weight by the calibration noise levels.
        localizer: a configured :class:`ContactLocalizer` (default: cached one).
        progress: True for a progress bar on stderr, or a callable given the number of
            localized samples every 1000.
        samples: localize only at these sample indices (default: every flagged sample);
            detection still covers every sample.

    Returns:
        ``contact_detected`` (T,) bool, ``contact_link`` (T,) str, ``contact_point_world``,
        ``contact_force_world`` (T, 3) (NaN when none), plus ``contact_body`` (T,) int
        (−1 when none) and ``contact_ambiguity`` (T,).
    """
    a = _log_arrays(log)
    time = np.asarray(a["time"], dtype=float)
    T = time.shape[0]
    n = robot.n
    if isinstance(r_int, Mapping):
        est = r_int
        try:
            ri = np.asarray(est["r_int"], dtype=float)
            re = np.hstack([est["r_ext_moment"], est["r_ext_force"]]).astype(float)
        except KeyError as exc:
            raise ContactResidualsError(f"estimate is missing key {exc.args[0]!r}") from None
    else:
        if r_ext is None:
            raise ContactResidualsError("r_ext is required with an r_int array")
        ri = np.asarray(r_int, dtype=float)
        re = np.asarray(r_ext, dtype=float)
    bar = None
    report: Callable[[int], object] | None = None
    if progress is True:
        import sys

        from tqdm import tqdm

        bar = tqdm(desc="localization", unit="sample", file=sys.stderr, leave=False)
        report = bar.update
    elif callable(progress):
        report = progress
    if ri.shape != (T, n) or re.shape != (T, 6):
        raise ContactResidualsError(f"r_int and r_ext must be ({T}, {n}) and ({T}, 6)")
    X = np.hstack([ri, re])
    if detector is None and (contact_detected is None or subtract_bias or use_noise_weights):
        detector = _detector(X, time, detector_config, residual_noise, calibration)
    if contact_detected is None:
        assert detector is not None
        flags = detector.run(X)
    else:
        flags = np.asarray(contact_detected, bool)
    if flags.shape != (T,):
        raise ContactResidualsError(f"contact_detected must have shape ({T},)")
    loc = localizer or contact_localizer(robot)
    bias = detector.bias if (subtract_bias and detector is not None) else np.zeros(n + 6)
    noise = None
    if use_noise_weights and detector is not None:
        dt = float(np.median(np.diff(time))) if T > 1 else 1e-3
        m_avg = max(1, int(round(window / dt)))
        # the detector's σ is of its own moving average; scale to this window's average
        s = detector.sigma * np.sqrt(detector.config.smoothing / m_avg)
        noise = np.maximum(s, 1e-6 * np.maximum(np.abs(detector.on), 1e-3))
    link = np.full(T, "", dtype=object)
    body = np.full(T, -1, dtype=np.int64)
    point = np.full((T, 3), np.nan)
    force = np.full((T, 3), np.nan)
    amb = np.full(T, np.nan)
    force_cov = np.full((T, 3, 3), np.nan)
    q = np.asarray(a["q"], dtype=float)
    quat = np.asarray(a["base_quaternion"], dtype=float)
    pos = a.get("base_position")
    pos = None if pos is None else np.asarray(pos, dtype=float)
    c = np.cumsum(np.vstack([np.zeros((1, n + 6)), X]), axis=0)
    todo = np.ones(T, dtype=bool)
    if samples is not None:
        todo[:] = False
        todo[np.asarray(samples, dtype=np.int64)] = True
    onset = -1
    done = 0
    for k in range(T):
        if not flags[k]:
            onset = -1
            continue
        if onset < 0:
            onset = k
        if not todo[k]:
            continue
        k0 = min(k, max(onset, int(np.searchsorted(time, time[k] - window, side="right"))))
        xm = (c[k + 1] - c[k0]) / (k + 1 - k0) - bias
        posed = loc.pose_arrays(q[k], quat[k], None if pos is None else pos[k])
        res = loc.localize_posed(posed, xm[:n], xm[n:], noise)
        force[k] = res.force_world
        if res.localized and noise is not None:
            xf = xm
            if force_window is not None:
                t_f = time[k] - force_window
                k0f = min(k, max(onset, int(np.searchsorted(time, t_f, side="right"))))
                xf = (c[k + 1] - c[k0f]) / (k + 1 - k0f) - bias
            sig = loc.effective_noise(noise, xf[:n], xf[n:])
            f_F0, cov_F0 = weighted_point_force(
                posed.joint_axes, posed.G, loc.ancestors[res.body], res.point_base,
                xf[:n], xf[n:], sig,
            )  # fmt: skip
            force[k] = posed.world_R_base @ f_F0
            force_cov[k] = posed.world_R_base @ cov_F0 @ posed.world_R_base.T
        if res.localized:
            link[k] = res.link
            body[k] = res.body
            point[k] = res.point_world
            amb[k] = res.ambiguity
        done += 1
        if report is not None and done % 1000 == 0:
            report(1000)
    if bar is not None:
        bar.close()
    start = starts_in_contact(flags, detector.config if detector is not None else None)
    if start:
        warnings.warn(
            "the log starts in contact: residuals are above the noise thresholds from its "
            "first samples (flagged from the start)",
            stacklevel=2,
        )
    return {
        "contact_detected": flags,
        "contact_link": link.astype(str),
        "contact_point_world": point,
        "contact_force_world": force,
        "contact_body": body,
        "contact_ambiguity": amb,
        "contact_force_covariance_world": force_cov,
        "starts_in_contact": np.array(bool(start)),
    }


def _detector(
    X: Array,
    time: Array,
    config: DetectorConfig | None,
    residual_noise: ArrayLike | None,
    calibration: str,
) -> ContactDetector:
    """Noise-based detector when the residual noise is known (``calibration="noise"``), else
    the window calibration; a window whose mean is above the noise thresholds (a contact in
    it) is refused with a warning and the noise thresholds are used."""
    if calibration not in ("noise", "window"):
        raise ContactResidualsError(f"calibration must be 'noise' or 'window', got {calibration!r}")
    if residual_noise is None:
        return ContactDetector.calibrate(X, time, config)
    det_noise = ContactDetector.from_noise(residual_noise, config)
    if calibration == "noise":
        return det_noise
    det = ContactDetector.calibrate(X, time, config)
    bad = np.abs(det.bias) > det_noise.on
    if np.any(bad):
        warnings.warn(
            f"the calibration window is not contact-free ({int(bad.sum())} residual channels "
            "above the noise thresholds): using the noise thresholds",
            stacklevel=3,
        )
        return det_noise
    return det


@dataclass(frozen=True)
class SampledContact:
    """A random reachable contact on the collision surface (tests and benchmarks).

    Attributes:
        link: URDF link of the geometry; body: its moving body.
        point_link: the point in the link frame (3,); point_base: in F0 (3,).
        normal_base: outward unit normal in F0 (3,).
        force_base: pushing force in F0 (3,).
    """

    link: str
    body: int
    point_link: Array
    point_base: Array
    normal_base: Array
    force_base: Array


def sample_surface_contacts(
    localizer: ContactLocalizer,
    posed: PosedRobot,
    rng: np.random.Generator,
    count: int,
    *,
    force_range: tuple[float, float] = (10.0, 50.0),
    cone_deg: float = 30.0,
    probe: float = 0.05,
    bodies: Sequence[int] | None = None,
    max_tries: int = 200,
) -> list[SampledContact]:
    """Random contacts: a uniformly drawn link (among ``bodies``' links), a point uniform on
    its collision surface, a force of random magnitude within ``cone_deg`` of the inward
    normal.

    A point is kept only when a pusher can reach it along the force's line of action: it
    lies inside no closed collision surface (links' meshes interpenetrate at the joints: on
    Talos about 30 % of the points of a link's surface are inside a neighbour, e.g. the
    shoulder inside the torso), and the segment of length ``probe`` upstream of the point
    (where the pushing object is) crosses no robot geometry. A rejected draw is redrawn on
    the same link, so links stay uniformly drawn.
    """
    geo = localizer.geometry
    allowed = localizer.body_ok.copy()
    if bodies is not None:
        allowed[:] = False
        allowed[np.asarray(bodies, dtype=np.int64)] = True
    links = sorted({lk for g, lk in enumerate(geo.links) if allowed[geo.geom_body[g]]})
    if not links:
        raise ContactResidualsError("no link with collision geometry to sample from")
    robot = localizer.robot
    out: list[SampledContact] = []
    cos_max = np.cos(np.radians(cone_deg))
    parity = np.zeros(geo.n_geometries, dtype=np.uint8)
    while len(out) < count:
        link = links[int(rng.integers(len(links)))]
        gs = geo.link_geometries(link)
        for _ in range(max_tries):
            tri_ranges = [np.arange(geo.tri_start[g], geo.tri_start[g + 1]) for g in gs]
            idx = np.concatenate(tri_ranges)
            gi = np.concatenate([np.full(r.size, g) for r, g in zip(tri_ranges, gs, strict=True)])
            a = geo.area[idx]
            j = int(rng.choice(idx.size, p=a / a.sum()))
            k, g = int(idx[j]), int(gi[j])
            u, v = rng.random(2)
            if u + v > 1:
                u, v = 1 - u, 1 - v
            b = int(geo.geom_body[g])
            pb = geo.v0[k] + u * geo.e1[k] + v * geo.e2[k]
            p = posed.body_R[b] @ pb + posed.body_p[b]
            nrm = posed.body_R[b] @ geo.normal[k]
            # direction within the cone about the inward normal, uniform in solid angle
            cz = 1 - rng.random() * (1 - cos_max)
            phi = rng.random() * 2 * np.pi
            t1 = np.cross(nrm, [1.0, 0, 0] if abs(nrm[0]) < 0.9 else [0, 1.0, 0])
            t1 /= np.linalg.norm(t1)
            t2 = np.cross(nrm, t1)
            sz = np.sqrt(max(0.0, 1 - cz * cz))
            d = -cz * nrm + sz * (np.cos(phi) * t1 + np.sin(phi) * t2)
            hits = localizer.cast_line(posed, p, d)
            block = (hits.t > -probe) & (hits.t < -1e-7)
            if block.any() or _buried(hits.t.size, hits.t, hits.geometry, 0.0, parity):
                continue
            fr = robot.frame(link)
            point_link = fr.body_R_frame.T @ (pb - fr.body_p_frame)
            mag = rng.uniform(*force_range)
            out.append(SampledContact(link, b, point_link, p, nrm, mag * d))
            break
    return out


def report_section(ctx: Any) -> dict[str, Any]:
    """Fig. 9 of the demo report (see :mod:`contact_residuals.report_localization`)."""
    from .report_localization import localization_section

    return localization_section(ctx)
