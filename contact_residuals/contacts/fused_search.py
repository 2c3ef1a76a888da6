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
    line_of_action_kernel,
)
from contact_residuals.dynamics import kernels as K

Array = NDArray[np.float64]


__all__ = [
    "select_score_kernel",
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
    for k in range(m):
        b = ok_bodies[order[k]]
        J0 = 0.5 * cost[b] * cost[b]
        if best >= 0 and J0 >= best_J:
            if J0 < second:
                second = J0  # a lower bound for the bodies not cast
            break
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
            continue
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
