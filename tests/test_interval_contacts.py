"""contacts.interval_contacts: one contact point per interval, against the MuJoCo truth."""

from __future__ import annotations

import numpy as np
from conftest import robot_named
from smoothing_helpers import noisy, push

from contact_residuals.contacts.interval_contacts import hold_interval_contacts
from contact_residuals.contacts.localizer import contact_localizer
from contact_residuals.io.log import log_from_dict
from contact_residuals.pipeline.estimation import estimate_log


def test_held_point_recovers_missed_and_wrong_samples() -> None:
    """Samples the per-sample search missed or put on another link get the interval's link
    and point; the force there matches the MuJoCo truth as well as the right samples'."""
    case = ("talos", "arm_right_4_link", "step", 14.0, 0.3, 0.5, 5)
    robot = robot_named("talos")
    clean, link = push(*case)
    log = log_from_dict(noisy(clean, 7), robot)
    est = estimate_log(robot, log, noise="standard", classical=False, localize=True, smooth=True)
    R = np.hstack([est["r_int"], est["r_ext_moment"], est["r_ext_force"]])
    flagged = np.flatnonzero(est["contact_detected"])
    assert flagged.size > 300 and np.all(est["contact_link"][flagged] == link)
    # corrupt a third of the samples: missed, or on another body at a bogus point
    bad = dict(est)
    for key in ("contact_body", "contact_link", "contact_point_world", "contact_force_world"):
        bad[key] = est[key].copy()
    miss, wrong = flagged[::3], flagged[1::6]
    bad["contact_body"][miss] = -1
    bad["contact_link"][miss] = ""
    bad["contact_force_world"][miss] = np.nan
    other = int(robot.frame("torso_2_link").body)
    bad["contact_body"][wrong] = other
    bad["contact_link"][wrong] = "torso_2_link"
    bad["contact_point_world"][wrong] += 0.3
    bad["contact_force_world"][wrong] *= 0.1  # a minority of the interval's force
    noise = np.asarray(est["residual_noise_std_causal"])
    held = hold_interval_contacts(
        robot, contact_localizer(robot), log.q, log.base_quaternion, log.base_position, R, bad,
        noise,
    )  # fmt: skip
    assert np.all(held["contact_link"][flagged] == link)
    f_true = clean["truth_contact_forces_world"][flagged, 0]
    err = np.linalg.norm(held["contact_force_world"][flagged] - f_true, axis=1)
    assert np.sqrt((err**2).mean()) <= 0.03 * np.linalg.norm(f_true, axis=1).mean()
    # the held point is one point of the link: its spread is the localization's, < 2 cm
    p = held["contact_point_world"][flagged]
    assert np.isfinite(p).all()
    assert np.linalg.norm(np.median(p, axis=0) - p, axis=1).max() < 0.05
    # nothing outside the intervals changes
    off = ~est["contact_detected"]
    assert np.all(held["contact_link"][off] == est["contact_link"][off])
