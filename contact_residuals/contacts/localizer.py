"""The public contact localizer: one contact (§VI, eq. 21-22) and two simultaneous contacts.

:class:`ContactLocalizer` is
:class:`~contact_residuals.contacts.localization.SingleContactLocalizer` with the two-contact
search of :mod:`~contact_residuals.contacts.pair_localization` on top (the pair search
builds on the single-contact casting and scoring, never the reverse).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from contact_residuals.contacts.localization import SingleContactLocalizer, check_positive
from contact_residuals.contacts.pair_localization import SurfaceCloud, localize_pair, surface_cloud
from contact_residuals.contacts.raycast import PosedRobot
from contact_residuals.contacts.results import Localization, PairLocalization
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.dynamics.state import RobotState, check_vector

__all__ = ["ContactLocalizer", "contact_localizer", "localize_contact"]


class ContactLocalizer(SingleContactLocalizer):
    """Single and paired contact localization for one robot; geometry built once.

    Takes the arguments of :class:`SingleContactLocalizer`.
    """

    def __init__(self, robot: RobotModel, **options: Any) -> None:
        super().__init__(robot, **options)
        self._cloud: SurfaceCloud | None = None

    @property
    def surface_cloud(self) -> SurfaceCloud:
        """Points on every body's surface for the two-contact search (built on first use)."""
        if self._cloud is None:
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
        :mod:`contact_residuals.contacts.pair_localization` for the method and its limits).

        Args:
            state: state (or a :meth:`pose` result).
            r_int: internal residual (n,).
            r_ext: external residual (6,), [moment; force] in F0 about F0's origin.
            noise_std: as in :meth:`localize` (without it the channels are weighted by the
                model-error floor alone).
        """
        n = self.robot.n
        ri = check_vector("r_int", r_int, n)
        re = check_vector("r_ext", r_ext, 6)
        ns = np.zeros(n + 6) if noise_std is None else check_positive("noise_std", noise_std, n + 6)
        posed = state if isinstance(state, PosedRobot) else self.pose(state)
        if np.linalg.norm(re[3:]) < self.min_force and np.max(np.abs(ri)) < 0.01 * self.min_force:
            return PairLocalization.failed(
                f"residuals too small for two contacts of at least {self.min_force:g} N"
            )
        noise = self.effective_noise(ns, ri, re)
        return localize_pair(self, posed, ri, re, noise, self.surface_cloud)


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

    Returns:
        The :class:`~contact_residuals.contacts.results.Localization` of the sample.
    """
    loc = ContactLocalizer(robot, **options) if options else contact_localizer(robot)
    return loc.localize(state, r_int, r_ext, noise_std)
