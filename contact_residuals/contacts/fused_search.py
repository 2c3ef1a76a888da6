"""The fused per-body search of single-contact localization under noise (§VI, see
:mod:`~contact_residuals.contacts.localization` step 4): every body's wrench fitted to both
residuals in one tree pass, each body's own line cast and scored, branch and bound on the
sorted costs; the model-error floor of the noise levels.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

from contact_residuals.contacts.raycast import (
    cast_kernel,
    choose_entry_kernel,
    line_into_body,
    line_near_box,
    line_of_action_kernel,
)
from contact_residuals.dynamics import kernels as K

Array = NDArray[np.float64]


__all__ = [
    "select_score_kernel",
    "surface_fit_kernel",
    "fused_all_kernel",
    "effective_noise_kernel",
    "fused_search_kernel",
]


@njit(cache=True)
def select_score_kernel(  # type: ignore[no-untyped-def]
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
def fused_all_kernel(  # type: ignore[no-untyped-def]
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
def effective_noise_kernel(noise_std, r_int, r_ext, rho, out):  # type: ignore[no-untyped-def]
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
def surface_fit_kernel(  # type: ignore[no-untyped-def]
    b, R0, p0, N, w, line_p, line_d, geom, cos_cone, radius, out
):
    """The best point force on body ``b``'s surface near a line of action that misses it
    (noise moves a grazing push's line off a small link by millimetres).

    Candidates: on every triangle edge of ``b`` within ``radius`` of the line (``line_p`` +
    t ``line_d``, F0, unit direction), the edge's point closest to it; where a line misses a
    body, that is where the body comes closest. At each, with the triangle's outward normal,
    the force ``f_p = argmin (w − X_p f)ᵀ N (w − X_p f)``, ``X_p = [p×; 1]`` (6×3; ``w`` (6,)
    the body's fitted wrench in F0 as [moment; force], ``N`` (6, 6) its normal equations),
    which is the increase of the fit's squared cost over the free wrench; points where
    ``f_p`` leaves the friction cone about the inward normal are skipped.

    Returns the least increase (inf when no candidate pushes); ``out`` (6,) its point and
    force in F0. ``geom`` is :attr:`RobotGeometry.packed`.
    """
    geom_body, amin, amax, geom_cluster, cluster_start, cmin, cmax, v0, e1, e2, normal = geom
    best = np.inf
    M = np.empty((3, 3))
    X = np.zeros((6, 3))
    NX = np.empty((6, 3))
    h = np.empty(3)
    f = np.empty(3)
    Nw = np.empty(6)
    o = np.empty(3)
    d = np.empty(3)
    lo = np.empty(3)
    hi = np.empty(3)
    q = np.empty(3)
    ev = np.empty(3)
    cp = np.empty(3)
    pw = np.empty(3)
    nrm = np.empty(3)
    wNw = 0.0
    for a in range(6):
        acc = 0.0
        for c in range(6):
            acc += N[a, c] * w[c]
        Nw[a] = acc
        wNw += w[a] * acc
    line_into_body(R0, p0, b, line_p, line_d, o, d)
    for g in range(geom_body.shape[0]):
        if geom_body[g] != b or not line_near_box(o, d, amin[g], amax[g], radius, lo, hi):
            continue
        for cl in range(geom_cluster[g], geom_cluster[g + 1]):
            if not line_near_box(o, d, cmin[cl], cmax[cl], radius, lo, hi):
                continue
            for k in range(cluster_start[cl], cluster_start[cl + 1]):
                for edge in range(3):
                    # the edge: start q, vector e
                    for a in range(3):
                        if edge == 0:
                            q[a] = v0[k, a]
                            ev[a] = e1[k, a]
                        elif edge == 1:
                            q[a] = v0[k, a] + e1[k, a]
                            ev[a] = e2[k, a] - e1[k, a]
                        else:
                            q[a] = v0[k, a] + e2[k, a]
                            ev[a] = -e2[k, a]
                    # its point closest to the line: u minimizing |P (q − o + u e)|, P ⊥ d
                    w0d = 0.0
                    ed = 0.0
                    for a in range(3):
                        w0d += (q[a] - o[a]) * d[a]
                        ed += ev[a] * d[a]
                    ee = 0.0
                    we = 0.0
                    for a in range(3):
                        pe = ev[a] - ed * d[a]
                        ee += pe * pe
                        we += (q[a] - o[a] - w0d * d[a]) * pe
                    u = 0.0 if ee < 1e-18 else min(1.0, max(0.0, -we / ee))
                    dist2 = 0.0
                    for a in range(3):
                        pa = q[a] - o[a] - w0d * d[a] + u * (ev[a] - ed * d[a])
                        dist2 += pa * pa
                    if dist2 > radius * radius:
                        continue
                    for a in range(3):
                        # 1 % towards the centroid: inside the triangle, so that the line
                        # cast through it hits it (a line through an edge may miss both)
                        cen = v0[k, a] + (e1[k, a] + e2[k, a]) / 3.0
                        cp[a] = q[a] + u * ev[a]
                        cp[a] += 0.01 * (cen - cp[a])
                    for a in range(3):  # to F0, without temporaries
                        pw[a] = p0[b, a]
                        nrm[a] = 0.0
                        for c in range(3):
                            pw[a] += R0[b, a, c] * cp[c]
                            nrm[a] += R0[b, a, c] * normal[k, c]
                    _point_force_fit(pw, N, Nw, X, NX, M, h, f)
                    fn = np.sqrt(f[0] ** 2 + f[1] ** 2 + f[2] ** 2)
                    if not fn > 0.0:
                        continue
                    if nrm[0] * f[0] + nrm[1] * f[1] + nrm[2] * f[2] > -cos_cone * fn:
                        continue
                    extra = wNw - (h[0] * f[0] + h[1] * f[1] + h[2] * f[2])
                    if extra < best:
                        best = extra
                        for a in range(3):
                            out[a] = pw[a]
                            out[3 + a] = f[a]
    return best


@njit(cache=True, inline="always")
def _point_force_fit(p, N, Nw, X, NX, M, h, f):  # type: ignore[no-untyped-def]
    """``f`` = the point force at ``p`` (F0) closest to the wrench in the metric ``N``:
    ``(X_pᵀ N X_p) f = X_pᵀ N w`` with ``Nw`` = N w; ``h`` gets ``X_pᵀ N w``."""
    X[0, 0], X[0, 1], X[0, 2] = 0.0, -p[2], p[1]
    X[1, 0], X[1, 1], X[1, 2] = p[2], 0.0, -p[0]
    X[2, 0], X[2, 1], X[2, 2] = -p[1], p[0], 0.0
    X[3, 0], X[4, 1], X[5, 2] = 1.0, 1.0, 1.0
    for a in range(6):
        for c in range(3):
            acc = 0.0
            for e in range(6):
                acc += N[a, e] * X[e, c]
            NX[a, c] = acc
    for a in range(3):
        acc = 0.0
        for e in range(6):
            acc += X[e, a] * Nw[e]
        h[a] = acc
        for c in range(3):
            acc = 0.0
            for e in range(6):
                acc += X[e, a] * NX[e, c]
            M[a, c] = acc
    K.cholesky_solve(M, h, f, 0.0)


@njit(cache=True)
def fused_search_kernel(  # type: ignore[no-untyped-def]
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
    """Step 4 of the module docstring in one call: :func:`fused_all_kernel`, then bodies in
    order of ``½ cost²``, each one's line of action cast (first against the body alone, then
    against everything for reachability), scored ``½ cost² + penalty(entry)``; stops when
    ``½ cost²`` of the next body exceeds the best score (branch and bound). A body whose
    fitted line misses it is scored at its best point near that line
    (:func:`surface_fit_kernel`, within ``params[10]`` m of it; the line through that
    point along its force is cast), and ``W[b]`` becomes that point force's wrench.

    ``params`` = (min_force, cos_cone, cos_push, clearance, mode, log density ref, tier-1
    penalty, tier-2 penalty, refine, model error, surface radius); ``noise_std`` before the
    model-error floor. Returns ``(best body or -1, geometry, best score, second score or
    lower bound, number of bodies scored)``; ``out_point`` (3,) the point,
    ``out_line`` (6,) line point and direction, ``W[best]`` the wrench, ``out_bodies`` /
    ``out_scores`` the scored bodies in the order tried.
    """
    geom_body = geom[0]
    n = anc.shape[1]
    sigma = np.empty(n + 6)
    effective_noise_kernel(noise_std, r_int, r_ext, params[9], sigma)
    we = np.empty(6)
    wi = np.empty(n)
    for a in range(6):
        we[a] = 1.0 / sigma[n + a]
    for j in range(n):
        wi[j] = 1.0 / sigma[j]
    fused_all_kernel(parent, anc, S0, G, r_ext, r_int, we, wi, N, rhs, cost, W)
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
    pl, dl, fl = line_of_action_kernel(r_ext)
    pf = np.empty(6)
    for k in range(m):
        b = ok_bodies[order[k]]
        J0 = 0.5 * cost[b] * cost[b]
        if best >= 0 and J0 >= best_J:
            if J0 < second:
                second = J0  # a lower bound for the bodies not cast
            break
        J_fit = J0
        if refine:
            p, d, fn = line_of_action_kernel(W[b])
            if not fn >= min_force:
                continue
        else:
            p, d = pl, dl
        only[b] = True
        cnt = cast_kernel(R0, p0, p, d, only, geom, hit_t, hit_g, hit_cos)
        only[b] = False
        cnt = min(cnt, hit_t.shape[0])
        enters = False
        for h in range(cnt):
            if hit_cos[h] <= -cos_cone:
                enters = True
                break
        if not enters:
            # the line misses the body: its best point force on the surface instead
            if not params[10] > 0.0:
                continue
            extra = surface_fit_kernel(b, R0, p0, N[b], W[b], p, d, geom, cos_cone, params[10], pf)
            J_fit = J0 + 0.5 * extra
            if not extra < np.inf or (best >= 0 and J_fit >= best_J):
                continue
            fn = np.sqrt(pf[3] ** 2 + pf[4] ** 2 + pf[5] ** 2)
            if not fn >= min_force:
                continue
            p = pf[:3].copy()
            d = pf[3:] / fn
        cnt = cast_kernel(R0, p0, p, d, body_ok, geom, hit_t, hit_g, hit_cos)
        cnt = min(cnt, hit_t.shape[0])
        h, tier, score = choose_entry_kernel(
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
        if J_fit > J0:  # the surface point's force is the body's wrench from here on
            fx, fy, fz = pf[3], pf[4], pf[5]
            W[b, 0] = pf[1] * fz - pf[2] * fy
            W[b, 1] = pf[2] * fx - pf[0] * fz
            W[b, 2] = pf[0] * fy - pf[1] * fx
            W[b, 3], W[b, 4], W[b, 5] = fx, fy, fz
        J = J_fit + (0.0 if tier == 0 else params[6] if tier == 1 else params[7])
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
