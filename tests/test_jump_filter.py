"""Three-state momentum filter with GLR jumps: Riccati, GLR estimate, tracking of steps and
ramps on synthetic momenta, against independent references (scipy, brute-force fits)."""

from __future__ import annotations

import numpy as np
import pytest

from contact_residuals.errors import ContactResidualsError
from contact_residuals.observers.jump_filter import (
    JumpFilterDesign,
    glr_statistics,
    jump_filter_step,
    residual_responses,
    steady_state,
)
from contact_residuals.observers.kalman import residual_noise_std
from contact_residuals.observers.noise import MomentumNoise

DT = 1e-3


def _design(m: int = 3, threshold: float = 200.0, **kw: object) -> JumpFilterDesign:
    sp = np.geomspace(0.002, 0.09, m)  # joint-like to base-velocity-like momentum noise
    su = np.full(m, 0.05)
    qs = np.linspace(1e-2, 1.0, m)
    kw.setdefault("transient", 5.0)
    kw.setdefault("jump_std", np.full(m, 30.0))
    return JumpFilterDesign(sp, su, np.zeros(m), qs, DT, 40, threshold, 9.0, **kw)  # type: ignore[arg-type]


def _run(design: JumpFilterDesign, y: np.ndarray, u: np.ndarray | None = None) -> tuple:  # type: ignore[type-arg]
    """Streams y (T, m) through the kernels; returns d̂ (T, m), the arrays and jump samples."""
    jst, sig, ring, tot, misc = design.kernel_arrays()
    T, m = y.shape
    u = np.zeros_like(y) if u is None else u
    d = np.zeros((T, m))
    jumps = []
    for k in range(T):
        before = misc[4]
        jump_filter_step(jst, sig, ring, tot, misc, y[k], u[k], DT, k == 0)
        if misc[4] > before:
            jumps.append(k)
        d[k] = jst[1]
    return d, (jst, sig, ring, tot, misc), jumps


def _momentum(d: np.ndarray) -> np.ndarray:
    """p_k = p_k−1 + dt d_k−1 (the filter's model without input), p_0 = 0."""
    p = np.zeros_like(d)
    p[1:] = DT * np.cumsum(d[:-1], axis=0)
    return p


def test_steady_state_matches_scipy_dare() -> None:
    import scipy.linalg

    rng = np.random.default_rng(3)
    m = 6
    sp = 10.0 ** rng.uniform(-4, -1, m)
    su = 10.0 ** rng.uniform(-3, 0, m)
    qd = 10.0 ** rng.uniform(-6, 0, m)
    qs = 10.0 ** rng.uniform(-4, 3, m)
    P, L, S = steady_state(sp, su, qd, qs, DT)
    A = np.array([[1.0, DT, DT * DT / 2], [0.0, 1.0, DT], [0.0, 0.0, 1.0]])
    C = np.array([[1.0, 0.0, 0.0]])
    for c in range(m):
        Q = np.diag([(DT * su[c]) ** 2, qd[c], qs[c]])
        ref = scipy.linalg.solve_discrete_are(A.T, C.T, Q, np.array([[sp[c] ** 2]]))
        np.testing.assert_allclose(P[c], ref, rtol=1e-6, atol=1e-14)
        np.testing.assert_allclose(L[c], ref[:, 0] / (ref[0, 0] + sp[c] ** 2), rtol=1e-6)
        assert S[c] == pytest.approx(ref[0, 0] + sp[c] ** 2, rel=1e-6)


