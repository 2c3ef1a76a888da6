"""A still arm pushed by hand, push after push, with stiction (contacts/stiction.py).

There is no real recording of this: the arm is simulated (tests/stiction_sim.py: Pinocchio
dynamics of the UR10 held by a PD position controller, Karnopp stick-slip friction in every
joint, pushes at tool0; 100 Hz log with the standard noise), and the residual is the
fixed-base eq. 7 with the kinetic friction in the model (as a calibration finds it)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from fixed_helpers import as_log, ur10, ur10_urdf
from stiction_sim import FC, FS, VISC, simulate_pushes

import contact_residuals as cr
from contact_residuals.contacts.detection import contact_intervals, detect_contacts
from contact_residuals.contacts.stiction import (
    StictionConfig,
    detect_with_stiction,
    stiction_baseline,
)
from contact_residuals.dynamics.calibrated import RobotCalibration
from contact_residuals.errors import ContactResidualsError
from contact_residuals.pipeline.estimation import run_on_log

PUSHES = (
    (3.0, 1.0, np.array([0.0, 0.0, -80.0]), 0.0),
    (7.0, 1.0, np.array([60.0, 0.0, 0.0]), 0.0),
    (11.0, 1.0, np.array([0.0, -60.0, -40.0]), 0.0),
)


def _residual(pushes, duration: float):  # type: ignore[no-untyped-def]
    lg = simulate_pushes(str(ur10_urdf()), pushes, duration)
    lg.joint_names = ur10().joint_names
    log = as_log(lg)
    robot = replace(ur10(), calibration=RobotCalibration(VISC, FC, 0.01, {}))
    r = run_on_log(cr.ClassicalResidualObserver(robot, log.dt, 20.0), log)
    return lg, log, r


@pytest.fixture(scope="module")
def pushed():  # type: ignore[no-untyped-def]
    return _residual(PUSHES, 14.0)


def test_stiction_holds_an_offset_and_fixed_thresholds_stay_on(pushed) -> None:  # type: ignore[no-untyped-def]
    """The simulation does what the case needs: after a push the arm stays still at an
    offset that the controller cannot remove (stiction), the residual keeps a value with no
    contact, and a detector with fixed thresholds never turns off after the first push."""
    lg, log, r = pushed
    k = np.searchsorted(log.time, 6.5)
    assert np.abs(lg.offset[k]).max() > 5e-3  # rad, held by stiction
    assert np.abs(log.dq[k - 100 : k]).max() < 5e-3
    assert lg.push[k] == 0.0 and np.abs(r[k]).max() > 1.5  # N m, no contact
    flags, _ = detect_contacts(r, log.time)
    assert flags[np.searchsorted(log.time, 6.5)] and flags[np.searchsorted(log.time, 10.5)]


def test_each_push_is_a_new_detection(pushed) -> None:  # type: ignore[no-untyped-def]
    """With the stiction baseline: nothing before the first push, one detection per push,
    each starting within 0.3 s of the push and ending between the pushes."""
    _, log, r = pushed
    flags, b, _ = detect_with_stiction(log.time, log.dq, r, StictionConfig(tuple(FS)))
    iv = contact_intervals(flags, log.time)
    assert len(iv) == 3, iv
    for (on, off), (t0, width, _, _) in zip(iv, PUSHES, strict=True):
        assert t0 <= on < t0 + 0.3, (on, t0)
        assert t0 + width < off < t0 + 3.5, (off, t0)
    assert not flags[log.time < 3.0].any()
    assert np.all(np.abs(b) <= FS + 1e-9)


def test_a_sustained_push_beyond_stiction_stays_detected() -> None:
    """A push held for 4 s that stiction cannot hold: flagged throughout its plateau."""
    pushes = ((2.0, 1.0, np.array([0.0, 0.0, -150.0]), 4.0),)
    lg, log, r = _residual(pushes, 9.0)
    flags, _, _ = detect_with_stiction(log.time, log.dq, r, StictionConfig(tuple(FS)))
    plateau = (log.time > 2.7) & (log.time < 6.3)
    assert flags[plateau].all()
    assert not flags[log.time < 2.0].any()


def test_baseline_rules() -> None:
    t = np.arange(0, 4, 0.01)
    dq = np.zeros((t.size, 1))
    r = np.where(t[:, None] > 2.0, 3.0, 0.0)
    cfg = StictionConfig(static_friction=2.0, steady_band=0.5)
    b = stiction_baseline(t, dq, r, cfg)
    assert np.all(b[t > 2.6] == 0.0)  # 3 N m > F_s: a contact, never a baseline
    b = stiction_baseline(t, dq, r * 0.5, cfg)  # 1.5 N m: stiction can hold it
    np.testing.assert_allclose(b[t > 2.6], 1.5)
    dq[t > 3.0] = 0.1  # moving: no baseline
    b = stiction_baseline(t, dq, r * 0.5, cfg)
    assert np.all(b[t > 3.0] == 0.0)
    with pytest.raises(ContactResidualsError):
        stiction_baseline(t, dq, r, StictionConfig(static_friction=-1.0))


def _window_floor(r: np.ndarray, time: np.ndarray, window: float = 0.1) -> np.ndarray:
    """RMS of the residual's window means per joint: what ``calibrate`` reports as the
    calibrated model's residual floor (``[fit.residual_floor]``)."""
    m = max(1, int(round(window / float(np.median(np.diff(time))))))
    w = r[: (len(r) // m) * m].reshape(-1, m, r.shape[1]).mean(axis=1)
    return np.sqrt(np.mean(w**2, axis=0))


def test_estimate_of_a_still_arm_pushed_push_after_push(pushed) -> None:  # type: ignore[no-untyped-def]
    """``estimate_log`` of a calibrated fixed-base arm (its residual floor measured on another,
    contact-free run, as ``calibrate`` reports it) runs its detection on r − b with static
    friction BREAKAWAY_RATIO × the calibrated Coulomb level (metadata ``stiction``): one
    detection per push, none before the first, each ending before the next."""
    import json

    from contact_residuals.pipeline.estimation import BREAKAWAY_RATIO, estimate_log

    _, log, _ = pushed
    lg_free = simulate_pushes(str(ur10_urdf()), (), 6.0, seed=1)  # no push, other noise
    lg_free.joint_names = ur10().joint_names
    free = as_log(lg_free)
    r_free = run_on_log(
        cr.ClassicalResidualObserver(
            replace(ur10(), calibration=RobotCalibration(VISC, FC, 0.01, {})), free.dt, 20.0
        ),
        free,
    )
    floor = np.concatenate([_window_floor(r_free[100:], free.time[100:]), np.zeros(6)])
    cal = RobotCalibration(VISC, FC, 0.01, {}, residual_floor=floor)
    robot = replace(ur10(), calibration=cal)
    est = estimate_log(robot, log, localize=True, gain_internal=20.0)
    meta = json.loads(str(est["metadata"][()]))
    np.testing.assert_allclose(meta["stiction"]["static_friction"], BREAKAWAY_RATIO * FC)
    iv = contact_intervals(est["contact_detected"], log.time)
    assert len(iv) == 3, iv
    for (on, off), (t0, width, _, _) in zip(iv, PUSHES, strict=True):
        assert t0 <= on < t0 + 0.3, (on, t0)
        assert t0 + width < off < t0 + 3.5, (off, t0)
    # without friction in the model there is no stiction baseline (and no metadata entry)
    bare = estimate_log(replace(ur10(), calibration=None), log, localize=True)
    assert "stiction" not in json.loads(str(bare["metadata"][()]))
