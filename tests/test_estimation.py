"""pipeline.estimation: the noise model and detection of an estimated base state, against
the MuJoCo truth (Talos standing, IMU on imu_link, standard noise, no base state logged)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import robot_named

from contact_residuals.io.log import log_from_dict
from contact_residuals.observers.kalman import (
    KalmanResidualObserver,
    observer_noise_std,
    run_kalman_observer,
)
from contact_residuals.observers.noise import momentum_noise, robust_sigma, standard_noise
from contact_residuals.pipeline import estimation
from contact_residuals.pipeline.estimated_base import (
    BASE_STATE_SETTLE_S,
    LAG_LOWPASS,
    base_state_transient,
    base_tracker_lag,
    detect,
    estimator_covariance,
    noise_for_base_state,
    tracker_bandwidth_for,
    with_base_state,
)
from contact_residuals.sim import ForceProfile, ForceSpec, load_scenario, simulate


@pytest.fixture(scope="module")
def standing() -> dict[str, np.ndarray]:
    robot = robot_named("talos")
    return simulate(load_scenario("talos-imu-standing").with_(duration=1.0, seed=2), robot=robot)


@pytest.mark.parametrize("bandwidth", [8.0, 0.0], ids=["tracked", "untracked"])
def test_noise_and_transient_bound_the_residual_error(standing, bandwidth) -> None:  # type: ignore[no-untyped-def]
    """The estimated-base noise model (tracked: covariance + measured random walk; untracked:
    measured white noise) bounds the contact-free r_ext noise of the Kalman observer
    (predicted std 1-3.5 × the actual: an upper bound), and while the estimator converges
    the error stays inside n_sigma × √(σ² + transient²); nothing is detected after the
    settle floor."""
    robot = robot_named("talos")
    n = robot.n
    log = log_from_dict(standing, robot)
    est_log, est = with_base_state(robot, log, "imu", velocity_bandwidth=bandwidth)
    given = standard_noise(n, 2)
    cov = estimator_covariance(robot, est_log)
    nz = noise_for_base_state(given, est, cov, velocity_bandwidth=bandwidth)
    assert noise_for_base_state(given, {}) is given
    if bandwidth > 0:
        assert np.all(nz.base_linear_velocity_walk > 0)
        # the covariance's velocity std bounds the estimate's actual error (MuJoCo truth)
        np.testing.assert_allclose(nz.base_linear_velocity, cov.velocity_std)
    v_err = est["base_linear_velocity"] - standing["truth_base_linear_velocity"]
    assert np.all(v_err[300:].std(axis=0) < 2.0 * cov.velocity_std)
    assert np.all(cov.velocity_std < 5e-3) and np.all(cov.angular_velocity_std < 3e-3)
    ft = list(est_log.ft_frames)
    mn = momentum_noise(robot, est_log.state(0), nz, ft, est_log.ft_force[0], est_log.ft_moment[0])
    kal = KalmanResidualObserver.from_noise(robot, 1e-3, mn, ft_frames=ft, torque_hold="previous")
    L = est_log
    R, _ = run_kalman_observer(
        kal, L.time, L.q, L.dq, L.base_quaternion, L.base_angular_velocity,
        L.base_linear_velocity, L.tau_motor, L.ft_force, L.ft_moment,
    )  # fmt: skip
    truth = np.hstack(
        [
            standing["truth_tau_int"],
            standing["truth_ext_moment_base"],
            standing["truth_ext_force_base"],
        ]
    )
    err = R - truth
    sigma = observer_noise_std(kal, mn)
    late = err[600:, n:]
    ratio = sigma[n:] / late.std(axis=0)
    assert np.all((ratio > 1.0) & (ratio < 3.5)), ratio
    tr = base_state_transient(robot, cov, observer_noise_std(kal, mn, 15))
    assert tr.shape[1] == n + 6 and 100 < tr.shape[0] <= 1500
    assert np.all(tr[:, :n] == 0) and tr[100, -1] > 3 * tr[-1, -1] > 0
    # the moment channels: the bias force acts at the CoM (Pinocchio's, in F0)
    import pinocchio as pin

    from contact_residuals.dynamics.spatial import quaternion_to_rotation

    pm = robot.pinocchio_model
    q_pin, _ = robot.pinocchio_configuration(est_log.state(0))
    c_world = pin.centerOfMass(pm, pm.createData(), q_pin)
    R0 = quaternion_to_rotation(est_log.base_quaternion[0])
    c = R0.T @ (c_world - est_log.base_position[0])
    cx = np.array([[0, -c[2], c[1]], [c[2], 0, -c[0]], [-c[1], c[0], 0]])
    np.testing.assert_allclose(
        tr[:, n : n + 3], np.sqrt(tr[:, n + 3 :] ** 2 @ (cx**2).T), rtol=1e-6, atol=1e-9
    )
    assert tr[100, n] > 0.05 * tr[100, -1]  # Talos' CoM is ≈ 0.1 m above F0's origin
    k = np.arange(100, tr.shape[0])
    bound = 6.0 * np.sqrt(sigma[n:] ** 2 + tr[k, n:] ** 2)
    assert np.all(np.abs(err[k, n:]) < bound)
    # detection: nothing on the contact-free log after the settle floor; without the
    # transient model (a given base state's thresholds on the same residuals) the
    # estimator's convergence is flagged
    s15 = observer_noise_std(kal, mn, 15)
    flags, det = detect(
        robot, est_log, R, s15, cov, settle=BASE_STATE_SETTLE_S, velocity_bandwidth=bandwidth
    )
    assert not flags.any() and det.config.ignore_first == 0
    raw, _ = detect(robot, est_log, R, s15, None, settle=BASE_STATE_SETTLE_S)
    assert raw.any()


def test_tracker_lag_matches_its_frequency_response(standing) -> None:  # type: ignore[no-untyped-def]
    """base_tracker_lag on a base swaying at 4 Hz (v0_y = A sin ωt): the steady amplitude of
    each r_ext channel is |I0c[:, v_y]| A ω³ / (ω² + w²) × the low-pass (1 + (ω / c w)²)⁻¹
    (the critically damped tracker's error s²/(s + w)², differentiated; continuous-time
    formula, × (1 − 2 w dt) for the discrete tracker's corrected output, against the discrete
    filters, and Pinocchio's CRBA for I0c)."""
    import dataclasses

    import pinocchio as pin

    from contact_residuals.dynamics.spatial import matrix_from_pinocchio_order

    robot = robot_named("talos")
    est_log, _ = with_base_state(robot, log_from_dict(standing, robot), "imu")
    t = est_log.time
    A, om = 0.01, 2.0 * np.pi * 4.0
    nu_v = np.zeros((t.size, 3))
    nu_v[:, 1] = A * np.sin(om * t)
    sway = dataclasses.replace(
        est_log, base_angular_velocity=np.zeros((t.size, 3)), base_linear_velocity=nu_v
    )
    lag = base_tracker_lag(robot, sway, smoothing=1)
    w = 2.0 * np.pi * 8.0
    gain = A * om**3 / (om**2 + w**2) / (1.0 + (om / (LAG_LOWPASS * w)) ** 2)
    gain *= 1.0 - 2.0 * w * 1e-3  # the discrete tracker's output is after its correction
    # I0c from Pinocchio's CRBA at the first sample (the free-flyer block, in F0)
    pm = robot.pinocchio_model
    q, _ = robot.pinocchio_configuration(est_log.state(0))
    M = pin.crba(pm, pm.createData(), q)
    I0c = matrix_from_pinocchio_order(np.triu(M) + np.triu(M, 1).T)[:6, :6]
    expected = np.abs(I0c[:, 4]) * gain
    amp = lag[t > t[-1] - 0.5].max(axis=0)
    np.testing.assert_allclose(amp, expected, rtol=0.05, atol=1e-3 * expected.max())


def test_untracked_estimate_noise_model(standing) -> None:  # type: ignore[no-untyped-def]
    """Without the output tracker (what a Kalman observer gets) ν0 is the filter's own, with
    the gyro's white noise; its noise model is white at the level measured from the estimate
    (≥ the covariance's std), no random walk, and bounds the actual error (MuJoCo truth)."""
    robot = robot_named("talos")
    log = log_from_dict(standing, robot)
    assert tracker_bandwidth_for("first-order") > 0.0
    assert tracker_bandwidth_for("kalman") == tracker_bandwidth_for("kalman-steady") == 0.0
    tracked_log, tracked = with_base_state(robot, log, "imu")
    raw_log, raw = with_base_state(robot, log, "imu", velocity_bandwidth=0.0)
    # the same filter: orientation and position equal, ω0 noisier untracked
    np.testing.assert_allclose(raw["base_quaternion"], tracked["base_quaternion"], atol=1e-12)
    w_true = standing["truth_base_angular_velocity"][300:]
    err_raw = (raw["base_angular_velocity"][300:] - w_true).std(axis=0)
    err_tracked = (tracked["base_angular_velocity"][300:] - w_true).std(axis=0)
    assert np.all(err_raw > 1.5 * err_tracked), (err_raw, err_tracked)
    cov = estimator_covariance(robot, raw_log)
    nz = noise_for_base_state(standard_noise(robot.n, 2), raw, cov, velocity_bandwidth=0.0)
    assert np.all(nz.base_angular_velocity_walk == 0) and np.all(nz.base_linear_velocity_walk == 0)
    np.testing.assert_allclose(
        nz.base_angular_velocity,
        np.hypot(robust_sigma(raw["base_angular_velocity"]), cov.angular_velocity_std),
    )
    assert np.all(nz.base_angular_velocity >= cov.angular_velocity_std)
    assert np.all(err_raw < 1.5 * nz.base_angular_velocity) and np.all(
        err_raw > 0.5 * nz.base_angular_velocity
    ), (err_raw, nz.base_angular_velocity)
    v_err = (raw["base_linear_velocity"] - standing["truth_base_linear_velocity"])[300:]
    assert np.all(v_err.std(axis=0) < 2.0 * nz.base_linear_velocity)


@pytest.mark.parametrize(
    "name, link, force",
    [("talos", "torso_2_link", (-40.0, 8.0, 0.0)), ("g1", "torso_link", (-12.0, 3.0, 0.0))],
)
def test_kalman_on_an_estimated_base_state(name: str, link: str, force: tuple) -> None:  # type: ignore[type-arg]
    """``estimate --noise standard`` on an IMU-only log of a pushed robot (step 1.0-1.8 s,
    then it sways; seed 7): the Kalman observer gets the untracked estimate
    (``base_state_tracker_hz`` 0) and its r_ext errors vs the MuJoCo truth stay near those
    with the given standard-noise base state (force ≤ 1.15 ×, moment ≤ 1.5 ×; measured on
    seeds 3-6: force 0.87-1.02 ×, moment 1.02-1.36 ×); the tracked estimate (what the
    first-order observer gets) would raise the force error by ≥ 1.2 × (its lag when the
    base accelerates; measured 1.3-1.7 ×)."""
    import dataclasses
    import json

    robot = robot_named(name)
    sc = load_scenario(f"{name}-imu-push")
    push = ForceSpec(
        link,
        np.array([0.0, 0.0, 0.2]),
        ForceProfile("step", np.array(force), np.zeros(3), t0=1.0, stop=1.8),
    )
    imu = dataclasses.replace(sc.imu, base_state=True)  # also the given base state
    raw = simulate(sc.with_(duration=3.0, seed=7, forces=(push,), imu=imu), robot=robot)
    log = log_from_dict(raw, robot)
    sel = raw["time"] >= 0.3

    def errors(r: dict[str, np.ndarray]) -> np.ndarray:
        return np.array(
            [
                np.sqrt(np.mean(np.sum((r[k] - raw[t])[sel] ** 2, axis=1)))
                for k, t in (
                    ("r_ext_force", "truth_ext_force_base"),
                    ("r_ext_moment", "truth_ext_moment_base"),
                )
            ]
        )

    kw = dict(classical=False, noise="standard")
    given = estimation.estimate_log(robot, log, base_state="given", **kw)
    est = estimation.estimate_log(robot, log, base_state="imu", **kw)
    assert json.loads(str(est["metadata"]))["base_state_tracker_hz"] == 0.0
    assert json.loads(str(est["metadata"]))["observer"] == "kalman"
    e_given, e_est = errors(given), errors(est)
    assert e_est[0] < 1.15 * e_given[0] and e_est[1] < 1.5 * e_given[1], (e_est, e_given)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(estimation, "tracker_bandwidth_for", lambda kind: 8.0)
        tracked = estimation.estimate_log(robot, log, base_state="imu", **kw)
    assert json.loads(str(tracked["metadata"]))["base_state_tracker_hz"] == 8.0
    assert errors(tracked)[0] > 1.2 * e_est[0], (errors(tracked), e_est)


def test_untracked_detection_keeps_the_motion_term(standing) -> None:  # type: ignore[no-untyped-def]
    """With the untracked estimate (the Kalman observers') the r_ext on-thresholds still
    follow the 8 Hz tracker's lag term while the base accelerates (a bound on the estimate's
    own error in the sway after a release): on a base swaying at 4 Hz they are raised as for
    the tracked estimate, on a still one they are not."""
    import dataclasses

    robot = robot_named("talos")
    n = robot.n
    est_log, _ = with_base_state(robot, log_from_dict(standing, robot), "imu", 0.0)
    t = est_log.time
    still = dataclasses.replace(
        est_log,
        base_angular_velocity=np.zeros((t.size, 3)),
        base_linear_velocity=np.zeros((t.size, 3)),
    )
    nu_v = np.zeros((t.size, 3))
    nu_v[:, 1] = 0.01 * np.sin(2.0 * np.pi * 4.0 * t)
    sway = dataclasses.replace(still, base_linear_velocity=nu_v)
    cov = estimator_covariance(robot, est_log)
    sigma = np.full(n + 6, 0.2)
    R = np.zeros((t.size, n + 6))
    R[:, n:] = 1.0
    late = t > t[-1] - 0.3
    z = {}
    for name, lg, bw in (("still", still, 0.0), ("sway", sway, 0.0), ("tracked", sway, 8.0)):
        _, det = detect(robot, lg, R, sigma, cov, BASE_STATE_SETTLE_S, velocity_bandwidth=bw)
        z[name] = det.normalized(R)[late][:, n:].min(axis=0)
    assert np.all(z["sway"][[3, 4, 5]] <= z["tracked"][[3, 4, 5]] * (1 + 1e-12))
    assert np.all(z["sway"][[3, 4, 5]] >= z["tracked"][[3, 4, 5]] * (1 - 1e-12))
    assert z["sway"][4] < 0.7 * z["still"][4], (z["sway"], z["still"])


@pytest.mark.parametrize("observer", ["kalman", "first-order"])
def test_a_short_imu_only_log_is_estimated(standing, observer: str) -> None:  # type: ignore[no-untyped-def]
    """A log of 6 samples without base state, with ``--noise standard``: the estimate's own
    noise level cannot be measured from 6 samples (robust_sigma needs 8), so the estimator's
    covariance alone sets it (was an error naming a "noise estimation" the user never asked
    for); without the covariance the error names the estimated base state."""
    robot = robot_named("talos")
    short = {k: (v[:6] if isinstance(v, np.ndarray) and v.ndim and len(v) == 1000 else v)
             for k, v in standing.items()}  # fmt: skip
    log = log_from_dict(short, robot)
    out = estimation.estimate_log(
        robot, log, noise="standard", observer=observer, base_state="imu", localize=True
    )
    assert out["r_ext_force"].shape == (6, 3) and np.all(np.isfinite(out["r_ext_force"]))
    est_log, est = with_base_state(robot, log, "imu", 0.0)
    cov = estimator_covariance(robot, est_log)
    nz = noise_for_base_state(standard_noise(robot.n, 2), est, cov, 0.0)
    np.testing.assert_allclose(nz.base_angular_velocity, cov.angular_velocity_std)
    from contact_residuals.errors import ContactResidualsError

    with pytest.raises(ContactResidualsError, match="6 samples"):
        noise_for_base_state(standard_noise(robot.n, 2), est, None, 0.0)
