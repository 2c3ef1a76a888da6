"""Results of the contact localization queries (§VI): one contact (:class:`Localization`)
and two simultaneous contacts (:class:`PairLocalization`). Points and forces in F0 and in
the world frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

__all__ = ["Localization", "PairLocalization"]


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
            points (see :mod:`contact_residuals.contacts.pair_localization`).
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


NAN3 = np.full(3, np.nan)
