"""One contact point per contact interval: the two-sided reading of a localized log.

:func:`~contact_residuals.contacts.log_localization.localize_log` localizes every flagged
sample on its own, as a causal estimator must: where the force is small (below the
localizer's ``min_force``, at the start and end of a smooth push) nothing is found, and where
a line of action crosses two links (a G1 shoulder push whose line also meets the wrist) some
samples land on the wrong one. Offline, the whole interval is known: a single unknown
contact stays on one link (the one found for the largest share of the interval's force) at
one point of it (the median of its localized points, in the link's frame), and the force at
every sample of the interval is eq. 15/20's noise-weighted least squares at that point
(:func:`~contact_residuals.contacts.forces.weighted_point_force`), including the samples the
per-sample search missed or put elsewhere.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.contacts.forces import weighted_point_force
from contact_residuals.contacts.localization import SingleContactLocalizer
from contact_residuals.dynamics.model import RobotModel

__all__ = ["hold_interval_contacts"]

Array = NDArray[np.float64]


def _runs(flags: NDArray[np.bool_]) -> list[tuple[int, int]]:
    f = np.concatenate([[False], flags, [False]]).astype(np.int8)
    starts = np.flatnonzero(np.diff(f) == 1)
    ends = np.flatnonzero(np.diff(f) == -1)
    return [(int(a), int(b)) for a, b in zip(starts, ends, strict=True)]


def hold_interval_contacts(
    robot: RobotModel,
    localizer: SingleContactLocalizer,
    q: Array,
    base_quaternion: Array,
    base_position: Array | None,
    residuals: Array,
    result: dict[str, NDArray[Any]],
    noise: Array,
    bias: Array | None = None,
) -> dict[str, NDArray[Any]]:
    """The per-sample localization ``result`` with one contact per flagged interval.

    Args:
        robot: the robot; localizer: its contact localizer.
        q, base_quaternion, base_position: the log's (T, n), (T, 4) (x, y, z, w), (T, 3) or
            None (F0 at the world origin).
        residuals: (T, n + 6) ``[r_int | r_ext]`` ([moment; force] in F0) the force is fit to.
        result: ``localize_log``'s output (``contact_detected``, ``contact_link``,
            ``contact_body``, ``contact_point_world``, ``contact_force_world``,
            ``contact_force_covariance_world``); not modified.
        noise: per-channel noise std (n + 6,) of the residuals (the fit's weights, before
            the localizer's model-error floor).
        bias: per-channel offset removed from the residuals (default none).

    Returns:
        A copy of ``result`` whose intervals with a localized sample hold one link and
        point; intervals without any keep their (empty) rows.
    """
    n = robot.n
    out = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in result.items()}
    flags = np.asarray(result["contact_detected"], dtype=bool)
    body = np.asarray(result["contact_body"], dtype=np.int64)
    point_w = np.asarray(result["contact_point_world"], dtype=float)
    force_w = np.asarray(result["contact_force_world"], dtype=float)
    link = np.asarray(result["contact_link"]).astype(object)
    b0 = np.zeros(n + 6) if bias is None else np.asarray(bias, dtype=float)
    for a, b in _runs(flags):
        found = np.flatnonzero(body[a:b] >= 0) + a
        if found.size == 0:
            continue
        mags = np.nan_to_num(np.linalg.norm(force_w[found], axis=1))
        bodies = body[found]
        share = {int(bb): float(mags[bodies == bb].sum()) for bb in np.unique(bodies)}
        keep = max(share, key=lambda bb: share[bb])
        on = found[bodies == keep]
        name = str(link[on[0]])
        # the link-frame point of every sample localized on the kept link; their median
        local = np.zeros((on.size, 3))
        for i, k in enumerate(on):
            posed = localizer.pose_arrays(q[k], base_quaternion[k], _pos(base_position, k))
            p_F0 = posed.world_R_base.T @ (point_w[k] - posed.base_position)
            local[i] = posed.body_R[keep].T @ (p_F0 - posed.body_p[keep])
        p_local = np.median(local, axis=0)
        chain = localizer.ancestors[keep]
        for k in range(a, b):
            posed = localizer.pose_arrays(q[k], base_quaternion[k], _pos(base_position, k))
            p_F0 = posed.body_R[keep] @ p_local + posed.body_p[keep]
            x = residuals[k] - b0
            sig = localizer.effective_noise(noise, x[:n], x[n:])
            f_F0, cov_F0 = weighted_point_force(
                posed.joint_axes, posed.G, chain, p_F0, x[:n], x[n:], sig
            )
            R = posed.world_R_base
            out["contact_force_world"][k] = R @ f_F0
            out["contact_force_covariance_world"][k] = R @ cov_F0 @ R.T
            out["contact_point_world"][k] = posed.to_world(p_F0)
            out["contact_body"][k] = keep
            link[k] = name
    out["contact_link"] = link.astype(str)
    return out


def _pos(base_position: Array | None, k: int) -> Array | None:
    return None if base_position is None else base_position[k]
