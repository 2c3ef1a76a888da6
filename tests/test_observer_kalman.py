"""Kalman momentum observer: first-order limit, MuJoCo truth, noise, batch == streaming."""

from __future__ import annotations

import numpy as np
import pytest
from noise_helpers import noisy, observer_args, push_log, truth_residuals

import contact_residuals as cr
from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.log import log_from_dict
from contact_residuals.observers.batch import run_observers
from contact_residuals.observers.kalman import (
    KalmanResidualObserver,
    first_order_as_kalman,
    make_observer,
    observer_noise_std,
    run_kalman_observer,
)
from contact_residuals.observers.noise import momentum_noise, standard_noise


def _kalman(robot: cr.RobotModel, log: dict, **kw) -> KalmanResidualObserver:  # type: ignore[type-arg]
    lg = log_from_dict(log, robot)
    ft = list(lg.ft_frames)
    mn = momentum_noise(
        robot, lg.state(0), standard_noise(robot.n, len(ft)), ft, lg.ft_force[0], lg.ft_moment[0]
    )
    return KalmanResidualObserver.from_noise(
        robot, 1e-3, mn, ft_frames=ft, torque_hold="previous", **kw
    )


def test_first_order_gains_reproduce_the_first_order_residual(talos) -> None:  # type: ignore[no-untyped-def]
    log = noisy(push_log("talos", t0=0.3, duration=0.8), seed=1)
    ft = [str(f) for f in log["ft_frames"]]
    K = np.concatenate([np.linspace(20, 80, talos.n), [30, 30, 30, 60, 60, 60]])
    L1, L2 = first_order_as_kalman(K, 1e-3, talos.n + 6)
    kal = KalmanResidualObserver(talos, 1e-3, L1, L2, ft_frames=ft, torque_hold="previous")
    fo = cr.ResidualObserver(
        talos, 1e-3, K[: talos.n], K[talos.n :], ft_frames=ft, torque_hold="previous"
    )
    Rk, R1 = run_kalman_observer(kal, *observer_args(log))
    Rf = run_observers(fo, *observer_args(log))
    np.testing.assert_allclose(Rk, Rf, atol=1e-9 * max(1.0, np.abs(Rf).max()))
    assert np.abs(R1).max() > 0  # the first-order residual computed alongside
    # streaming equals batch
    lg = log_from_dict(log, talos)
    kal.reset()
    for k in range(0, 400):
        out = kal.update(
            lg.state(k), lg.tau_motor[k], (lg.ft_force[k], lg.ft_moment[k]), lg.time[k]
        )
    np.testing.assert_allclose(out.r_int, Rk[399, : talos.n], atol=1e-12)
    np.testing.assert_allclose(out.r_ext, Rk[399, talos.n :], atol=1e-12)


@pytest.mark.parametrize(
    ("robot_name", "link"), [("talos", "arm_right_4_link"), ("g1", "right_shoulder_pitch_link")]
)
def test_noise_free_kalman_tracks_mujoco_truth(robot_name: str, link: str) -> None:
    from conftest import robot_named

    robot = robot_named(robot_name)
    log = push_log(robot_name, t0=0.3, duration=1.0, link=link)
    kal = _kalman(robot, log)
    Rk, _ = run_kalman_observer(kal, *observer_args(log))
    truth = truth_residuals(log)
    t = log["time"]
    settled = t > 0.3 + 0.25
    n = robot.n
    for a, b in ((0, n), (n, n + 3), (n + 3, n + 6)):
        err = np.linalg.norm(Rk[settled, a:b] - truth[settled, a:b])
        assert err <= 0.02 * np.linalg.norm(truth[settled, a:b]) + 1e-3 * np.sqrt(settled.sum())
    quiet = (t > 0.1) & (t < 0.3)
    assert np.abs(Rk[quiet, n + 3 :]).max() < 0.5


