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
   axis on the chain, puts it back. Where the body's own fitted line still misses it (a
   push near the edge of a small link; no joint measures the moment that moved the line),
   the body is scored at the point force on its surface nearest that line (the triangle
   edges within ``SURFACE_RADIUS``) that fits best, its cost the fit's increase: before,
   such a body was skipped and another won (on 300 G1 pushes of 8-20 N under the standard
   noise, wrong bodies 8 → 2, correct body 97.3 % → 99.3 %).

Degenerate cases return ``localized = False`` with a reason: force below ``min_force``, a
line that hits no surface, no entry inside the friction cone. Nothing is guessed.

Noise: per-sample lines from a K_ext = 50 s⁻¹ residual scatter by several degrees under the
standard noise profile; :func:`localize_log` therefore localizes from residuals averaged over
the last ``window`` seconds of samples flagged as in contact (see its docstring).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_residuals.contacts.fixed_localization import (
    SurfaceSamples,
    localize_fixed,
    surface_samples,
)
from contact_residuals.contacts.fused_search import (
    effective_noise_kernel,
    fused_search_kernel,
    select_score_kernel,
)
from contact_residuals.contacts.geometry import RobotGeometry, robot_geometry
from contact_residuals.contacts.raycast import (
    LineHits,
    PosedRobot,
    cast_kernel,
    choose_entry_kernel,
    line_of_action_kernel,
    pose_kernel,
)
from contact_residuals.contacts.results import NAN3, Localization
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.dynamics.spatial import quaternion_to_rotation
from contact_residuals.dynamics.state import RobotState, check_vector
from contact_residuals.errors import ContactResidualsError

Array = NDArray[np.float64]

__all__ = ["SingleContactLocalizer"]


