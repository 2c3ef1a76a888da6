"""Ground reactions and stance of feet without F/T sensors, from the residuals (eq. 20).

On a robot without foot F/T sensors the observers run with k = 0 sensors, so ``[r_int; r_ext]``
carries every ground reaction as well as the unknown contact (eq. 12, 17). The feet are
*known contacts with unknown wrenches* (:mod:`~contact_residuals.contacts.known_contacts`):
with ``y = [r_int; r_ext]`` (n + 6) and, for foot i at p_i (F0),

    y = Σ_{i∈E} A_i w_i + (unknown contact) + noise,     A_i = [J_fb,iᵀ X_i ; X_i]     (eq. 20)

where ``X_i`` maps the foot's unknowns to a wrench about F0's origin: ``[p_i×; 1]`` (6×3) for a
point foot (a force at the foot frame's origin), ``[[1, p_i×], [0, 1]]`` (6×6) for a sole (the
moment about the foot frame's origin, then the force), and ``J_fb,iᵀ = mask_i ⊙ J_0ᵀ − Fᵀ I0c⁻¹``
(eq. 9). Each sample is solved by weighted least squares, W = diag(1/σ²) with σ the residual
noise std of the noise model (``residual_noise_std``):

1. **all feet** — every foot's wrench, ``x = (Aᵀ W A)⁻¹ Aᵀ W y``; its covariance
   ``(Aᵀ W A)⁻¹`` gives the noise σ_fz of each foot's normal force (world z);
2. **stance** (hysteresis, causal): a foot turns on when its normal force exceeds
   ``force_on`` σ_fz (and the floor ``min_force`` × weight) while its height above the stance
   plane is below ``height_on``; it turns off when the force falls below ``force_off`` σ_fz or the
   foot rises above ``height_off``. The stance plane is the mean height of the previous sample's
   stance feet in a world-aligned frame at F0 (no base position needed). A ``foot_contact``
   hint lowers the on-threshold to the off-threshold; it never sets stance alone;
3. **explaining set** E = stance feet and feet within ``height_off`` of the plane (a foot
   touching down or lifting off keeps explaining its own reaction, so neither starts an
   "unknown contact"); E's wrenches are re-solved alone (the others are zero), a sole's centre
   of pressure is kept in its support polygon (projected on it, the moment adjusted), and the
   part of ``y`` they leave, ``e = y − A_E x_E``, is where the unknown contact is sought.

Everything per sample runs in one compiled kernel on preallocated buffers
(:func:`foot_reactions_kernel`); :class:`FootReactionSolver` holds the constants.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from contact_residuals.contacts.known_contacts import Foot, KnownContacts, frame_body_vertices
from contact_residuals.contacts.raycast import pose_into
from contact_residuals.dynamics import kernels as K
from contact_residuals.dynamics.floating_base import GRAVITY
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.errors import ContactResidualsError

Array = NDArray[np.float64]

__all__ = [
    "StanceSettings",
    "FootReactions",
    "FootReactionSolver",
    "foot_reactions_kernel",
    "sole_plane_height",
    "estimate_feet",
    "static_foot_wrenches",
    "static_wrenches_kernel",
    "NOISE_FREE_STD",
]

#: Residual noise std below which the model is noise-free (the fits are then unweighted).
NOISE_FREE_STD = 1e-9
#: Polygon vertices stored per sole (padded).
MAX_POLYGON = 64


@dataclass(frozen=True)
class StanceSettings:
    """Stance hysteresis (:mod:`foot_reactions` step 2).

    Attributes:
        force_on, force_off: normal-force thresholds in units of its noise σ_fz (all-feet fit).
        min_force: floor of both thresholds, as a fraction of the robot's weight.
        height_on: a foot higher than this above the stance plane does not touch down, m.
        height_off: a foot higher than this lifts off and leaves the explaining set, m.
    """

    force_on: float = 6.0
    force_off: float = 3.0
    min_force: float = 0.01
    height_on: float = 0.015
    height_off: float = 0.03

    def check(self) -> None:
        if not (0 < self.force_off <= self.force_on) or not self.min_force >= 0:
            raise ContactResidualsError("stance: need 0 < force_off <= force_on, min_force >= 0")
        if not (0 < self.height_on <= self.height_off):
            raise ContactResidualsError("stance: need 0 < height_on <= height_off")


@dataclass(frozen=True)
class FootReactions:
    """Per-sample foot estimates of a log (T samples, n_feet feet).

    Attributes:
        frames: foot frames (n_feet,).
        stance: (T, n_feet) bool, stance (step 2).
        explaining: (T, n_feet) bool, the feet whose wrenches explain the residuals (step 3).
        forces_world: (T, n_feet, 3) ground force on each foot, world axes, N (0 outside E).
        moments_world: (T, n_feet, 3) its moment about the foot frame's origin, world axes
            (0 for point feet and outside E), N·m.
        normal_force_all: (T, n_feet) normal force (world z) of the all-feet fit, N.
        normal_force_sigma: (T, n_feet) its noise std, N.
        height: (T, n_feet) height above the stance plane, m.
        unexplained: (T, n + 6) ``e = y − A_E x_E``, [r_int, r_ext moment, r_ext force].
        cop_clamped: (T, n_feet) bool, a sole's centre of pressure was projected on its polygon.
    """

    frames: tuple[str, ...]
    stance: NDArray[np.bool_]
    explaining: NDArray[np.bool_]
    forces_world: Array
    moments_world: Array
    normal_force_all: Array
    normal_force_sigma: Array
    height: Array
    unexplained: Array
    cop_clamped: NDArray[np.bool_]

    def estimate_keys(self) -> dict[str, NDArray[Any]]:
        """The DESIGN.md estimate keys of a robot without foot F/T: ``foot_frames``,
        ``foot_stance``, ``foot_forces_world``, ``foot_moments_world``."""
        return {
            "foot_frames": np.array(self.frames, dtype=str),
            "foot_stance": self.stance,
            "foot_forces_world": self.forces_world,
            "foot_moments_world": self.moments_world,
        }


def estimate_feet(
    robot: RobotModel,
    known: KnownContacts,
    log: Any,
    residuals: ArrayLike,
    noise_std: ArrayLike | None,
    settings: StanceSettings | None = None,
    filter_gains: ArrayLike | None = None,
    filter_dt: float = 0.0,
) -> FootReactions:
    """The feet of ``known`` on a log (the pipeline's call): ``log.q``, ``log.base_quaternion``
    and the optional ``foot_contact`` hints of ``log.extra``; ``filter_gains``, ``filter_dt``:
    the residuals' filters, through which the regressor goes (:meth:`FootReactionSolver.run`)."""
    solver = FootReactionSolver(robot, known.estimated, settings)
    hint = getattr(log, "extra", {}).get("foot_contact")
    return solver.run(
        log.q, log.base_quaternion, residuals, noise_std, hint, filter_gains, filter_dt
    )


# ---------------------------------------------------------------------------- kernels
@njit(cache=True)
def _foot_columns(S0, G, R0, p0, body, anc, fR, fp, m_f, col0, A, Rf, pf):  # type: ignore[no-untyped-def]
    """Columns of one foot in A (n + 6, ·) from column ``col0``; its frame in F0 → Rf, pf."""
    n = S0.shape[1]
    for a in range(3):
        acc = p0[body, a]
        for b in range(3):
            acc += R0[body, a, b] * fp[b]
            s = 0.0
            for c in range(3):
                s += R0[body, a, c] * fR[c, b]
            Rf[a, b] = s
        pf[a] = acc
    W = np.empty(6)
    for j in range(m_f):
        # unit unknown j → wrench W about F0's origin, [moment; force] in F0
        for a in range(6):
            W[a] = 0.0
        if m_f == 6 and j < 3:
            W[j] = 1.0
        else:
            e = j - 3 if m_f == 6 else j
            W[3 + e] = 1.0
            c0, c1, c2 = K.cross(pf[0], pf[1], pf[2], W[3], W[4], W[5])
            W[0], W[1], W[2] = c0, c1, c2
        col = col0 + j
        for i in range(n):
            acc = 0.0
            for a in range(6):
                acc -= G[i, a] * W[a]
            if anc[i]:
                for a in range(6):
                    acc += S0[a, i] * W[a]
            A[i, col] = acc
        for a in range(6):
            A[n + a, col] = W[a]


@njit(cache=True)
def _weighted_solve(A, y, w, cols, mcols, N, L, rhs, x, z):  # type: ignore[no-untyped-def]
    """x = (Aᵀ W A)⁻¹ Aᵀ W y over the columns ``cols[:mcols]``; factor left in L."""
    rows = A.shape[0]
    for a in range(mcols):
        ca = cols[a]
        acc = 0.0
        for r in range(rows):
            acc += A[r, ca] * w[r] * y[r]
        rhs[a] = acc
        for b in range(a + 1):
            cb = cols[b]
            s = 0.0
            for r in range(rows):
                s += A[r, ca] * w[r] * A[r, cb]
            N[a, b] = s
            N[b, a] = s
        N[a, a] += 1e-12 * (1.0 + N[a, a])  # keeps a near-singular set-up defined
    K.cholesky_factor(N, mcols, L)
    K.cholesky_substitute(L, mcols, rhs, x, z)


@njit(cache=True)
def _clamp_polygon(cx, cy, poly, k):  # type: ignore[no-untyped-def]
    """(cx, cy) projected on a counter-clockwise convex polygon (unchanged inside)."""
    inside = True
    for e in range(k):
        x0, y0 = poly[e, 0], poly[e, 1]
        x1, y1 = poly[(e + 1) % k, 0], poly[(e + 1) % k, 1]
        if (x1 - x0) * (cy - y0) - (y1 - y0) * (cx - x0) < 0.0:
            inside = False
            break
    if inside:
        return cx, cy, False
    best = 1e300
    bx, by = cx, cy
    for e in range(k):
        x0, y0 = poly[e, 0], poly[e, 1]
        dx, dy = poly[(e + 1) % k, 0] - x0, poly[(e + 1) % k, 1] - y0
        ll = dx * dx + dy * dy
        t = 0.0 if ll == 0.0 else ((cx - x0) * dx + (cy - y0) * dy) / ll
        t = min(1.0, max(0.0, t))
        px, py = x0 + t * dx, y0 + t * dy
        d = (px - cx) ** 2 + (py - cy) ** 2
        if d < best:
            best, bx, by = d, px, py
    return bx, by, True


@njit(cache=True)
def foot_reactions_kernel(  # type: ignore[no-untyped-def]
    ti,
    tf,
    mass,
    com,
    icom,
    Q,
    quat,
    Y,
    w,
    hint,
    gains,
    fdt,
    fbody,
    fanc,
    fR,
    fp,
    fm,
    poly,
    npoly,
    sole_h,
    params,
    stance,
    expl,
    forces,
    moments,
    fz_all,
    fz_sig,
    height,
    unexpl,
    clamped,
):
    """Steps 1-3 of :mod:`foot_reactions` on every sample of a log (T samples, f feet).

    Args:
        ti, tf, mass, com, icom: the robot's tree and inertial constants.
        Q: (T, n) joint positions; quat: (T, 4) world_R_base (x, y, z, w).
        Y: (T, n + 6) residuals [r_int, r_ext]; w: (n + 6,) weights 1/σ².
        hint: (T, f) foot_contact hints (> 0.5: contact hinted; NaN: none).
        gains: (n + 6, 3) each residual channel's filter gains on [p, d, ḋ]
            (:func:`~contact_residuals.observers.kalman.observer_filter_gains`); fdt: its
            sample period (s; 0: the regressor is not filtered). The regressor's rows go
            through the residual's own filters, so that the fit stays consistent while the
            posture changes (see below).
        fbody: (f,) foot bodies; fanc: (f, n) ancestor masks; fR, fp: (f, 3, 3), (f, 3) foot
            frames in their bodies; fm: (f,) unknowns 3 | 6; poly, npoly: (f, P, 2) support
            polygons and their vertex counts (0: none); sole_h: (f,) sole plane height in the
            foot frame.
        params: [force_on, force_off, min_force (N), height_on, height_off].
        stance, expl, forces, moments, fz_all, fz_sig, height, unexpl, clamped: outputs.

    The residuals are filtered estimates, r = F[A x] with F the observer's response; the
    foot Jacobians A change with the posture. Fitted with A itself, r = A x̂ leaves
    F[A x] − A F[x] ≈ −τ Ȧ x (τ the filter's mean delay): on a swaying Go2 (noise-free
    MuJoCo, first-order residual, K = 50) 0.4-0.6 N of base force the feet cannot explain,
    ∝ the base velocity and 1/K, which the detector flagged. To first order in the filter's
    moments, F[A x] = F[A] F[x]: the fit uses F[A] (each column of A, as a generalized force,
    drives the channel's steady filter through the momentum it would integrate), and x̂ is the
    feet's wrenches as filtered as every residual. This is exact to first order when every
    channel has the same filter (the first-order observer with one K). Channels filtered
    differently (K_int ≠ K_ext, the Kalman observer's per-channel gains) delay the feet's own
    changes ẋ differently, which no single x̂ fits: only the Ȧ x part is removed (Go2 sway,
    K = 50 / 25: 0.41 → 0.29 N, against 0.45 → 0.09 N with one K).

    The buffers are allocated once per call, not per sample.
    """
    T = Q.shape[0]
    n = Q.shape[1]
    nf = fbody.shape[0]
    nb = n + 1
    rows = n + 6
    M = 0
    for f in range(nf):
        M += fm[f]
    E9, r3, c3 = np.empty(9), np.empty(3), np.empty(3)
    mb, mcb, Ib = np.empty(nb), np.empty((nb, 3)), np.empty((nb, 3, 3))
    Fm, I0c, L6 = np.empty((6, n)), np.empty((6, 6)), np.zeros((6, 6))
    z6, g6 = np.empty(6), np.empty(6)
    R0 = np.empty((nb, 3, 3))
    p0 = np.empty((nb, 3))
    S0 = np.empty((6, n))
    G = np.empty((n, 6))
    A = np.empty((rows, M))
    Af = np.empty((rows, M))  # A through each row's residual filter (the fit's regressor)
    fs = np.zeros((4, rows, M))  # that filter's states: integrated momentum, p̂, d̂, ḋ̂
    h2 = 0.5 * fdt * fdt
    N = np.empty((M, M))
    L = np.zeros((M, M))
    rhs = np.empty(M)
    x = np.empty(M)
    z = np.empty(M)
    u = np.empty(M)
    s = np.empty(M)
    cols = np.empty(M, np.int64)
    col0 = np.empty(nf, np.int64)
    Rf = np.empty((nf, 3, 3))
    pf = np.empty((nf, 3))
    Rw9 = np.empty(9)
    Rw = Rw9.reshape((3, 3))  # world_R_base, a view of the flat buffer quat_to_rot fills
    zf = np.empty(nf)
    prev = np.zeros(nf, np.bool_)
    mF = np.empty(3)
    fF = np.empty(3)
    c = 0
    for f in range(nf):
        col0[f] = c
        c += fm[f]
    f_on, f_off, f_min, h_on, h_off = params[0], params[1], params[2], params[3], params[4]
    for k in range(T):
        pose_into(ti, tf, Q[k], mass, com, icom, R0, p0, S0, E9, r3, mb, mcb, Ib, c3, Fm, I0c)
        K.cholesky_factor(I0c, 6, L6)  # G = Fᵀ I0c⁻¹ (I0c symmetric positive definite)
        for j in range(n):
            K.cholesky_substitute(L6, 6, Fm[:, j], g6, z6)
            for a in range(6):
                G[j, a] = g6[a]
        K.quat_to_rot(quat[k], Rw9)
        for f in range(nf):
            _foot_columns(S0, G, R0, p0, fbody[f], fanc[f], fR[f], fp[f], fm[f], col0[f], A,
                          Rf[f], pf[f])  # fmt: skip
            zf[f] = Rw[2, 0] * pf[f, 0] + Rw[2, 1] * pf[f, 1] + Rw[2, 2] * pf[f, 2]
        for r in range(rows):  # p_k = p_k−1 + dt a_k; the steady filter on [p, d, ḋ]
            for c_ in range(M):
                a = A[r, c_]
                if k == 0 or fdt <= 0.0:  # at rest: the filter's steady state for a
                    fs[0, r, c_], fs[1, r, c_], fs[2, r, c_], fs[3, r, c_] = 0.0, 0.0, a, 0.0
                    Af[r, c_] = a
                    continue
                fs[0, r, c_] += fdt * a
                pp = fs[1, r, c_] + fdt * fs[2, r, c_] + h2 * fs[3, r, c_]
                dp = fs[2, r, c_] + fdt * fs[3, r, c_]
                e = fs[0, r, c_] - pp
                fs[1, r, c_] = pp + gains[r, 0] * e
                fs[2, r, c_] = dp + gains[r, 1] * e
                fs[3, r, c_] = fs[3, r, c_] + gains[r, 2] * e
                Af[r, c_] = fs[2, r, c_]
        y = Y[k]
        # 1. all feet
        for a in range(M):
            cols[a] = a
        _weighted_solve(Af, y, w, cols, M, N, L, rhs, x, z)
        for f in range(nf):
            o = col0[f] + (3 if fm[f] == 6 else 0)  # force columns of the foot
            for a in range(M):
                u[a] = 0.0
            for a in range(3):
                u[o + a] = Rw[2, a]  # world z of the force
            fz = Rw[2, 0] * x[o] + Rw[2, 1] * x[o + 1] + Rw[2, 2] * x[o + 2]
            K.cholesky_substitute(L, M, u, s, z)
            var = 0.0
            for a in range(M):
                var += u[a] * s[a]
            fz_all[k, f] = fz
            fz_sig[k, f] = np.sqrt(max(var, 0.0))
        # 2. stance against the plane of the previous stance feet
        cnt = 0
        zp = 0.0
        zmin = 1e300
        for f in range(nf):
            zmin = min(zmin, zf[f])
            if prev[f]:
                zp += zf[f]
                cnt += 1
        zp = zp / cnt if cnt else zmin
        for f in range(nf):
            h = zf[f] - zp
            height[k, f] = h
            sig = fz_sig[k, f]
            on = max(f_on * sig, f_min)
            off = max(f_off * sig, f_min)
            if not np.isnan(hint[k, f]) and hint[k, f] > 0.5:
                on = off
            fz = fz_all[k, f]
            if prev[f]:
                st = not (fz < off or h > h_off)
            else:
                st = fz > on and h < h_on
            stance[k, f] = st
            expl[k, f] = st or h < h_off
        # 3. the explaining set alone
        mc = 0
        for f in range(nf):
            if expl[k, f]:
                for a in range(fm[f]):
                    cols[mc] = col0[f] + a
                    mc += 1
        if mc < M:  # else step 1's fit is E's (every foot explains, the common case)
            for a in range(M):
                x[a] = 0.0
            if mc:
                _weighted_solve(Af, y, w, cols, mc, N, L, rhs, z, s)
                for a in range(mc):
                    x[cols[a]] = z[a]
        for f in range(nf):
            o = col0[f]
            clamped[k, f] = False
            if fm[f] == 6 and expl[k, f] and npoly[f] >= 3:
                # the wrench in the foot frame: centre of pressure on the sole plane z = h
                for a in range(3):
                    mF[a] = Rf[f, 0, a] * x[o] + Rf[f, 1, a] * x[o + 1] + Rf[f, 2, a] * x[o + 2]
                    fF[a] = Rf[f, 0, a] * x[o + 3] + Rf[f, 1, a] * x[o + 4] + Rf[f, 2, a] * x[o + 5]
                if fF[2] > f_min:
                    hh = sole_h[f]
                    cx = (hh * fF[0] - mF[1]) / fF[2]
                    cy = (mF[0] + hh * fF[1]) / fF[2]
                    bx, by, moved = _clamp_polygon(cx, cy, poly[f], npoly[f])
                    if moved:
                        mF[0] = by * fF[2] - hh * fF[1]
                        mF[1] = hh * fF[0] - bx * fF[2]
                        for a in range(3):
                            x[o + a] = (
                                Rf[f, a, 0] * mF[0] + Rf[f, a, 1] * mF[1] + Rf[f, a, 2] * mF[2]
                            )
                        clamped[k, f] = True
            for a in range(3):
                fo = o + (3 if fm[f] == 6 else 0)
                fw = Rw[a, 0] * x[fo] + Rw[a, 1] * x[fo + 1] + Rw[a, 2] * x[fo + 2]
                forces[k, f, a] = fw
                if fm[f] == 6:
                    moments[k, f, a] = Rw[a, 0] * x[o] + Rw[a, 1] * x[o + 1] + Rw[a, 2] * x[o + 2]
                else:
                    moments[k, f, a] = 0.0
        for r in range(rows):
            acc = y[r]
            for a in range(M):
                acc -= Af[r, a] * x[a]
            unexpl[k, r] = acc
        for f in range(nf):
            prev[f] = stance[k, f]


# ---------------------------------------------------------------------------- solver
def sole_plane_height(robot: RobotModel, frame: str) -> float:
    """Height of a sole's lowest collision vertex along its frame's z (0 without geometry)."""
    P = frame_body_vertices(robot, frame)
    return 0.0 if P is None else float(P[:, 2].min())


class FootReactionSolver:
    """The constants of :func:`foot_reactions_kernel` for one robot and its feet."""

    def __init__(
        self,
        robot: RobotModel,
        feet: Sequence[Foot],
        settings: StanceSettings | None = None,
    ) -> None:
        if not feet:
            raise ContactResidualsError("foot reactions need at least one foot")
        self.robot = robot
        self.feet = tuple(feet)
        self.settings = settings or StanceSettings()
        self.settings.check()
        nf, n = len(self.feet), robot.n
        self.frames = tuple(f.frame for f in self.feet)
        self.body = np.empty(nf, np.int64)
        self.anc = np.zeros((nf, n), np.bool_)
        self.fR = np.empty((nf, 3, 3))
        self.fp = np.empty((nf, 3))
        self.fm = np.array([f.unknowns for f in self.feet], np.int64)
        self.poly = np.zeros((nf, MAX_POLYGON, 2))
        self.npoly = np.zeros(nf, np.int64)
        self.sole_h = np.zeros(nf)
        for i, foot in enumerate(self.feet):
            fr = robot.frame(foot.frame)
            self.body[i] = fr.body
            self.anc[i] = robot.ancestors[fr.body]
            self.fR[i] = fr.body_R_frame
            self.fp[i] = fr.body_p_frame
            if foot.kind == "sole":
                P = foot.support_polygon
                if P is not None and 3 <= len(P) <= MAX_POLYGON:
                    self.poly[i, : len(P)] = P
                    self.npoly[i] = len(P)
                self.sole_h[i] = sole_plane_height(robot, foot.frame)
        self.weight = float(np.sum(robot.mass)) * abs(GRAVITY)
        self._consts = (
            np.ascontiguousarray(robot.tree_int),
            np.ascontiguousarray(robot.tree_float),
            np.ascontiguousarray(robot.mass),
            np.ascontiguousarray(robot.com),
            np.ascontiguousarray(robot.inertia_com),
        )

    def weights(self, noise_std: ArrayLike | None) -> Array:
        """W = 1/σ² of the n + 6 residual channels (a floor keeps a noise-free model finite)."""
        m = self.robot.n + 6
        if noise_std is None:
            return np.ones(m)
        s = np.asarray(noise_std, dtype=float).reshape(-1)
        if s.shape != (m,) or not np.all(np.isfinite(s)) or np.any(s < 0):
            raise ContactResidualsError(f"residual noise std must be {m} finite numbers >= 0")
        if not np.max(s) > NOISE_FREE_STD:  # a noise-free model: unweighted
            return np.ones(m)
        s = np.maximum(s, 1e-3 * float(np.median(s[s > 0])))
        return 1.0 / s**2

    def run(
        self,
        q: ArrayLike,
        base_quaternion: ArrayLike,
        residuals: ArrayLike,
        noise_std: ArrayLike | None = None,
        foot_contact: ArrayLike | None = None,
        filter_gains: ArrayLike | None = None,
        filter_dt: float = 0.0,
    ) -> FootReactions:
        """Steps 1-3 on a log.

        Args:
            q: (T, n) joint positions (robot order).
            base_quaternion: (T, 4) world_R_base (x, y, z, w).
            residuals: (T, n + 6) ``[r_int, r_ext moment, r_ext force]`` (F0).
            noise_std: (n + 6,) residual noise std (None: unweighted).
            foot_contact: optional (T, n_feet) hints, any scale (each foot's column is scaled
                by its 95th percentile; > 0.5 hints contact).
            filter_gains: (n + 6, 3) the residual channels' filter gains
                (:func:`~contact_residuals.observers.kalman.observer_filter_gains`), with
                ``filter_dt`` their sample period: the regressor goes through the same
                filters (:func:`foot_reactions_kernel`); None: not filtered.

        Returns:
            The per-sample :class:`FootReactions`.
        """
        n, nf = self.robot.n, len(self.feet)
        Q = np.ascontiguousarray(q, dtype=float)
        T = Q.shape[0]
        quat = np.ascontiguousarray(base_quaternion, dtype=float)
        Y = np.ascontiguousarray(residuals, dtype=float)
        if Q.shape != (T, n) or quat.shape != (T, 4) or Y.shape != (T, n + 6):
            raise ContactResidualsError(
                f"foot reactions: q, base_quaternion, residuals must be ({T}, {n}), ({T}, 4), "
                f"({T}, {n + 6}); got {Q.shape}, {quat.shape}, {Y.shape}"
            )
        hint = self.hints(foot_contact, T)
        w = self.weights(noise_std)
        if filter_gains is None:
            gains, fdt = np.zeros((n + 6, 3)), 0.0
        else:
            gains = np.ascontiguousarray(filter_gains, dtype=float)
            fdt = float(filter_dt)
            if gains.shape != (n + 6, 3) or not np.all(np.isfinite(gains)) or not fdt > 0:
                raise ContactResidualsError(
                    f"foot reactions: filter gains must be ({n + 6}, 3) finite, dt > 0"
                )
        st = self.settings
        params = np.array(
            [st.force_on, st.force_off, st.min_force * self.weight, st.height_on, st.height_off]
        )
        out_b = [np.zeros((T, nf), np.bool_) for _ in range(2)]
        forces, moments = np.zeros((T, nf, 3)), np.zeros((T, nf, 3))
        fz_all, fz_sig, height = np.zeros((T, nf)), np.zeros((T, nf)), np.zeros((T, nf))
        unexpl = np.zeros((T, n + 6))
        clamped = np.zeros((T, nf), np.bool_)
        foot_reactions_kernel(
            *self._consts, Q, quat, Y, w, hint, gains, fdt, self.body, self.anc, self.fR,
            self.fp,
            self.fm, self.poly, self.npoly, self.sole_h, params, out_b[0], out_b[1], forces,
            moments, fz_all, fz_sig, height, unexpl, clamped,
        )  # fmt: skip
        return FootReactions(
            frames=self.frames,
            stance=out_b[0],
            explaining=out_b[1],
            forces_world=forces,
            moments_world=moments,
            normal_force_all=fz_all,
            normal_force_sigma=fz_sig,
            height=height,
            unexplained=unexpl,
            cop_clamped=clamped,
        )

    def hints(self, foot_contact: ArrayLike | None, T: int) -> Array:
        """The ``foot_contact`` hints scaled to [0, ~1] (T, n_feet); NaN where none."""
        nf = len(self.feet)
        if foot_contact is None:
            return np.full((T, nf), np.nan)
        h = np.asarray(foot_contact, dtype=float)
        if h.shape != (T, nf):
            raise ContactResidualsError(
                f"foot_contact must have shape ({T}, {nf}) (samples, feet {list(self.frames)}), "
                f"got {h.shape}"
            )
        if not np.all(np.isfinite(h)):
            raise ContactResidualsError("foot_contact has NaN or Inf values")
        scale = np.percentile(np.abs(h), 95, axis=0)
        return np.ascontiguousarray(h / np.where(scale > 0, scale, 1.0))


def static_foot_wrenches(
    robot: RobotModel,
    feet: Sequence[Foot],
    q: ArrayLike,
    tau: ArrayLike,
    imu_frame: str,
    imu_linear_acceleration: ArrayLike,
    level_point_feet: bool = False,
) -> tuple[Array, Array]:
    """Each foot's ground reaction from its leg's joint torques alone, quasi-statically: the
    loads of feet without F/T for the base-state estimator, which must run before any residual
    (the residuals need its base velocity).

    Per sample, the joint rows of the equations of motion at rest, M q̈ + C q̇ ≈ 0:
    ``S_Lᵀ X_f w_f = −(τ_L + τ_g,L)`` for the joints L that move foot f and no other foot,
    with τ_g the generalized force of the apparent gravity ``−F0_R_imu a_imu`` (the
    accelerometer's specific force: gravity and the base's linear acceleration) on each joint's
    subtree, S the joint axes in F0 ([ω; v at F0's origin], the paper's [angular; linear]
    order) and X_f the foot's wrench map onto the wrench about F0's origin
    ([moment; force]: ``[p×; 1]`` for a point foot, ``[[1, p×], [0, 1]]`` for a sole with
    w_f = [moment about the foot origin; force]), solved by least squares (minimum norm when the
    leg has fewer joints than the foot has unknowns). What it leaves out — the legs' own
    accelerations, friction — is small beside a stance foot's load, which is all the
    estimator's stance hysteresis needs.

    Args:
        robot: a floating-base robot.
        feet: the feet (``KnownContacts.estimated``).
        q, tau: (T, n) joint positions and motor torques (robot order).
        imu_frame: the IMU's URDF frame; imu_linear_acceleration (T, 3) its specific force.
        level_point_feet: a point foot's force in its level contact frame instead (z against
            the apparent gravity, x the foot frame's x made horizontal): a point foot's frame
            turns with its shank, so its z is not the ground normal the stance test of
            :mod:`~contact_residuals.base_state.stance` reads (normal force, friction cone).

    Returns:
        ``force`` (T, n_feet, 3) and ``moment`` (T, n_feet, 3, about the foot frame origin;
        zero for point feet): the ground's wrench on each foot in the foot's frame, as a foot
        F/T sensor would give it.
    """
    Q = np.ascontiguousarray(q, dtype=float)
    Tau = np.asarray(tau, dtype=float)
    acc = np.asarray(imu_linear_acceleration, dtype=float)
    T, n = Q.shape[0], robot.n
    nb, nf = n + 1, len(feet)
    if Tau.shape != (T, n) or acc.shape != (T, 3):
        raise ContactResidualsError("static foot wrenches need q, tau (T, n) and accel (T, 3)")
    if not np.all(np.isfinite(Tau)):
        raise ContactResidualsError(
            "the log has no usable motor torques: the loads of feet without F/T come from them"
        )
    imu = robot.frame(imu_frame)
    anc = robot.ancestors  # (nb, n): joint j moves body b
    frames = [robot.frame(f.frame) for f in feet]
    moves = np.array([anc[fr.body] for fr in frames])  # (nf, n)
    legs = [np.flatnonzero(moves[i] & (moves.sum(axis=0) == 1)) for i in range(nf)]
    # subtree[i, b]: body b is in the subtree of body i (b = i or joint i moves b)
    subtree = np.eye(nb, dtype=bool)
    subtree[1:, :] |= anc.T
    legs_mask = np.zeros((nf, n), np.bool_)
    for i, L in enumerate(legs):
        legs_mask[i, L] = True
    force, moment = np.zeros((T, nf, 3)), np.zeros((T, nf, 3))
    static_wrenches_kernel(
        np.ascontiguousarray(robot.tree_int), np.ascontiguousarray(robot.tree_float),
        np.ascontiguousarray(robot.mass), np.ascontiguousarray(robot.com),
        np.ascontiguousarray(robot.inertia_com), Q, np.ascontiguousarray(Tau),
        np.ascontiguousarray(acc), imu.body, np.ascontiguousarray(imu.body_R_frame),
        np.ascontiguousarray(subtree), np.array([fr.body for fr in frames], np.int64),
        np.ascontiguousarray(np.array([fr.body_R_frame for fr in frames]).reshape(nf, 3, 3)),
        np.ascontiguousarray(np.array([fr.body_p_frame for fr in frames]).reshape(nf, 3)),
        np.array([f.unknowns for f in feet], np.int64), legs_mask, bool(level_point_feet),
        force, moment,
    )  # fmt: skip
    return force, moment


@njit(cache=True)
def static_wrenches_kernel(  # type: ignore[no-untyped-def]
    ti,
    tf,
    mass,
    com,
    icom,
    Q,
    Tau,
    acc,
    imu_body,
    imu_R,
    subtree,
    fbody,
    fR,
    fp,
    fm,
    legs,
    level,
    force,
    moment,
):
    """:func:`static_foot_wrenches` per sample, on preallocated buffers (one compiled pass).

    Spatial vectors in F0, [angular; linear]: the joint axes S0 (6, n) = [ω; v at F0's
    origin], the subtree gravity wrench W = [Σ m c × g; Σ m g] about F0's origin, a foot's
    wrench X_f w_f = [m + p × f; f]. The leg's normal equations (X_fᵀ S_L S_Lᵀ X_f + ε 1) w =
    X_fᵀ S_L b with ε = 1e-9 of their trace: the least-squares wrench (near minimum-norm when
    the leg has fewer joints than the foot has unknowns)."""
    T, n = Q.shape[0], Q.shape[1]
    nb, nf = n + 1, fbody.shape[0]
    R0, p0, S0 = np.empty((nb, 3, 3)), np.empty((nb, 3)), np.empty((6, n))
    E9, r3, c3 = np.empty(9), np.empty(3), np.empty(3)
    mb, mcb, Ib = np.empty(nb), np.empty((nb, 3)), np.empty((nb, 3, 3))
    Fm, I0c = np.empty((6, n)), np.empty((6, 6))
    m_sub = np.zeros(nb)
    for a in range(nb):
        for b in range(nb):
            if subtree[a, b]:
                m_sub[a] += mass[b]
    c = np.empty((nb, 3))
    mc_sub = np.empty((nb, 3))
    tau_g = np.empty(n)
    X = np.empty((6, 6))
    A = np.empty((n, 6))
    N, L6 = np.empty((6, 6)), np.zeros((6, 6))
    rhs, w, z = np.empty(6), np.empty(6), np.empty(6)
    g0, Rf, pf = np.empty(3), np.empty((3, 3)), np.empty(3)
    for k in range(T):
        pose_into(ti, tf, Q[k], mass, com, icom, R0, p0, S0, E9, r3, mb, mcb, Ib, c3, Fm, I0c)
        for a in range(3):  # apparent gravity in F0: −F0_R_imu a_imu
            acc_a = 0.0
            for b in range(3):
                rb = 0.0
                for d in range(3):
                    rb += R0[imu_body, a, d] * imu_R[d, b]
                acc_a += rb * acc[k, b]
            g0[a] = -acc_a
        for b in range(nb):
            for a in range(3):
                c[b, a] = (
                    R0[b, a, 0] * com[b, 0] + R0[b, a, 1] * com[b, 1] + R0[b, a, 2] * com[b, 2]
                    + p0[b, a]
                )  # fmt: skip
        for i in range(nb):
            for a in range(3):
                acc_a = 0.0
                for b in range(nb):
                    if subtree[i, b]:
                        acc_a += mass[b] * c[b, a]
                mc_sub[i, a] = acc_a
        for j in range(n):  # S_jᵀ [mc × g; m g] of the subtree of body j + 1
            h = mc_sub[j + 1]
            n0 = h[1] * g0[2] - h[2] * g0[1]
            n1 = h[2] * g0[0] - h[0] * g0[2]
            n2 = h[0] * g0[1] - h[1] * g0[0]
            ms = m_sub[j + 1]
            tau_g[j] = (
                S0[0, j] * n0 + S0[1, j] * n1 + S0[2, j] * n2
                + ms * (S0[3, j] * g0[0] + S0[4, j] * g0[1] + S0[5, j] * g0[2])
            )  # fmt: skip
        for f in range(nf):
            bf, mf = fbody[f], fm[f]
            for a in range(3):
                pf[a] = p0[bf, a]
                for b in range(3):
                    pf[a] += R0[bf, a, b] * fp[f, b]
                    acc_a = 0.0
                    for d in range(3):
                        acc_a += R0[bf, a, d] * fR[f, d, b]
                    Rf[a, b] = acc_a
            # X (6, mf): point foot [p×; 1]; sole [[1, p×], [0, 1]]
            for a in range(6):
                for b in range(6):
                    X[a, b] = 0.0
            o = 0 if mf == 3 else 3
            X[0, o + 1], X[0, o + 2] = -pf[2], pf[1]
            X[1, o + 0], X[1, o + 2] = pf[2], -pf[0]
            X[2, o + 0], X[2, o + 1] = -pf[1], pf[0]
            for a in range(3):
                X[3 + a, o + a] = 1.0
                if mf == 6:
                    X[a, a] = 1.0
            nl = 0
            for j in range(n):
                if legs[f, j]:
                    for b in range(mf):
                        acc_a = 0.0
                        for a in range(6):
                            acc_a += S0[a, j] * X[a, b]
                        A[nl, b] = acc_a
                    nl += 1
            if nl == 0:
                continue
            tr = 0.0
            for a in range(mf):
                for b in range(mf):
                    acc_a = 0.0
                    for r in range(nl):
                        acc_a += A[r, a] * A[r, b]
                    N[a, b] = acc_a
                tr += N[a, a]
                rhs[a] = 0.0
            r = 0
            for j in range(n):
                if legs[f, j]:
                    bj = -(Tau[k, j] + tau_g[j])
                    for a in range(mf):
                        rhs[a] += A[r, a] * bj
                    r += 1
            K.cholesky_factor(N, mf, L6, 1e-9 * tr + 1e-300)
            K.cholesky_substitute(L6, mf, rhs, w, z)
            if mf == 3:
                if level:  # the level contact frame: z against the apparent gravity
                    gn = np.sqrt(g0[0] * g0[0] + g0[1] * g0[1] + g0[2] * g0[2])
                    gn = max(gn, 1e-9)
                    z0, z1, z2 = -g0[0] / gn, -g0[1] / gn, -g0[2] / gn
                    x0, x1, x2 = Rf[0, 0], Rf[1, 0], Rf[2, 0]
                    d = x0 * z0 + x1 * z1 + x2 * z2
                    x0, x1, x2 = x0 - d * z0, x1 - d * z1, x2 - d * z2
                    if np.sqrt(x0 * x0 + x1 * x1 + x2 * x2) < 1e-6:
                        x0, x1, x2 = Rf[0, 1], Rf[1, 1], Rf[2, 1]
                        d = x0 * z0 + x1 * z1 + x2 * z2
                        x0, x1, x2 = x0 - d * z0, x1 - d * z1, x2 - d * z2
                    xn = np.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
                    x0, x1, x2 = x0 / xn, x1 / xn, x2 / xn
                    y0, y1, y2 = z1 * x2 - z2 * x1, z2 * x0 - z0 * x2, z0 * x1 - z1 * x0
                    Rf[0, 0], Rf[1, 0], Rf[2, 0] = x0, x1, x2
                    Rf[0, 1], Rf[1, 1], Rf[2, 1] = y0, y1, y2
                    Rf[0, 2], Rf[1, 2], Rf[2, 2] = z0, z1, z2
                for a in range(3):
                    force[k, f, a] = Rf[0, a] * w[0] + Rf[1, a] * w[1] + Rf[2, a] * w[2]
            else:
                for a in range(3):
                    moment[k, f, a] = Rf[0, a] * w[0] + Rf[1, a] * w[1] + Rf[2, a] * w[2]
                    force[k, f, a] = Rf[0, a] * w[3] + Rf[1, a] * w[4] + Rf[2, a] * w[5]