def test_glr_estimate_equals_brute_force_fit() -> None:
    """The kernel's ring (a / b per candidate onset) is the least-squares jump: the ν that
    minimizes the filter's normalized innovations when the jump's momentum is removed."""
    des = _design(m=2, threshold=1e12)  # never corrects: the statistics only
    rng = np.random.default_rng(0)
    T, theta, nu = 300, 280, np.array([4.0, -7.0])
    dtrue = np.zeros((T, 2))
    dtrue[theta - 1 :] = nu  # first effect on p at sample theta
    y = _momentum(dtrue) + rng.normal(0, 1, (T, 2)) * des.sigma_p
    _, (jst, sig, ring, tot, misc), _ = _run(des, y)
    W = des.window
    head = (T - 1) % W
    for c in range(2):
        for age in (0, 3, 10, 19):
            onset = T - 1 - age
            ramp = DT * np.clip(np.arange(T) - onset + 1, 0, None)

            def innovations(v: float, c: int = c, ramp: np.ndarray = ramp) -> np.ndarray:
                x, e = np.array([y[0, c], 0.0, 0.0]), np.zeros(T)
                A = np.array([[1.0, DT, DT * DT / 2], [0.0, 1.0, DT], [0.0, 0.0, 1.0]])
                for k in range(1, T):
                    pred = A @ x
                    e[k] = y[k, c] - v * ramp[k] - pred[0]
                    x = pred + des.L[c] * e[k]
                return e

            J = [float((innovations(v)[onset:] ** 2).sum()) for v in (-1.0, 0.0, 1.0)]
            nu_bf = (J[0] - J[2]) / (2.0 * (J[0] - 2.0 * J[1] + J[2]))
            a = ring[c, (head - age) % W]
            b = sig[1, c, age]
            assert a / b == pytest.approx(nu_bf, rel=1e-6, abs=1e-9)
            # the reference formula on the innovations (shares no kernel code)
            e = innovations(0.0)
            nu_ref, _ = glr_statistics(e[onset:], des.g[c], float(des.S[c]))
            assert nu_ref[age] == pytest.approx(nu_bf, rel=1e-6, abs=1e-9)
        assert abs(a / b - nu[c]) < 6.0 / np.sqrt(b) + 0.5  # near the true jump


def test_steps_ramps_and_release_tracked_with_predicted_error() -> None:
    des = _design(m=4)
    rng = np.random.default_rng(1)
    T = 4000
    t = np.arange(T) * DT
    dtrue = np.zeros((T, 4))
    dtrue[(t >= 0.5) & (t < 2.0)] = [5.0, -15.0, 10.0, 30.0]  # a step held 1.5 s, released
    dtrue[:, 1] += np.where(t > 2.5, 10.0 * (t - 2.5), 0.0)  # a ramp on channel 1
    y = _momentum(dtrue) + rng.normal(0, 1, (T, 4)) * des.sigma_p
    d, _, jumps = _run(des, y)
    # the onset and the release are declared within a few ms, with no false jump before
    assert min(jumps) >= 500 and min(jumps) < 510
    assert any(2000 <= k < 2015 for k in jumps)
    assert not [k for k in jumps if k < 500]
    # steady error after the correction: the propagated noise (and no lag on the step)
    sd = residual_noise_std(des.L[:, 0], des.L[:, 1], _noise(des), DT, L3=des.L[:, 2])
    hold = (t > 0.8) & (t < 2.0)
    err = d[hold] - dtrue[hold]
    assert np.all(np.abs(err.mean(axis=0)) < 3.0 * sd / np.sqrt(20.0))
    np.testing.assert_allclose(err.std(axis=0), sd, rtol=0.3)
    # no lag: from 10 ms after the onset the error is the noise (≤ 3 × its steady level),
    # where a first-order filter at K = 50 still lags by e^{−0.5} = 61 % of the step
    after = (t >= 0.51) & (t < 0.7)
    rms = np.sqrt(((d[after] - dtrue[after]) ** 2).mean(axis=0))
    assert np.all(rms < 3.0 * sd), (rms, sd)
    # type-2 tracking: no steady lag on the ramp
    ramp = t > 3.0
    assert abs((d[ramp, 1] - dtrue[ramp, 1]).mean()) < 3.0 * sd[1] / np.sqrt(20.0) + 0.05


