"""Known contacts: the contacts whose place is known, and whether their wrench is measured.

One design serves robots with foot F/T sensors, robots without them and fixed-base arms
(paper eq. 10, 15-20; see the table below). The residuals see every contact; a contact is
*known* when its place is known, and its wrench is then either

* **measured** — an F/T sensor: the observer removes it (eq. 10, 16), today's humanoid path;
* **estimated** — a known place with an unknown wrench: a foot on the ground without a sensor
  (3 unknowns for a point foot, 6 for a flat sole), solved from the stacked residuals
  ``[r_ext; r_int] = Σ_i [X_iᵀ; J_fb,iᵀ] w_i`` (eq. 20) together with the unknown contact;
* **the mount** of a fixed-base robot: a known place (F0) with a 6-D unknown wrench. Its block
  in the stacked residuals is ``[1₆; 0]``: it absorbs ``r_ext`` whole and leaves the joint rows,
  the fixed-base residual of eq. 7 (``r = Jᵀ f``). ``r_ext`` is then not observable.

=====================================  ===========================  ===========================
robot and log                          known contacts               the unknown contact is
                                                                    solved on
=====================================  ===========================  ===========================
floating base, log with ``ft_*``       feet measured                ``[r_ext; r_int]`` (6 + n)
floating base, log without ``ft_*``    feet estimated (stance)      ``[r_ext; r_int]`` minus
                                                                    the stance feet
fixed base                             the mount (implicit)         ``r`` of eq. 7 (n)
=====================================  ===========================  ===========================

:func:`known_contacts` is the one place where the pipeline decides which case a log is.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from contact_residuals.contacts.geometry import geometry_mesh
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.errors import ContactResidualsError

Array = NDArray[np.float64]

__all__ = ["Foot", "KnownContacts", "known_contacts", "sole_support_polygon"]

#: Vertices within this height of a sole's lowest point (in the sole frame) form its support.
SOLE_SUPPORT_HEIGHT = 0.01


@dataclass(frozen=True, eq=False)
class Foot:
    """A foot in contact with the ground at a known place, its wrench unknown.

    Attributes:
        frame: URDF frame of the foot (a sole frame, or a point foot's centre).
        kind: ``"point"`` (a 3-D force at the frame origin) or ``"sole"`` (a 6-D wrench about
            the frame origin, its centre of pressure within ``support_polygon``).
        support_polygon: (k, 2) convex polygon, counter-clockwise, in the foot frame's xy plane
            (soles; ``None`` for point feet or a sole without collision geometry).
    """

    frame: str
    kind: Literal["point", "sole"]
    support_polygon: Array | None = None

    @property
    def unknowns(self) -> int:
        """Wrench components the residuals must explain: 3 (point) or 6 (sole)."""
        return 3 if self.kind == "point" else 6


@dataclass(frozen=True, eq=False)
class KnownContacts:
    """Which contacts of a robot are known, and how.

    Attributes:
        base: ``"floating"`` or ``"fixed"`` (a fixed base: the mount absorbs ``r_ext``).
        measured: F/T sensor frames whose wrenches the observer removes (eq. 10, 16).
        estimated: feet whose wrenches are estimated from the residuals (no F/T).
    """

    base: Literal["floating", "fixed"]
    measured: tuple[str, ...] = ()
    estimated: tuple[Foot, ...] = ()

    @property
    def r_ext_observable(self) -> bool:
        """False on a fixed base: the mount's unknown wrench takes all of ``r_ext``."""
        return self.base == "floating"

    @property
    def foot_frames(self) -> tuple[str, ...]:
        return tuple(f.frame for f in self.estimated)

    def describe(self) -> dict[str, object]:
        """The estimate metadata's ``known_contacts`` entry (JSON-ready)."""
        return {
            "base": self.base,
            "measured": list(self.measured),
            "estimated": [{"frame": f.frame, "kind": f.kind} for f in self.estimated],
        }


def frame_body_vertices(robot: RobotModel, frame: str) -> Array | None:
    """The collision vertices of ``frame``'s body, in that frame (v, 3), or None when the body
    has no usable geometry (missing meshes)."""
    fr = robot.frame(frame)
    points: list[Array] = []
    for geom in robot.collision:
        if geom.body != fr.body:
            continue
        try:
            V, _ = geometry_mesh(geom)
        except ContactResidualsError:
            continue
        body_V = V @ geom.body_R_geom.T + geom.body_p_geom  # in the body frame
        points.append((body_V - fr.body_p_frame) @ fr.body_R_frame)  # in the sole frame
    return np.concatenate(points) if points else None


def sole_support_polygon(robot: RobotModel, frame: str) -> Array | None:
    """The convex support polygon of a flat sole, from its body's collision geometry.

    The collision vertices of the sole frame's body within :data:`SOLE_SUPPORT_HEIGHT` of their
    lowest point (along the sole frame's z) are projected on the sole frame's xy plane; their
    convex hull, counter-clockwise, is returned (k, 2). None when the body has no usable
    geometry (missing meshes) or the hull is degenerate.
    """
    P = frame_body_vertices(robot, frame)
    if P is None:
        return None
    low = P[P[:, 2] <= P[:, 2].min() + SOLE_SUPPORT_HEIGHT, :2]
    hull = _convex_hull(low)
    return hull if len(hull) >= 3 else None


def _convex_hull(P: Array) -> Array:
    """Andrew's monotone chain, counter-clockwise, collinear points dropped (k, 2)."""
    pts = sorted({(round(float(x), 9), round(float(y), 9)) for x, y in P})
    if len(pts) < 3:
        return np.array(pts, dtype=float).reshape(-1, 2)

    def cross(o: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple[float, float]] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[tuple[float, float]] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1], dtype=float)


def known_contacts(robot: RobotModel, ft_frames: Sequence[str] = ()) -> KnownContacts:
    """The known contacts of a log on ``robot`` (the pipeline's one dispatch point).

    Args:
        robot: the model; ``robot.floating`` False is a fixed base, ``robot.feet`` and
            ``robot.foot_kind`` say where the feet are.
        ft_frames: the log's F/T sensor frames (its ``ft_frames`` key; empty when the log has
            no ``ft_*`` keys).

    Returns:
        A fixed base: the mount only. A floating base with F/T frames: those, measured. A
        floating base without: the robot's feet, estimated; none when it names no feet (a
        hand, a wheeled base, a bare URDF): ``r_ext`` is then the total wrench of every
        contact, ground reactions included (metadata ``known_contacts`` says so).

    Raises:
        ContactResidualsError: a foot kind other than ``"point"``/``"sole"``.
    """
    frames = tuple(str(f) for f in ft_frames)
    if not robot.floating:
        return KnownContacts("fixed", measured=frames)
    if frames:
        return KnownContacts("floating", measured=frames)
    feet = tuple(f for f in robot.feet if f)
    if not feet:  # a hand, a wheeled base, a URDF whose feet nobody named: r_ext is the total
        return KnownContacts("floating")
    kind = robot.foot_kind
    if kind not in ("point", "sole"):
        raise ContactResidualsError(f"robot {robot.name}: foot_kind {kind!r} is not point|sole")
    return KnownContacts(
        "floating",
        estimated=tuple(
            Foot(f, kind, sole_support_polygon(robot, f) if kind == "sole" else None)  # type: ignore[arg-type]
            for f in feet
        ),
    )
