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
from contact_residuals.observers.noise import momentum_noise, standard_noise
from contact_residuals.pipeline.estimated_base import (
    BASE_STATE_SETTLE_S,
    LAG_LOWPASS,
    base_state_transient,
    base_tracker_lag,
    detect,
    estimator_covariance,
    noise_for_base_state,
    with_base_state,
)
from contact_residuals.sim import load_scenario, simulate


@pytest.fixture(scope="module")
def standing() -> dict[str, np.ndarray]:
    robot = robot_named("talos")
    return simulate(load_scenario("talos-imu-standing").with_(duration=1.0, seed=2), robot=robot)


def test_noise_and_transient_bound_the_residual_error(standing) -> None:  # type: ignore[no-untyped-def]
    """The estimated-base noise model (covariance + measured random walk) bounds the
    contact-free r_ext noise (predicted std 1-3.5 × the actual: an upper bound), and while the
    estimator converges the error stays inside n_sigma × √(σ² + transient²)."""
    robot = robot_named("talos")
    n = robot.n
    log = log_from_dict(standing, robot)
    est_log, est = with_base_state(robot, log, "imu")
    given = standard_noise(n, 2)
    cov = estimator_covariance(robot, est_log)
    nz = noise_for_base_state(given, est, cov)
    assert noise_for_base_state(given, {}) is given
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
    assert tr.shape[1] == n + 6 and 100 < tr.shape[0] <= 1000
    assert np.all(tr[:, : n + 3] == 0) and tr[100, -1] > 3 * tr[-1, -1] > 0
    k = np.arange(100, tr.shape[0])
    bound = 6.0 * np.sqrt(sigma[n + 3 :] ** 2 + tr[k, n + 3 :] ** 2)
    assert np.all(np.abs(err[k, n + 3 :]) < bound)
    # detection: nothing on the contact-free log after the settle floor; without the
    # transient model (a given base state's thresholds on the same residuals) the
    # estimator's convergence is flagged
    s15 = observer_noise_std(kal, mn, 15)
    flags, det = detect(robot, est_log, R, s15, cov, settle=BASE_STATE_SETTLE_S)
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