def _noise(des: JumpFilterDesign) -> MomentumNoise:
    m = des.sigma_p.shape[0]
    return MomentumNoise(des.sigma_p, np.zeros(m), np.ones(m))


def test_no_jump_on_noise_and_propagated_noise() -> None:
    des = _design(m=4)
    rng = np.random.default_rng(2)
    T = 20000
    u = rng.normal(0, 1, (T, 4)) * des.sigma_u
    p = np.zeros((T, 4))
    p[1:] = DT * np.cumsum(u[1:], axis=0)  # true momentum driven by the (known) input
    u_meas = u + rng.normal(0, 1, (T, 4)) * des.sigma_u  # input noise
    y = p + rng.normal(0, 1, (T, 4)) * des.sigma_p
    d, (_, _, _, _, misc), jumps = _run(des, y, u_meas)
    assert jumps == [] and misc[4] == 0
    noise = MomentumNoise(des.sigma_p, des.sigma_u, np.ones(4))
    sd = residual_noise_std(des.L[:, 0], des.L[:, 1], noise, DT, L3=des.L[:, 2])
    np.testing.assert_allclose(d[1000:].std(axis=0), sd, rtol=0.15)
    # the moving average the detector applies: against the smoothed measured noise
    hy, _ = residual_responses(des.L, DT, 4000, smoothing=15)
    sd15 = np.sqrt((hy**2).sum(axis=0) * des.sigma_p**2 + 0.0)
    assert np.all(sd15 < sd)


def test_design_errors() -> None:
    with pytest.raises(ContactResidualsError, match="GLR window"):
        JumpFilterDesign(np.ones(1), np.ones(1), np.zeros(1), np.ones(1), DT, 0, 1.0, 1.0)


def test_log_starting_in_contact_converges_like_least_squares() -> None:
    """A disturbance present from the first sample: with the start prior (V on d̂) the
    time-varying filter converges as the least-squares slope of the momentum, not at the
    steady bandwidth (without the prior it lags more after 50 ms)."""
    rng = np.random.default_rng(4)
    T = 300
    dtrue = np.zeros((T, 4))
    dtrue[:] = [5.0, -15.0, 10.0, 30.0]
    y = _momentum(dtrue) + rng.normal(0, 1, (T, 4)) * np.geomspace(0.002, 0.09, 4)
    with_prior, _, _ = _run(_design(m=4, start_prior=1.0), y)
    without, _, _ = _run(_design(m=4, start_prior=0.0, threshold=1e12), y)
    k = 50
    # least-squares slope of p over the first k + 1 samples (independent reference)
    tk = np.arange(k + 1) * DT
    ls = np.polyfit(tk, y[: k + 1], 1)[0]
    err_prior = np.abs(with_prior[k] - dtrue[k])
    assert np.all(err_prior < np.abs(ls - dtrue[k]) + 0.05 * np.abs(dtrue[k]) + 0.1)
    assert np.linalg.norm(err_prior) < 0.5 * np.linalg.norm(without[k] - dtrue[k])


def test_kalman_observer_kinds(talos) -> None:  # type: ignore[no-untyped-def]
    from contact_residuals.observers.kalman import KalmanResidualObserver, make_observer
    from contact_residuals.observers.noise import standard_noise

    noise = standard_noise(talos.n, 0)
    jump = make_observer("kalman", talos, DT, noise=noise)
    steady = make_observer("kalman-steady", talos, DT, noise=noise)
    assert isinstance(jump, KalmanResidualObserver) and jump.jumps is not None
    assert isinstance(steady, KalmanResidualObserver) and steady.jumps is None
    assert np.all(jump.L3 > 0) and np.all(steady.L3 == 0)
    with pytest.raises(ContactResidualsError, match="model must be"):
        KalmanResidualObserver.from_noise(talos, DT, noise, model="other")