def test_lower_noise_at_lower_lag_than_first_order(talos) -> None:  # type: ignore[no-untyped-def]
    """Standard noise, step push: the Kalman residual's force has far less noise (std of
    noisy − clean) than the first-order one of the same rise time, and beats the first-order
    one at every gain of a grid against the unfiltered truth."""
    clean = push_log("talos", t0=0.3, duration=1.3)
    log = noisy(clean, seed=2)
    ft = [str(f) for f in log["ft_frames"]]
    n = talos.n
    t = log["time"]
    kal = _kalman(talos, log)
    Rk, _ = run_kalman_observer(kal, *observer_args(log))
    Rk0, _ = run_kalman_observer(kal, *observer_args(clean))
    truth = truth_residuals(clean)
    sel = t >= 0.3
    f = slice(n + 3, n + 6)

    def rel(R: np.ndarray) -> float:
        return float(np.linalg.norm(R[sel, f] - truth[sel, f]) / np.linalg.norm(truth[sel, f]))

    def rise(R: np.ndarray) -> float:  # time to 63 % of the step's force
        fx = R[:, n + 3]
        return float(t[np.argmax((t >= 0.3) & (fx >= 0.63 * truth[-1, n + 3]))] - 0.3)

    # the first-order residual with the same rise time (63 % after 1/K) is much noisier
    K_eq = 1.0 / rise(Rk0)
    fo = cr.ResidualObserver(talos, 1e-3, K_eq, K_eq, ft_frames=ft, torque_hold="previous")
    R1, R1c = run_observers(fo, *observer_args(log)), run_observers(fo, *observer_args(clean))
    assert abs(rise(R1c) - rise(Rk0)) < 0.3 * rise(Rk0) + 2e-3
    assert (Rk - Rk0)[:, f].std() < 0.4 * (R1 - R1c)[:, f].std()
    for K in (10.0, 20.0, 30.0, 50.0, 100.0):
        fo = cr.ResidualObserver(talos, 1e-3, K, K, ft_frames=ft, torque_hold="previous")
        assert rel(Rk) < 0.8 * rel(run_observers(fo, *observer_args(log)))
    # the propagated (steady-state) noise agrees with the measured one before the onset
    # and once the GLR correction at the onset has settled
    assert kal.noise is not None
    assert kal.jumps_declared >= 1
    sd = observer_noise_std(kal, kal.noise)
    meas = (Rk - Rk0)[((t > 0.15) & (t < 0.3)) | (t > 0.8)].std(axis=0)
    np.testing.assert_allclose(meas[n:], sd[n:], rtol=0.35)
    assert np.median(meas[:n] / sd[:n]) == pytest.approx(1.0, rel=0.35)


def test_errors_and_factory(talos) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ContactResidualsError, match="noise model"):
        make_observer("kalman", talos, 1e-3)
    with pytest.raises(ContactResidualsError, match="observer must be"):
        make_observer("second-order", talos, 1e-3)
    with pytest.raises(ContactResidualsError, match="Kalman gain"):
        KalmanResidualObserver(talos, 1e-3, -1.0, 10.0)
    assert isinstance(make_observer("first-order", talos, 1e-3), cr.ResidualObserver)
    kal = KalmanResidualObserver(talos, 1e-3, 0.1, 10.0)
    st = cr.RobotState(np.zeros(talos.n), np.zeros(talos.n), np.array([0, 0, 0, 1.0]),
                       np.zeros(3), np.zeros(3))  # fmt: skip
    kal.update(st, np.zeros(talos.n), t=0.0)
    with pytest.raises(ContactResidualsError, match="increase"):
        kal.update(st, np.zeros(talos.n), t=0.0)
    with pytest.raises(ContactResidualsError, match="joints"):
        kal.update(st, np.zeros(3), t=0.1)
    bad = np.zeros(talos.n)
    bad[0] = np.nan
    with pytest.raises(ContactResidualsError, match="non-finite"):
        kal.update(st, bad, t=0.2)


