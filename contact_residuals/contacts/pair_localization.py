"""Two simultaneous unknown contacts (beyond the paper's §VI).

Two point forces f1, f2 at points p1, p2 on bodies b1, b2 give (eq. 18, 20, in F0)

    r_ext = P(p1) f1 + P(p2) f2,      r_int = A_b1 P(p1) f1 + A_b2 P(p2) f2,

with ``P(p) = [p×; 1]`` (a force at p as a wrench about F0's origin) and
``A_b = mask_b ⊙ J_0ᵀ − Fᵀ I0c⁻¹`` (eq. 9, 12). For fixed points the forces are linear: six
unknowns, n + 6 equations, a weighted least-squares residual ``r6(p1, p2)``. The search:

1. every pair of bodies gets the lower bound ``LB(b1, b2)``: the residual of two free wrenches
   (12 unknowns), which any pair of point forces on these bodies can only exceed;
2. body pairs are taken in increasing ``LB``; for each, points are drawn from a cloud on each
   body's surface (uniform by area, about 1.5 cm apart, points inside another mesh of the same
   body dropped): a coarse subset (about 5 cm apart) screened with one point fixed and the
   other contact a free wrench (9 unknowns, again a lower bound); the best coarse points are
   paired with every coarse point of the other body; the best pairs are refined on the
   dense cloud around them, then polished by casting each contact's line of action (its
   wrench refitted with the other point fixed) against its body;
3. the score is ``½ r6² + penalties`` (a force outside the push cone about the point's inward
   normal, a force below ``min_force``: the contact model's priors, as for one contact);
   branch and bound: a body pair whose ``½ LB²`` exceeds the best score is not searched.

Identifiability: the residuals carry, besides r_ext (6), the moments about the joints on one
contact's chain and not the other's (chain torques, ``r_int + Fᵀ I0c⁻¹ r_ext``); two point
forces have 10 unknowns (two surface points, two forces), so pairs whose exclusive joints
number fewer than 4 (e.g. torso and upper arm, the two gripper bodies, pelvis and hip) leave a
family of solutions that only the priors separate.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

from contact_residuals.contacts.localization import SingleContactLocalizer
from contact_residuals.contacts.raycast import (
    PosedRobot,
    cast_kernel,
    choose_entry_kernel,
    is_buried,
    line_of_action_kernel,
)
from contact_residuals.contacts.results import PairLocalization
from contact_residuals.dynamics import kernels as K

__all__ = ["SurfaceCloud", "surface_cloud", "localize_pair"]

Array = NDArray[np.float64]


class SurfaceCloud:
    """Points on each body's collision surface, in the body frame, with outward normals.

    Attributes:
        points, normals: (P, 3) body frame.
        geometry: the collision geometry each point lies on (P,).
        start: body b owns ``start[b]:start[b+1]`` (nb+1,); the first ``coarse[b]`` of them
            are the coarse subset.
    """

    def __init__(
        self,
        points: Array,
        normals: Array,
        geometry: NDArray[np.int64],
        start: NDArray[np.int64],
        coarse: NDArray[np.int64],
    ) -> None:
        self.points = points
        self.normals = normals
        self.geometry = geometry
        self.start = start
        self.coarse = coarse


DENSE_SPACING = 0.015  # m
COARSE_SPACING = 0.05  # m


def surface_cloud(localizer: SingleContactLocalizer, seed: int = 0) -> SurfaceCloud:
    """Sample the cloud of every body with geometry (see the module docstring)."""
    geo = localizer.geometry
    nb = localizer.robot.n + 1
    rng = np.random.default_rng(seed)
    R0 = np.tile(np.eye(3), (nb, 1, 1))
    p0 = np.zeros((nb, 3))
    ht = np.zeros(4096)
    hg = np.zeros(4096, dtype=np.int64)
    hc = np.zeros(4096)
    parity = np.zeros(geo.n_geometries, dtype=np.uint8)
    pts: list[Array] = []
    nrm: list[Array] = []
    gid: list[NDArray[np.int64]] = []
    tri_geom = np.repeat(np.arange(geo.n_geometries), np.diff(geo.tri_start))
    start = [0]
    coarse = np.zeros(nb, dtype=np.int64)
    for b in range(nb):
        tri = np.flatnonzero(geo.geom_body[tri_geom] == b)
        if tri.size == 0:
            start.append(start[-1])
            continue
        area = geo.area[tri]
        total = float(area.sum())
        m = int(np.clip(total / DENSE_SPACING**2, 50, 3000))
        k = tri[rng.choice(tri.size, size=3 * m, p=area / total)]
        u, v = rng.random((2, k.size))
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        P = geo.v0[k] + u[:, None] * geo.e1[k] + v[:, None] * geo.e2[k]
        Nn = geo.normal[k]
        only = np.zeros(nb, dtype=bool)
        only[b] = True
        keep = []
        for i in range(P.shape[0]):
            cnt = cast_kernel(R0, p0, P[i], -Nn[i], only, geo.packed, ht, hg, hc)
            if not is_buried(min(cnt, ht.size), ht, hg, 0.0, parity):
                keep.append(i)
            if len(keep) == m:
                break
        sel = np.array(keep, dtype=np.int64)
        pts.append(P[sel])
        nrm.append(Nn[sel])
        gid.append(tri_geom[k[sel]])
        start.append(start[-1] + sel.size)
        coarse[b] = int(np.clip(total / COARSE_SPACING**2, 20, 200))
        coarse[b] = min(coarse[b], sel.size)
    return SurfaceCloud(
        np.ascontiguousarray(np.concatenate(pts)),
        np.ascontiguousarray(np.concatenate(nrm)),
        np.concatenate(gid).astype(np.int64),
        np.array(start, dtype=np.int64),
        coarse,
    )


# ---------------------------------------------------------------------------- kernels
@njit(cache=True)
def _weighted_systems(anc, S0, G, wi, WA):  # type: ignore[no-untyped-def]
    """``WA[b] = W_i A_b`` (nb, n, 6), ``A_b = mask_b ⊙ J_0ᵀ − Fᵀ I0c⁻¹`` (eq. 9, 12)."""
    nb, n = anc.shape
    for b in range(nb):
        for j in range(n):
            for a in range(6):
                WA[b, j, a] = wi[j] * (anc[b, j] * S0[a, j] - G[j, a])


@njit(cache=True)
def _lstsq_residual(M, y, x):  # type: ignore[no-untyped-def]
    """x = argmin ‖y − M x‖ (normal equations); returns the residual norm."""
    rows, m = M.shape
    N = np.zeros((m, m))
    rhs = np.zeros(m)
    for r in range(rows):
        for a in range(m):
            Ma = M[r, a]
            if Ma == 0.0:
                continue
            rhs[a] += Ma * y[r]
            for c in range(a, m):
                N[a, c] += Ma * M[r, c]
    for a in range(m):
        for c in range(a):
            N[a, c] = N[c, a]
    tr = 0.0
    for a in range(m):
        tr += N[a, a]
    K.cholesky_solve(N, rhs, x, 1e-12 * tr / m + 1e-300)  # ridge: rank-deficient pairs
    e = 0.0
    for r in range(rows):
        acc = y[r]
        for a in range(m):
            acc -= M[r, a] * x[a]
        e += acc * acc
    return np.sqrt(e)


@njit(cache=True)
def _force_columns(p, we, WA_b, M, col):  # type: ignore[no-untyped-def]
    """Columns ``col:col+3`` of M: a 3-D force at p (F0) through ``[W_e P(p); W_i A_b P(p)]``,
    ``P(p) = [p×; I]`` (column c is ``[p × e_c; e_c]``)."""
    n = WA_b.shape[0]
    for c in range(3):
        for a in range(6):
            M[a, col + c] = 0.0
    # p × e_x = (0, p_z, −p_y), p × e_y = (−p_z, 0, p_x), p × e_z = (p_y, −p_x, 0)
    M[1, col] = we[1] * p[2]
    M[2, col] = -we[2] * p[1]
    M[0, col + 1] = -we[0] * p[2]
    M[2, col + 1] = we[2] * p[0]
    M[0, col + 2] = we[0] * p[1]
    M[1, col + 2] = -we[1] * p[0]
    for c in range(3):
        M[3 + c, col + c] = we[3 + c]
    for j in range(n):
        A0, A1, A2 = WA_b[j, 0], WA_b[j, 1], WA_b[j, 2]
        M[6 + j, col] = A1 * p[2] - A2 * p[1] + WA_b[j, 3]
        M[6 + j, col + 1] = -A0 * p[2] + A2 * p[0] + WA_b[j, 4]
        M[6 + j, col + 2] = A0 * p[1] - A1 * p[0] + WA_b[j, 5]


@njit(cache=True)
def _wrench_columns(we, WA_b, M, col):  # type: ignore[no-untyped-def]
    """Columns ``col:col+6`` of M: a free wrench on the body of ``WA_b``."""
    n = WA_b.shape[0]
    for a in range(6):
        for c in range(6):
            M[a, col + c] = we[a] if a == c else 0.0
        for j in range(n):
            M[6 + j, col + a] = WA_b[j, a]


@njit(cache=True)
def _lower_bounds(ok, WA, we, y, out):  # type: ignore[no-untyped-def]
    """``out[k]`` = residual of two free wrenches on bodies ``ok[i] < ok[j]`` (pairs in
    row-major order of i < j)."""
    m = ok.shape[0]
    n = WA.shape[1]
    M = np.zeros((6 + n, 12))
    x = np.zeros(12)
    k = 0
    for i in range(m):
        _wrench_columns(we, WA[ok[i]], M, 0)
        for j in range(i + 1, m):
            _wrench_columns(we, WA[ok[j]], M, 6)
            out[k] = _lstsq_residual(M, y, x)
            k += 1


@njit(cache=True)
def _push_penalty(f, normal, cos_push, min_force, penalty):  # type: ignore[no-untyped-def]
    fn = np.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
    if fn < min_force:
        return 2.0 * penalty
    c = (f[0] * normal[0] + f[1] * normal[1] + f[2] * normal[2]) / fn
    return 0.0 if c <= -cos_push else penalty


@njit(cache=True)
def _score(p1, n1, p2, n2, we, WA1, WA2, y, M6, f, prm):  # type: ignore[no-untyped-def]
    """``½ r6² + penalties`` of two point forces at p1, p2 (F0); forces into f (6,)."""
    _force_columns(p1, we, WA1, M6, 0)
    _force_columns(p2, we, WA2, M6, 3)
    r = _lstsq_residual(M6, y, f)
    return (
        0.5 * r * r
        + _push_penalty(f[:3], n1, prm[0], prm[1], prm[2])
        + _push_penalty(f[3:], n2, prm[0], prm[1], prm[2])
    )


@njit(cache=True)
def _pose_points(R, p, pts, nrm, P, Nn):  # type: ignore[no-untyped-def]
    for i in range(pts.shape[0]):
        for a in range(3):
            P[i, a] = R[a, 0] * pts[i, 0] + R[a, 1] * pts[i, 1] + R[a, 2] * pts[i, 2] + p[a]
            Nn[i, a] = R[a, 0] * nrm[i, 0] + R[a, 1] * nrm[i, 1] + R[a, 2] * nrm[i, 2]


@njit(cache=True)
def _pair_search(P1, N1, c1, P2, N2, c2, we, WA1, WA2, y, prm, K, keep, radius):  # type: ignore[no-untyped-def]
    """The discrete part of step 2 on one body pair (points posed in F0): coarse screening,
    pairing, dense refinement. ``c1``, ``c2``: coarse subset sizes. Returns the scores and
    cloud indices of the best few point pairs (score inf, index −1 where none)."""
    n = WA1.shape[0]
    rows = 6 + n
    M9 = np.zeros((rows, 9))
    M6 = np.zeros((rows, 6))
    x9 = np.zeros(9)
    f = np.zeros(6)
    # coarse screening, one point fixed, the other contact a free wrench
    s1 = np.empty(c1)
    _wrench_columns(we, WA2, M9, 3)
    for i in range(c1):
        _force_columns(P1[i], we, WA1, M9, 0)
        s1[i] = _lstsq_residual(M9, y, x9)
    s2 = np.empty(c2)
    _wrench_columns(we, WA1, M9, 3)
    for i in range(c2):
        _force_columns(P2[i], we, WA2, M9, 0)
        s2[i] = _lstsq_residual(M9, y, x9)
    top1 = np.argsort(s1)[: min(K, c1)]
    top2 = np.argsort(s2)[: min(K, c2)]
    # pairs: best coarse points of one body with every coarse point of the other
    L = keep
    bestJ = np.full(L, np.inf)
    best1 = np.full(L, -1)
    best2 = np.full(L, -1)
    for side in range(2):
        tops = top1 if side == 0 else top2
        for t in tops:
            for o in range(c2 if side == 0 else c1):
                i1 = t if side == 0 else o
                i2 = o if side == 0 else t
                J = _score(P1[i1], N1[i1], P2[i2], N2[i2], we, WA1, WA2, y, M6, f, prm)
                if J < bestJ[L - 1]:
                    dup = False
                    for q in range(L):
                        if best1[q] == i1 and best2[q] == i2:
                            dup = True
                    if dup:
                        continue
                    q = L - 1
                    while q > 0 and bestJ[q - 1] > J:
                        bestJ[q] = bestJ[q - 1]
                        best1[q] = best1[q - 1]
                        best2[q] = best2[q - 1]
                        q -= 1
                    bestJ[q] = J
                    best1[q] = i1
                    best2[q] = i2
    # refine on the dense clouds: coordinate search within a shrinking radius
    for q in range(L):
        if best1[q] < 0:
            continue
        i1, i2, J = best1[q], best2[q], bestJ[q]
        rad = radius
        for _ in range(3):
            for side in range(2):
                Pm = P1 if side == 0 else P2
                centre = Pm[i1 if side == 0 else i2]
                for k in range(Pm.shape[0]):
                    d0 = Pm[k, 0] - centre[0]
                    d1 = Pm[k, 1] - centre[1]
                    d2 = Pm[k, 2] - centre[2]
                    if d0 * d0 + d1 * d1 + d2 * d2 > rad * rad:
                        continue
                    a1 = k if side == 0 else i1
                    a2 = i2 if side == 0 else k
                    Jk = _score(P1[a1], N1[a1], P2[a2], N2[a2], we, WA1, WA2, y, M6, f, prm)
                    if Jk < J:
                        J, i1, i2 = Jk, a1, a2
            rad *= 0.6
        best1[q], best2[q], bestJ[q] = i1, i2, J
    return bestJ, best1, best2


@njit(cache=True)
def _refit_line(p_other, WA_other, WA_c, we, y, M9, x9):  # type: ignore[no-untyped-def]
    """Line of action of one contact's wrench refitted with the other contact a point force
    at ``p_other``: ``(point, direction, |f|)`` in F0."""
    _force_columns(p_other, we, WA_other, M9, 0)
    _wrench_columns(we, WA_c, M9, 3)
    _lstsq_residual(M9, y, x9)
    w = np.empty(6)
    for a in range(6):
        w[a] = x9[3 + a]
    return line_of_action_kernel(w)


@njit(cache=True)
def _nearest_to_line(P, p, d):  # type: ignore[no-untyped-def]
    """Index of the point of P (m, 3) closest to the line p + t d (|d| = 1)."""
    best = -1
    bd = np.inf
    for i in range(P.shape[0]):
        x0, x1, x2 = P[i, 0] - p[0], P[i, 1] - p[1], P[i, 2] - p[2]
        t = x0 * d[0] + x1 * d[1] + x2 * d[2]
        e = x0 * x0 + x1 * x1 + x2 * x2 - t * t
        if e < bd:
            bd, best = e, i
    return best


@njit(cache=True)
def _residual_vector(p1, p2, we, WA1, WA2, y, M6, f, e):  # type: ignore[no-untyped-def]
    """``e = y − M6(p1, p2) f*`` with the forces f* fitted (eq. 20, weighted)."""
    _force_columns(p1, we, WA1, M6, 0)
    _force_columns(p2, we, WA2, M6, 3)
    _lstsq_residual(M6, y, f)
    for r in range(y.shape[0]):
        acc = y[r]
        for a in range(6):
            acc -= M6[r, a] * f[a]
        e[r] = acc


@njit(cache=True)
def _tangent_basis(nrm):  # type: ignore[no-untyped-def]
    a = np.array([1.0, 0.0, 0.0]) if abs(nrm[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = np.cross(nrm, a)
    t1 /= np.sqrt(t1 @ t1)
    t2 = np.cross(nrm, t1)
    return t1, t2


@njit(cache=True)
def _tangent_refine(p1, n1, p2, n2, we, WA1, WA2, y, iterations):  # type: ignore[no-untyped-def]
    """Levenberg-Marquardt on the two points moving in their tangent planes (4 unknowns,
    forces eliminated: variable projection, numerical Jacobian), steps capped at 2 cm. The
    cloud's spacing limits the discrete search; the residual's valley is narrower."""
    rows = y.shape[0]
    M6 = np.zeros((rows, 6))
    f = np.zeros(6)
    a1, b1 = _tangent_basis(n1)
    a2, b2 = _tangent_basis(n2)
    x = np.zeros(4)
    e = np.empty(rows)
    ek = np.empty(rows)
    Jm = np.empty((rows, 4))

    def points(x):  # type: ignore[no-untyped-def]
        q1 = p1 + x[0] * a1 + x[1] * b1
        q2 = p2 + x[2] * a2 + x[3] * b2
        return q1, q2

    q1, q2 = points(x)
    _residual_vector(q1, q2, we, WA1, WA2, y, M6, f, e)
    cost = e @ e
    lam = 1e-3
    h = 1e-5
    for _ in range(iterations):
        for k in range(4):
            xk = x.copy()
            xk[k] += h
            q1, q2 = points(xk)
            _residual_vector(q1, q2, we, WA1, WA2, y, M6, f, ek)
            for r in range(rows):
                Jm[r, k] = (ek[r] - e[r]) / h
        JtJ = Jm.T @ Jm
        g = Jm.T @ e
        improved = False
        for _ in range(8):
            A = JtJ.copy()
            for k in range(4):
                A[k, k] += lam * (JtJ[k, k] + 1e-12)
            dx = -np.linalg.solve(A, g)
            nd = np.sqrt(dx @ dx)
            if nd > 0.02:
                dx *= 0.02 / nd
            xn = x + dx
            q1, q2 = points(xn)
            _residual_vector(q1, q2, we, WA1, WA2, y, M6, f, ek)
            cn = ek @ ek
            if cn < cost:
                x, cost = xn, cn
                e[:] = ek
                lam = max(lam * 0.3, 1e-9)
                improved = True
                break
            lam *= 10.0
        if not improved or np.sqrt(dx @ dx) < 1e-7:
            break
    q1, q2 = points(x)
    return q1, q2


def _canonical(
    loc: SingleContactLocalizer,
    posed: PosedRobot,
    bodies: tuple[int, int],
    pts: list[Array],
    WA: Array,
    we: Array,
    y: Array,
) -> tuple[float, list[Array], list[int]]:
    """Score of two points with the single-contact priors: the forces fitted (eq. 20); each
    contact moved along its own line of action to the entry the single-contact rules take on
    its body (the residuals do not change: the wrench is the same); ``½ r² + Σ penalties``
    (tier penalty and −log density of each entry; a line that enters its body nowhere:
    twice the tier-2 penalty, the point kept). Returns ``(score, points, geometries)``."""
    n = loc.robot.n
    geo = loc.geometry
    M6 = np.zeros((6 + n, 6))
    f = np.zeros(6)
    b1, b2 = bodies
    _force_columns(pts[0], we, WA[b1], M6, 0)
    _force_columns(pts[1], we, WA[b2], M6, 3)
    r = _lstsq_residual(M6, y, f)
    J = 0.5 * r * r
    out: list[Array] = []
    geoms: list[int] = []
    log_ref = float(loc.fused_params[5])
    for c in range(2):
        fc = f[3 * c : 3 * c + 3]
        fn = float(np.linalg.norm(fc))
        if fn < loc.min_force:
            J += 2.0 * loc.TIER_PENALTY[2]
            out.append(pts[c])
            geoms.append(-1)
            continue
        d = fc / fn
        cnt = loc.cast_into_buffers(posed, pts[c], d, loc.body_ok)
        h, tier, score = choose_entry_kernel(
            cnt, loc.hit_t, loc.hit_geom, loc.hit_cos, geo.geom_body, bodies[c], loc.cos_cone,
            loc.cos_push, loc.clearance, loc.geom_prior, loc.prior_mode, loc.parity,
        )  # fmt: skip
        if h < 0:
            J += 2.0 * loc.TIER_PENALTY[2]
            out.append(pts[c])
            geoms.append(-1)
            continue
        J += loc.TIER_PENALTY[tier] + (log_ref - np.log(score) if loc.prior_mode == 0 else 0.0)
        out.append(pts[c] + loc.hit_t[h] * d)
        geoms.append(int(loc.hit_geom[h]))
    return float(J), out, geoms


def _alternate(
    loc: SingleContactLocalizer,
    posed: PosedRobot,
    bodies: tuple[int, int],
    clouds: list[tuple[Array, Array, NDArray[np.int64]]],
    idx: list[int],
    WA: Array,
    we: Array,
    y: Array,
    iterations: int,
) -> tuple[float, list[Array], list[int]]:
    """Step 2's polish: each contact's wrench refitted with the other point fixed, its line
    of action cast against its body (the entry chosen as for one contact) or, when it misses,
    the cloud point nearest to the line; every pair of points met is scored by
    :func:`_canonical` and the best is kept."""
    n = loc.robot.n
    geo = loc.geometry
    M9 = np.zeros((6 + n, 9))
    x9 = np.zeros(9)
    pts = [clouds[c][0][idx[c]].copy() for c in range(2)]
    best = _canonical(loc, posed, bodies, pts, WA, we, y)
    for _ in range(iterations):
        moved = 0.0
        for c in range(2):
            o = 1 - c
            p, d, fn = _refit_line(pts[o], WA[bodies[o]], WA[bodies[c]], we, y, M9, x9)
            if not fn >= loc.min_force:
                continue
            cnt = loc.cast_into_buffers(posed, p, d, loc.body_ok)
            h, _, _ = choose_entry_kernel(
                cnt, loc.hit_t, loc.hit_geom, loc.hit_cos, geo.geom_body, bodies[c], loc.cos_cone,
                loc.cos_push, loc.clearance, loc.geom_prior, loc.prior_mode, loc.parity,
            )  # fmt: skip
            if h >= 0:
                q = p + loc.hit_t[h] * d
            else:
                q = clouds[c][0][int(_nearest_to_line(clouds[c][0], p, d))].copy()
            moved = max(moved, float(np.linalg.norm(q - pts[c])))
            pts[c] = q
            cand = _canonical(loc, posed, bodies, pts, WA, we, y)
            if cand[0] < best[0]:
                best = cand
        if moved < 1e-6:
            break
    # continuous polish of the best points, then back onto the surface by the entry rules
    for _ in range(2):
        P = best[1]
        n1 = clouds[0][1][int(np.argmin(np.sum((clouds[0][0] - P[0]) ** 2, axis=1)))]
        n2 = clouds[1][1][int(np.argmin(np.sum((clouds[1][0] - P[1]) ** 2, axis=1)))]
        q1, q2 = _tangent_refine(P[0], n1, P[1], n2, we, WA[bodies[0]], WA[bodies[1]], y, 20)
        cand = _canonical(loc, posed, bodies, [q1, q2], WA, we, y)
        if cand[0] < best[0]:
            best = cand
        else:
            break
    return best


def localize_pair(
    loc: SingleContactLocalizer,
    posed: PosedRobot,
    r_int: Array,
    r_ext: Array,
    noise_std: Array,
    cloud: SurfaceCloud,
    *,
    top: int = 8,
    keep: int = 3,
    radius: float = 0.04,
    iterations: int = 8,
    max_pairs: int = 200,
) -> PairLocalization:
    """Two unknown contacts at a posed state (module docstring); ``noise_std`` (n + 6,)
    already floored by the localizer; ``cloud``: the localizer's :func:`surface_cloud`.
    See :meth:`ContactLocalizer.localize_pair`."""
    n = loc.robot.n
    wi = 1.0 / noise_std[:n]
    we = 1.0 / noise_std[n:]
    y = np.concatenate([we * r_ext, wi * r_int])
    nb = n + 1
    WA = np.zeros((nb, n, 6))
    _weighted_systems(loc.ancestors, posed.joint_axes, posed.G, wi, WA)
    ok = np.array([b for b in loc.ok_bodies if cloud.start[b + 1] > cloud.start[b]], dtype=np.int64)
    m = ok.size
    lb = np.zeros(m * (m - 1) // 2)
    _lower_bounds(ok, WA, we, y, lb)
    iu, ju = np.triu_indices(m, 1)
    order = np.argsort(lb)
    prm = np.array([loc.cos_push, loc.min_force, loc.TIER_PENALTY[1]])
    posed_pts: dict[int, tuple[Array, Array, NDArray[np.int64]]] = {}

    def points(b: int) -> tuple[Array, Array, NDArray[np.int64]]:
        if b not in posed_pts:
            s, e = cloud.start[b], cloud.start[b + 1]
            P = np.empty((e - s, 3))
            Nn = np.empty((e - s, 3))
            _pose_points(
                posed.body_R[b], posed.body_p[b], cloud.points[s:e], cloud.normals[s:e], P, Nn
            )
            posed_pts[b] = (P, Nn, cloud.geometry[s:e])
        return posed_pts[b]

    best: tuple[float, int, int, list[Array], list[int]] | None = None
    second = np.inf
    scores: dict[tuple[int, int], float] = {}
    for k in order[:max_pairs]:
        if best is not None and 0.5 * lb[k] ** 2 >= best[0]:
            second = min(second, 0.5 * lb[k] ** 2)  # a lower bound for the pairs not searched
            break
        b1, b2 = int(ok[iu[k]]), int(ok[ju[k]])
        c1, c2 = points(b1), points(b2)
        Js, i1s, i2s = _pair_search(
            c1[0], c1[1], int(cloud.coarse[b1]), c2[0], c2[1], int(cloud.coarse[b2]),
            we, WA[b1], WA[b2], y, prm, top, keep, radius,
        )  # fmt: skip
        pair_best = np.inf
        for q in range(Js.size):
            if i1s[q] < 0:
                continue
            J, pts, geoms = _alternate(
                loc, posed, (b1, b2), [c1, c2], [int(i1s[q]), int(i2s[q])], WA, we, y,
                iterations,
            )  # fmt: skip
            pair_best = min(pair_best, J)
            if best is None or J < best[0]:
                best = (float(J), b1, b2, pts, geoms)
        scores[(b1, b2)] = pair_best
    if best is None:
        return PairLocalization.failed("no body pair explains the residuals with two pushes")
    J, b1, b2, pts, geoms = best
    for c, b in enumerate((b1, b2)):
        if geoms[c] < 0:  # no entry along the line: the link of the nearest cloud point
            P, _, G = points(b)
            geoms[c] = int(G[int(np.argmin(np.sum((P - pts[c]) ** 2, axis=1)))])
    second = min([second] + [v for key, v in scores.items() if key != (b1, b2)])
    M6 = np.zeros((6 + n, 6))
    f = np.zeros(6)
    _force_columns(pts[0], we, WA[b1], M6, 0)
    _force_columns(pts[1], we, WA[b2], M6, 3)
    _lstsq_residual(M6, y, f)
    P = np.array(pts)
    Fb = f.reshape(2, 3).copy()
    return PairLocalization(
        localized=True,
        reason="",
        links=(
            str(loc.link_of_geom[geoms[0]]),
            str(loc.link_of_geom[geoms[1]]),
        ),
        bodies=np.array([b1, b2], dtype=np.int64),
        points_world=P @ posed.world_R_base.T + posed.base_position,
        points_base=P,
        forces_world=Fb @ posed.world_R_base.T,
        forces_base=Fb,
        mismatch=float(np.sqrt(2.0 * max(J, 0.0))),
        second_mismatch=float(np.sqrt(2 * second)) if np.isfinite(second) else float("inf"),
    )