def test_glr_detection_threshold_is_the_union_bound_quantile() -> None:
    """h = the χ²₁ quantile at false_alarm / (channels · window) (scipy), so that the
    largest of channels × window χ²₁ statistics passes it with at most that probability:
    Monte Carlo on independent ones (the bound is near-exact then)."""
    from scipy.stats import chi2

    from contact_residuals.observers.jump_filter import glr_detection_threshold

    h = glr_detection_threshold(38, window=40, false_alarm=1e-7)
    assert h == pytest.approx(chi2.isf(1e-7 / (38 * 40), 1), rel=1e-9)
    rng = np.random.default_rng(5)
    m, W, alpha = 6, 5, 3e-3
    hm = glr_detection_threshold(m, window=W, false_alarm=alpha)
    mx = rng.chisquare(1, (400_000, m * W)).max(axis=1)
    p = float(np.mean(mx > hm))
    assert 0.85 * alpha < p <= 1.1 * alpha, (p, alpha)
    assert glr_detection_threshold(76) > h
    assert glr_detection_threshold(38, window=80) > glr_detection_threshold(38)
    with pytest.raises(ContactResidualsError, match="false_alarm"):
        glr_detection_threshold(12, false_alarm=0.0)


def test_glr_evidence_equals_reference_statistics() -> None:
    """misc[9] is max over the channels and candidate onsets of l_c(θ) (when it passes κ,
    else 0) and J_N the level d̂ + ε_d ν̂ (posterior) of the channels with l_c ≥ κ at that
    candidate, from the reference GLR on the steady filter's innovations (shares no kernel
    code)."""
    from contact_residuals.observers.jump_filter import J_N

    m = 3
    des = _design(m=m, threshold=1e12)  # never corrects: the filter stays steady
    rng = np.random.default_rng(7)
    T, theta = 400, 370
    dtrue = np.zeros((T, m))
    dtrue[theta - 1 :] = [3.0, -6.0, 0.0]
    y = _momentum(dtrue) + rng.normal(0, 1, (T, m)) * des.sigma_p
    jst, sig, ring, tot, misc = des.kernel_arrays()
    A = np.array([[1.0, DT, DT * DT / 2], [0.0, 1.0, DT], [0.0, 0.0, 1.0]])
    x = np.column_stack([y[0], np.zeros(m), np.zeros(m)])
    e = np.zeros((T, m))
    W, kappa = des.window, des.kappa
    checked = 0
    for k in range(T):
        jump_filter_step(jst, sig, ring, tot, misc, y[k], np.zeros(m), DT, k == 0)
        if k:
            pred = x @ A.T
            e[k] = y[k] - pred[:, 0]
            x = pred + des.L * e[k][:, None]
        np.testing.assert_allclose(jst[1], x[:, 1], rtol=1e-9, atol=1e-9)
        if k < W + 2 or (k % 7 and k < theta - 5):  # every sample around the step
            continue
        nus = np.zeros((m, W))
        ls = np.zeros((m, W))
        for c in range(m):
            nus[c], ls[c] = glr_statistics(e[k - W + 1 : k + 1, c], des.g[c], float(des.S[c]))
        best = int(np.argmax(ls.max(axis=0)))
        level = x[:, 1].copy()
        if ls[:, best].max() <= kappa:  # reported above κ only (no channel passes it)
            assert misc[9] == 0.0 and misc[10] == -1
            np.testing.assert_allclose(jst[J_N], level, rtol=1e-7, atol=1e-9)
            continue
        assert misc[9] == pytest.approx(ls[:, best].max(), rel=1e-7, abs=1e-9)
        assert misc[10] == best
        b = np.cumsum(des.g**2, axis=1)[:, best] / des.S
        post = nus[:, best] * b / (b + 1.0 / des.jump_variance)
        on = ls[:, best] >= kappa
        level[on] += des.eps[on, 1, best] * post[on]
        np.testing.assert_allclose(jst[J_N], level, rtol=1e-7, atol=1e-9)
        checked += 1
    assert checked > 15, checked
    assert misc[9] > 100.0  # the step is seen