def test_doubling_riccati_matches_scipy() -> None:
    import scipy.linalg

    from contact_residuals.observers.kalman import filter_riccati

    A = np.array([[1.0, 1e-3], [0.0, 1.0]])
    rng = np.random.default_rng(0)
    Q = np.zeros((5, 2, 2))
    Q[:, 0, 0] = 10.0 ** rng.uniform(-8, -2, 5)
    Q[:, 1, 1] = 10.0 ** rng.uniform(-4, 4, 5)
    P = filter_riccati(A, Q)
    C = np.array([[1.0, 0.0]])
    for c in range(5):
        ref = scipy.linalg.solve_discrete_are(A.T, C.T, Q[c], np.eye(1))
        np.testing.assert_allclose(P[c], ref, rtol=1e-6)


def test_cli_estimate_observer_and_noise(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    import json
    import warnings

    from contact_residuals.cli import main
    from contact_residuals.io.estimate import read_estimate
    from contact_residuals.io.log import write_log

    log = noisy(push_log("talos", t0=0.3, duration=0.8), seed=7)
    lp = tmp_path / "log.npz"
    write_log(lp, log)
    base = ["estimate", str(lp), "--robot", "talos", "--no-classical"]
    for extra, kind, source in (
        (["--noise", "standard"], "kalman", "standard"),
        (["--observer", "kalman"], "kalman", "metadata+estimated"),
        ([], "first-order", "metadata+estimated"),
    ):
        out = tmp_path / f"est_{kind}_{len(extra)}.npz"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the log is noisier than its metadata says
            assert main([*base, "--out", str(out), *extra]) == 0
        meta = json.loads(str(read_estimate(out)["metadata"][()]))
        assert meta["observer"] == kind and meta["noise_model"]["source"] == source
    noise_file = tmp_path / "noise.toml"
    noise_file.write_text("dq = -1\n")
    out = tmp_path / "bad.npz"
    capsys.readouterr()
    assert main([*base, "--out", str(out), "--noise", str(noise_file)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: noise") and not out.exists()


def test_glr_evidence_batch_equals_streaming_and_detects_early(talos) -> None:  # type: ignore[no-untyped-def]
    """The GLR detection evidence of a batch run equals the streaming observer's
    glr_statistic / glr_level; on a standard-noise push the detector with it flags no later
    than without it, and nothing before the push."""
    from contact_residuals.contacts.detection import ContactDetector, DetectorConfig

    log = noisy(push_log("talos", t0=0.4, duration=0.8, force=(0.0, 0.0, 12.0)), seed=3)
    kal = _kalman(talos, log)
    ev: dict = {}  # type: ignore[type-arg]
    Rk, _ = run_kalman_observer(kal, *observer_args(log), evidence=ev)
    assert ev["glr"].shape == (len(log["time"]),) and ev["glr_level"].shape == Rk.shape
    lg = log_from_dict(log, talos)
    kal.reset()
    for k in range(0, 450):
        kal.update(lg.state(k), lg.tau_motor[k], (lg.ft_force[k], lg.ft_moment[k]), lg.time[k])
        if k in (100, 420, 449):
            assert kal.glr_statistic == pytest.approx(ev["glr"][k], rel=1e-9, abs=1e-12)
            np.testing.assert_allclose(kal.glr_level, ev["glr_level"][k], rtol=1e-9, atol=1e-12)
    assert 30.0 < kal.glr_threshold < 60.0
    assert kal.noise is not None
    sigma = observer_noise_std(kal, kal.noise, DetectorConfig().smoothing)
    det = ContactDetector.from_noise(sigma)
    plain = det.run(Rk)
    fast = det.with_jumps(kal.glr_threshold).run(Rk, ev["glr"], ev["glr_level"])
    t = log["time"]
    assert not fast[t < 0.4].any() and not plain[t < 0.4].any()
    assert fast.any() and int(np.argmax(fast)) <= int(np.argmax(plain))
    # the first-order / steady observers have no evidence
    steady = _kalman(talos, log, model="steady")
    ev2: dict = {}  # type: ignore[type-arg]
    run_kalman_observer(steady, *observer_args(log), evidence=ev2)
    assert ev2 == {} and steady.glr_threshold == float("inf") and steady.glr_statistic == 0.0