# ---------------------------------------------------------------------------- localizer
class SingleContactLocalizer:
    """Single-contact localization for one robot (§VI); geometry built once.

    :class:`~contact_residuals.contacts.localizer.ContactLocalizer` adds the two-contact
    search on top of it.

    Args:
        robot: robot model; on a fixed base the candidates are points sampled on the
            surfaces, fitted to the residual of eq. 7 alone (:mod:`.fixed_localization`).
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
        self.clearance = float(clearance)
        self.prior_mode = 0 if entry_prior == "link" else 1
        geo = self.geometry
        link_area: dict[str, float] = {}
        for g, lk in enumerate(geo.links):
            a = float(geo.area[geo.tri_start[g] : geo.tri_start[g + 1]].sum())
            link_area[lk] = link_area.get(lk, 0.0) + a
        self.parity = np.zeros(geo.n_geometries, dtype=np.uint8)
        self.geom_prior = np.array([1.0 / max(link_area[lk], 1e-12) for lk in geo.links])
        self.body_ok = self.geometry.body_has_geometry.copy()
        for b in exclude_bodies:
            self.body_ok[int(b)] = False
        self.ancestors = robot.ancestors.astype(float)
        self._ti, self._tf = robot.tree_int, robot.tree_float
        self._mass = np.ascontiguousarray(robot.mass)
        self._com = np.ascontiguousarray(robot.com)
        self._icom = np.ascontiguousarray(robot.inertia_com)
        self.hit_t = np.zeros(max_hits)
        self.hit_geom = np.zeros(max_hits, dtype=np.int64)
        self.hit_cos = np.zeros(max_hits)
        self.link_of_geom = np.array(self.geometry.links)
        nb = robot.n + 1
        self._ones = np.ones(robot.n)
        self._first_t = np.zeros(nb)
        self._first_g = np.zeros(nb, dtype=np.int64)
        self._cand = np.zeros(nb, dtype=np.int64)
        self._cand_e = np.zeros(nb)
        self._cand_a = np.zeros(nb)
        self._parent = np.ascontiguousarray(robot.tree_int[:, 0], dtype=np.int64)
        self.ok_bodies = np.flatnonzero(self.body_ok).astype(np.int64)
        self._samples: SurfaceSamples | None = None  # a fixed base's candidates, on first use
        self._N = np.zeros((nb, 6, 6))
        self._rhs = np.zeros((nb, 6))
        self._cost = np.zeros(nb)
        self._W = np.zeros((nb, 6))
        self._density_ref = float(self.geom_prior.max()) / self.cos_cone
        self._only_body = np.zeros(nb, dtype=bool)
        self._point = np.zeros(3)
        self._line = np.zeros(6)
        self.fused_params = np.array(
            [
                self.min_force,
                self.cos_cone,
                self.cos_push,
                self.clearance,
                float(self.prior_mode),
                np.log(self._density_ref),
                self.TIER_PENALTY[1],
                self.TIER_PENALTY[2],
                1.0 if self.refine else 0.0,
                self.model_error,
                self.SURFACE_RADIUS,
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
        pose_kernel(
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
        if not self.robot.floating:  # the mount: an infinite base inertia, J_fb = J_0
            G[:] = 0.0
        return PosedRobot(
            body_R=R0,
            body_p=p0,
            joint_axes=S0,
            G=G,
            world_R_base=quaternion_to_rotation(np.asarray(base_quaternion, dtype=float)),
            base_position=np.zeros(3) if base_position is None else np.asarray(base_position),
        )

    # ------------------------------------------------------------------ geometry
    def cast_into_buffers(
        self, posed: PosedRobot, point_F0: Array, direction_F0: Array, bodies: NDArray[np.bool_]
    ) -> int:
        """Cast a line (F0, unit direction) into the hit buffers; returns the stored count."""
        cnt = cast_kernel(
            posed.body_R,
            posed.body_p,
            point_F0,
            direction_F0,
            bodies,
            self.geometry.packed,
            self.hit_t,
            self.hit_geom,
            self.hit_cos,
        )
        return min(int(cnt), self.hit_t.shape[0])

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
        cnt = self.cast_into_buffers(posed, p, d, ok)
        order = np.argsort(self.hit_t[:cnt])
        t = self.hit_t[:cnt][order]
        g = self.hit_geom[:cnt][order]
        return LineHits(
            t=t,
            geometry=g,
            body=self.geometry.geom_body[g],
            cos=self.hit_cos[:cnt][order],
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
        h, tier, score = choose_entry_kernel(
            cnt,
            self.hit_t,
            self.hit_geom,
            self.hit_cos,
            self.geometry.geom_body,
            body,
            self.cos_cone,
            self.cos_push,
            self.clearance,
            self.geom_prior,
            self.prior_mode,
            self.parity,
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
        cnt = self.cast_into_buffers(posed, p, d, self.body_ok)
        h = self._choose_entry(cnt, int(body))
        if h < 0:
            return None
        return p + float(self.hit_t[h]) * d, int(self.hit_geom[h])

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
        if not self.robot.floating:
            return self._localize_fixed_base(posed, r_int, noise_std)
        p_line, d_line, fnorm = line_of_action_kernel(r_ext)
        force_base = r_ext[3:].copy()
        force_world = posed.world_R_base @ force_base
        if not fnorm >= self.min_force:
            return self._fail(
                f"force {fnorm:.3g} N below min_force {self.min_force:g} N",
                p_line,
                d_line,
                NAN3,
                NAN3,
            )
        if noise_std is not None:
            return self._localize_fused(posed, r_int, r_ext, noise_std, p_line, d_line)
        geo = self.geometry
        cnt = self.cast_into_buffers(posed, p_line, d_line, self.body_ok)
        wi = self._ones
        n_ent, nc = select_score_kernel(
            cnt,
            self.hit_t,
            self.hit_geom,
            self.hit_cos,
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
        geom = int(self.hit_geom[h_best])
        point_F0 = p_line + float(self.hit_t[h_best]) * d_line
        return Localization(
            localized=True,
            reason="",
            link=str(self.link_of_geom[geom]),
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

    #: how far (m) from a body a fitted line that misses it may pass and still be scored at
    #: the body's nearest surface point (a grazing push on a small link under noise)
    SURFACE_RADIUS = 0.03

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
        b, geom, J, second, scored = fused_search_kernel(
            posed.body_R,
            posed.body_p,
            self._parent,
            self.ancestors,
            posed.joint_axes,
            posed.G,
            r_ext,
            r_int,
            np.asarray(noise_std, dtype=float),
            self.ok_bodies,
            self.body_ok,
            self._only_body,
            geo.packed,
            self.hit_t,
            self.hit_geom,
            self.hit_cos,
            self.parity,
            self.geom_prior,
            self.fused_params,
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
            link=str(self.link_of_geom[geom]),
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

    def _localize_fixed_base(
        self, posed: PosedRobot, r: Array, noise_std: Array | None
    ) -> Localization:
        """A fixed base: no r_ext, the candidates sampled on the surfaces are scored by the fit
        of ``J_pᵀ f`` to the residual of eq. 7 (:mod:`.fixed_localization`)."""
        n = self.robot.n
        if self._samples is None:
            self._samples = surface_samples(self.geometry, bodies=self.body_ok)
        sig = np.ones(n) if noise_std is None else np.asarray(noise_std, dtype=float)[:n]
        nan3 = NAN3.copy()

        def cast(p: Array, d: Array, body: int, near: Array) -> tuple[Array, int] | None:
            only = np.zeros_like(self.body_ok)
            only[body] = True
            cnt = self.cast_into_buffers(posed, p, d, only)
            if cnt == 0:
                return None
            pts = p[None, :] + self.hit_t[:cnt, None] * d[None, :]
            entering = self.hit_cos[:cnt] < 0  # the force points into the surface
            if not entering.any():
                return None
            # the pusher comes from upstream: the first entry along the line
            h = int(np.argmin(np.where(entering, self.hit_t[:cnt], np.inf)))
            return pts[h].copy(), int(self.hit_geom[h])

        b, geom, point, force, cost, second, lp, ld = localize_fixed(
            self._samples, posed, self.ancestors, r, 1.0 / sig, self.cos_cone, cast
        )
        fnorm = float(np.linalg.norm(force)) if b >= 0 else 0.0
        if b < 0 or not fnorm >= self.min_force:
            why = "no candidate point where a pushing force fits the residual"
            if b >= 0:
                why = f"force {fnorm:.3g} N below min_force {self.min_force:g} N"
            return self._fail(why, nan3, nan3, force, posed.world_R_base @ force)
        e_best, e_second = float(np.sqrt(cost)), float(np.sqrt(second))
        return Localization(
            localized=True,
            reason="",
            link=str(self.link_of_geom[geom]),
            body=b,
            point_world=posed.to_world(point),
            point_base=point,
            force_world=posed.world_R_base @ force,
            force_base=force,
            mismatch=e_best,
            second_mismatch=e_second,
            ambiguity=e_best / e_second if np.isfinite(e_second) and e_second > 0 else 0.0,
            scale=1.0,
            n_candidates=int(self._samples.body.size),
            n_bodies=int(np.unique(self._samples.body).size),
            line_point_base=lp,
            line_direction_base=ld,
        )

    def _fail(
        self, reason: str, p_line: Array, d_line: Array, force_base: Array, force_world: Array
    ) -> Localization:
        return Localization(
            localized=False,
            reason=reason,
            link="",
            body=-1,
            point_world=NAN3.copy(),
            point_base=NAN3.copy(),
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
        ns = None if noise_std is None else check_positive("noise_std", noise_std, n + 6)
        return self.localize_posed(self.pose(state), ri, re, ns)

    def effective_noise(self, noise_std: Array, r_int: Array, r_ext: Array) -> Array:
        """Noise levels with the model-error floor added in quadrature: ``model_error`` ×
        max |r_int| for the joints, × |f| for the forces, × |m| for the moments (a residual
        is only as exact as the model and the integration: the calibration window of a
        noise-free log reports a noise far below the error during a push)."""
        out = np.empty(self.robot.n + 6)
        effective_noise_kernel(
            np.asarray(noise_std, dtype=float),
            np.asarray(r_int, dtype=float),
            np.asarray(r_ext, dtype=float),
            self.model_error,
            out,
        )
        return out


_check = check_vector


def check_positive(name: str, value: ArrayLike, size: int) -> Array:
    a = _check(name, value, size)
    if np.any(a <= 0):
        raise ContactResidualsError(f"{name} must be positive")
    return a