def test_glr_detection_false_alarms_under_the_noise_model() -> None:
    """White measurement and input noise as the design assumes: the statistic passes the
    threshold of a per-sample rate α on fewer than α·T samples (union bound: conservative),
    and passes a much looser one."""
    from contact_residuals.observers.jump_filter import glr_detection_threshold

    m = 4
    des = _design(m=m, threshold=1e12)
    rng = np.random.default_rng(11)
    T, alpha = 60_000, 1e-3
    u = rng.normal(0, 1, (T, m)) * des.sigma_u
    p = np.zeros((T, m))
    p[1:] = DT * np.cumsum(u[1:], axis=0)
    u_meas = u + rng.normal(0, 1, (T, m)) * des.sigma_u
    y = p + rng.normal(0, 1, (T, m)) * des.sigma_p
    jst, sig, ring, tot, misc = des.kernel_arrays()
    stat = np.zeros(T)
    for k in range(T):
        jump_filter_step(jst, sig, ring, tot, misc, y[k], u_meas[k], DT, k == 0)
        stat[k] = misc[9]
    h = glr_detection_threshold(m, des.window, alpha)
    count = int(np.sum(stat[100:] > h))
    assert count <= alpha * T, count
    assert np.sum(stat[100:] > glr_detection_threshold(m, des.window, 0.5)) > 0


def test_gaps_declare_no_jump_and_raise_no_evidence() -> None:
    """Lost samples and stalls (steps of 2-30 periods) on a jump-free momentum: no jump
    declared, the detection statistic within its noise-model rate, and a step after the gaps
    still declared and tracked (the steady gains and signatures are the design period's; a
    gap steps the covariance in time and restarts the candidates)."""
    from contact_residuals.observers.jump_filter import glr_detection_threshold

    m = 4
    des = _design(m=m)
    rng = np.random.default_rng(13)
    T = 30_000
    t = np.arange(T) * DT
    keep = rng.random(T) > 0.02
    for s in rng.integers(100, T - 100, 60):
        keep[s : s + rng.integers(2, 31)] = False
    keep[0] = True
    dtrue = np.where((t >= 25.0)[:, None], np.array([5.0, -15.0, 10.0, 30.0]), 0.0)
    u = rng.normal(0, 1, (T, m)) * des.sigma_u
    p = np.zeros((T, m))
    p[1:] = DT * np.cumsum(u[:-1] + dtrue[:-1], axis=0)
    idx = np.flatnonzero(keep)
    y = p[idx] + rng.normal(0, 1, (idx.size, m)) * des.sigma_p
    # the input the filter integrates over a step: the mean over it (as a held input would be
    # for a smooth signal), plus measurement noise
    u_meas = np.zeros((idx.size, m))
    for i in range(1, idx.size):
        u_meas[i] = u[idx[i - 1] : idx[i]].mean(axis=0)
    u_meas += rng.normal(0, 1, u_meas.shape) * des.sigma_u
    jst, sig, ring, tot, misc = des.kernel_arrays()
    stat, d = np.zeros(idx.size), np.zeros((idx.size, m))
    jumps = []
    for i in range(idx.size):
        dt = DT if i == 0 else (idx[i] - idx[i - 1]) * DT
        before = misc[4]
        jump_filter_step(jst, sig, ring, tot, misc, y[i], u_meas[i], dt, i == 0)
        if misc[4] > before:
            jumps.append(float(t[idx[i]]))
        stat[i], d[i] = misc[9], jst[1]
    assert jumps and min(jumps) >= 25.0 and min(jumps) < 25.02, jumps[:3]
    quiet = t[idx] < 25.0
    h = glr_detection_threshold(m, des.window, 1e-3)
    assert int(np.sum(stat[quiet][100:] > h)) <= 1e-3 * quiet.sum()
    late = t[idx] > 25.5
    np.testing.assert_allclose(d[late].mean(axis=0), [5.0, -15.0, 10.0, 30.0], atol=1.0)
