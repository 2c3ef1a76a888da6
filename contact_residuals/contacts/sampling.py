"""Random reachable contacts on a robot's collision surface, for tests and benchmarks: a
uniformly drawn link, a uniform point on its surface that is outside every closed mesh and
has free room outside, and a push within a cone about the inward normal.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from contact_residuals.contacts.localizer import ContactLocalizer
from contact_residuals.contacts.raycast import PosedRobot, is_buried
from contact_residuals.errors import ContactResidualsError

Array = NDArray[np.float64]

__all__ = ["SampledContact", "identifiable", "sample_surface_contacts"]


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
            if block.any() or is_buried(hits.t.size, hits.t, hits.geometry, 0.0, parity):
                continue
            fr = robot.frame(link)
            point_link = fr.body_R_frame.T @ (pb - fr.body_p_frame)
            mag = rng.uniform(*force_range)
            out.append(SampledContact(link, b, point_link, p, nrm, mag * d))
            break
    return out


def identifiable(loc: ContactLocalizer, posed: PosedRobot, c: SampledContact) -> bool:
    """True when, given the body and the exact line of action, the localizer's geometric
    tie-break (:meth:`ContactLocalizer.entry_on_body`) finds the contact point: what the
    residuals cannot tell apart (several valid entry points of one body) is excluded."""
    hit = loc.entry_on_body(posed, c.point_base, c.force_base, c.body)
    return hit is not None and float(np.linalg.norm(hit[0] - c.point_base)) < 1e-6
