"""RTS smoother of the momentum filter (observers.smoother, .smoother_fit): against a dense
batch solution of the same linear-Gaussian model (conditional Gaussian of all states given
all measurements), the fixed-lag windows against the fixed-interval pass, jumps not smoothed
across, noise std, the two-sided segmentation and the fitted intensities."""

from __future__ import annotations

import numpy as np
import pytest

from contact_residuals.errors import ContactResidualsError
from contact_residuals.observers.jump_filter import JumpFilterDesign, jump_filter_step
from contact_residuals.observers.smoother import (
    FixedLagSmoother,
    SmootherModel,
    rts_smooth,
    smoothed_noise_std,
)
from contact_residuals.observers.smoother_fit import fit_rate, segment

DT = 1e-3


def _model(rng: np.random.Generator, m: int, dt: float = DT) -> SmootherModel:
    sp = 10.0 ** rng.uniform(-3.5, -1.5, m)
    su = 10.0 ** rng.uniform(-2, 0, m)
    qd = np.where(rng.random(m) < 0.5, 0.0, 10.0 ** rng.uniform(-4, -1, m))
    qs = 10.0 ** rng.uniform(-1, 2, m)
    Q = np.vstack([(dt * su) ** 2, qd, qs])
    V = 10.0 ** rng.uniform(0, 3, m)
    P0 = np.zeros((6, m))
    # a random symmetric positive definite start covariance
    for c in range(m):
        G = rng.normal(size=(3, 3)) * np.array([sp[c], 1.0, 10.0])[:, None]
        S = G @ G.T + np.diag([sp[c] ** 2, 1e-2, 1.0])
        P0[:, c] = S[np.triu_indices(3)]
    return SmootherModel(Q, sp**2, V, P0, dt)


def _dense(model: SmootherModel, y: np.ndarray, u: np.ndarray, onsets: list[int], c: int):  # type: ignore[no-untyped-def]
    """E[d_k | y_1..y_T−1] and Var by one conditional Gaussian of the stacked states: the
    warm start's prior x_0 ~ N([y_0, 0, 0], P0), x_k = A x_k−1 + b u_k + w_k, y_k = p_k + v_k."""
    T = y.shape[0]
    dt = model.dt
    A = np.array([[1.0, dt, dt * dt / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    P0 = np.zeros((3, 3))
    P0[np.triu_indices(3)] = model.P0[:, c]
    P0 = P0 + np.triu(P0, 1).T
    jumps = {t - 1 for t in onsets}
    # X = F ξ + mean, ξ = [x_0 − μ0, w_1, ..., w_T−1]
    F = np.zeros((3 * T, 3 * T))
    cov_xi = np.zeros((3 * T, 3 * T))
    mean = np.zeros(3 * T)
    mean[:3] = [y[0, c], 0.0, 0.0]
    cov_xi[:3, :3] = P0
    F[:3, :3] = np.eye(3)
    for k in range(1, T):
        F[3 * k : 3 * k + 3] = A @ F[3 * k - 3 : 3 * k]
        F[3 * k : 3 * k + 3, 3 * k : 3 * k + 3] += np.eye(3)
        mean[3 * k : 3 * k + 3] = A @ mean[3 * k - 3 : 3 * k] + np.array([dt * u[k, c], 0, 0])
        Qk = np.diag(model.Q[:, c]).copy()
        if k in jumps:
            Qk[1, 1] += model.V[c]
        cov_xi[3 * k : 3 * k + 3, 3 * k : 3 * k + 3] = Qk
    Sx = F @ cov_xi @ F.T
    H = np.zeros((T - 1, 3 * T))
    H[np.arange(T - 1), 3 * np.arange(1, T)] = 1.0
    Syy = H @ Sx @ H.T + model.R[c] * np.eye(T - 1)
    gain = np.linalg.solve(Syy, H @ Sx).T
    post = mean + gain @ (y[1:, c] - H @ mean)
    cov = Sx - gain @ H @ Sx
    return post[1::3], np.diag(cov)[1::3]


def _problem(seed: int, T: int, m: int):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    model = _model(rng, m)
    d = np.cumsum(rng.normal(size=(T, m)), axis=0) * 0.3
    d[T // 2 :] += rng.normal(size=m) * 10.0
    y = np.cumsum(d, axis=0) * DT + rng.normal(size=(T, m)) * np.sqrt(model.R)
    u = rng.normal(size=(T, m))
    return model, y, u, [T // 2 + 1, int(rng.integers(2, T))]


@pytest.mark.parametrize("seed", range(4))
def test_rts_equals_dense_conditional_gaussian(seed: int) -> None:
    T, m = 70, 3
    model, y, u, onsets = _problem(seed, T, m)
    d, var = rts_smooth(model, y, u, onsets, variance=True, block=9)
    assert var is not None
    for c in range(m):
        ref, ref_var = _dense(model, y, u, onsets, c)
        scale = np.abs(ref).max() + np.sqrt(ref_var.max())
        np.testing.assert_allclose(d[:, c], ref, rtol=0, atol=1e-7 * scale)
        np.testing.assert_allclose(var[:, c], ref_var, rtol=1e-5, atol=1e-9 * ref_var.max())


def test_block_size_and_start_state() -> None:
    """The recomputed blocks change nothing; a given start state is a measurement update at
    row 0: smoothing rows 1.. from the filtered state of row 0 gives the same as the whole."""
    model, y, u, onsets = _problem(7, 200, 4)
    d1, _ = rts_smooth(model, y, u, onsets, block=200)
    for block in (1, 13, 64):
        d2, _ = rts_smooth(model, y, u, onsets, block=block)
        np.testing.assert_allclose(d2, d1, rtol=0, atol=1e-10 * np.abs(d1).max())
    # the filtered state of sample 0 is the warm start itself
    x0 = np.zeros((3, 4))
    x0[0] = y[0]
    d3, _ = rts_smooth(model, y[1:], u[1:], [t - 1 for t in onsets], start=(x0, model.P0))
    np.testing.assert_allclose(d3, d1[1:], rtol=0, atol=1e-9 * np.abs(d1).max())


def test_fixed_lag_blocks_equal_fixed_interval_on_their_horizon() -> None:
    """Block j of ``lag`` samples is released once the data reach lag after it, smoothed on
    exactly that prefix (the carried-over filter state is the exact one): the fixed-interval
    pass over samples < (j + 2) lag; so any chunking gives the same output, and the flush
    gives the whole log's pass on the rest."""
    model, y, u, onsets = _problem(3, 600, 3)
    lag = 50
    for sizes in ((30, 97, 5, 200, 168, 100), (600,), (1,) * 600):
        fl = FixedLagSmoother(model, lag=lag)
        out, end = [], 0
        for size in sizes:
            a, end = end, end + size
            new = [t for t in onsets if a <= t + 40 < end]
            out.append(fl.push(y[a:end], u[a:end], new, [t + 40 for t in new]))
            assert sum(o.shape[0] for o in out) == max(0, (end // lag - 1) * lag)
        got = np.concatenate(out)
        for j in range(got.shape[0] // lag):
            h = (j + 2) * lag
            ref, _ = rts_smooth(model, y[:h], u[:h], [t for t in onsets if t + 40 < h])
            np.testing.assert_allclose(got[j * lag : (j + 1) * lag], ref[j * lag : (j + 1) * lag],
                                       atol=1e-9)  # fmt: skip
        lo = got.shape[0]
        ref, _ = rts_smooth(model, y, u, onsets)
        np.testing.assert_allclose(fl.flush(), ref[lo:], atol=1e-9)
    with pytest.raises(ContactResidualsError, match="at least 40"):
        FixedLagSmoother(model, lag=10, min_lag=40)


def test_step_is_not_smoothed_across_a_declared_onset() -> None:
    """A step of d with the GLR's onset: the smoothed d is a step (error ≪ the causal
    filter's at the edge); without the onset the smoother blurs it over both sides."""
    rng = np.random.default_rng(1)
    m, T, k0 = 2, 3000, 1500
    sp = np.array([0.002, 0.01])
    des = JumpFilterDesign(sp, np.full(m, 0.05), np.zeros(m), np.array([0.5, 5.0]), DT, 40,
                           200.0, 9.0, transient=5.0, jump_std=np.full(m, 30.0))  # fmt: skip
    d_true = np.zeros((T, m))
    d_true[k0:] = [8.0, -20.0]
    p = np.zeros((T, m))
    p[1:] = DT * np.cumsum(d_true[:-1], axis=0)
    y = p + rng.normal(size=(T, m)) * sp
    jst, sig, ring, tot, misc = des.kernel_arrays()
    causal, onsets = np.zeros((T, m)), []
    for k in range(T):
        before = misc[4]
        jump_filter_step(jst, sig, ring, tot, misc, y[k], np.zeros(m), DT, k == 0)
        if misc[4] > before:
            onsets.append(k - int(misc[5]))
        causal[k] = jst[1]
    assert onsets and abs(onsets[0] - (k0 + 1)) <= 3  # first effect on p at k0 + 1
    model = SmootherModel.from_design(des)
    d, _ = rts_smooth(model, y, np.zeros((T, m)), onsets)
    blur, _ = rts_smooth(model, y, np.zeros((T, m)), [])
    edge = slice(k0 - 100, k0 + 100)
    err = np.sqrt(((d - d_true)[edge] ** 2).mean(axis=0))
    err_c = np.sqrt(((causal - d_true)[edge] ** 2).mean(axis=0))
    err_b = np.sqrt(((blur - d_true)[edge] ** 2).mean(axis=0))
    assert np.all(err < 0.3 * err_c) and np.all(err < 0.3 * err_b)
    whole = np.sqrt(((d - d_true)[100:] ** 2).mean(axis=0))
    assert np.all(whole < 0.5 * np.sqrt(((causal - d_true)[100:] ** 2).mean(axis=0)))


def test_noise_std_matches_monte_carlo() -> None:
    """The propagated std of the smoothed d̂ (two-sided impulse responses) against the
    empirical std of the smoother run on pure noise."""
    rng = np.random.default_rng(5)
    m = 2
    sp, su = np.array([0.003, 0.02]), np.array([0.05, 0.2])
    des = JumpFilterDesign(sp, su, np.zeros(m), np.array([0.2, 3.0]), DT, 40, 200.0, 9.0)
    model = SmootherModel.from_design(des)
    T = 40000
    y = rng.normal(size=(T, m)) * sp
    u = rng.normal(size=(T, m)) * su
    y = y + DT * np.cumsum(u, axis=0)  # the input noise enters p through dt u
    d, _ = rts_smooth(model, y, np.zeros((T, m)))
    emp = d[5000:-5000].std(axis=0)
    np.testing.assert_allclose(smoothed_noise_std(model), emp, rtol=0.08)
    five = np.convolve(d[:, 0], np.ones(5) / 5, mode="valid")[5000:-5000].std()
    assert smoothed_noise_std(model, smoothing=5)[0] == pytest.approx(five, rel=0.08)


def _steps(seed: int, T: int, edges: list[int], levels: np.ndarray, sp: np.ndarray):  # type: ignore[no-untyped-def]
    """Momenta of piecewise-constant d (jumps at ``edges``: d takes level i + 1 from edge i)."""
    rng = np.random.default_rng(seed)
    m = sp.shape[0]
    d = np.zeros((T, m))
    for i, e in enumerate(edges):
        d[e:] = levels[i + 1]
    p = np.zeros((T, m))
    p[1:] = DT * np.cumsum(d[:-1], axis=0)
    return d, p + rng.normal(size=(T, m)) * sp


def test_segment_places_jumps_two_sidedly() -> None:
    """An online onset 3 samples late moves to the jump; a step the online GLR missed (small,
    its statistic under the threshold in a 40-sample window) is found; the smoothed steps
    then match the truth far better than without jumps."""
    m, T = 4, 4000
    sp = np.array([0.002, 0.004, 0.01, 0.02])
    des = JumpFilterDesign(sp, np.full(m, 0.05), np.zeros(m), np.full(m, 1.0), DT, 40, 200.0,
                           9.0, jump_std=np.full(m, 30.0))  # fmt: skip
    model = SmootherModel.from_design(des)
    levels = np.array([[0.0] * m, [3.0, -2.0, 4.0, 6.0], [0.0] * m])
    edges = [1000, 2500]
    d, y = _steps(2, T, edges, levels, sp)
    u = np.zeros((T, m))
    seg = segment(model, y, u, onsets=[edges[0] + 1 + 3], window=40)
    np.testing.assert_array_equal(seg.onsets, [e + 1 for e in edges])
    assert seg.added == 1
    plain, _ = rts_smooth(model, y, u)
    err = np.sqrt(((seg.d - d) ** 2).mean())
    assert err < 0.3 * np.sqrt(((plain - d) ** 2).mean())


def test_segment_adds_no_jump_to_noise() -> None:
    """20 s of contact-free noise (white y and u noise at the model's levels): no jump."""
    rng = np.random.default_rng(8)
    m, T = 6, 20000
    sp, su = np.geomspace(0.002, 0.05, m), np.full(m, 0.1)
    des = JumpFilterDesign(sp, su, np.zeros(m), np.full(m, 2.0), DT, 40, 200.0, 9.0,
                           jump_std=np.full(m, 30.0))  # fmt: skip
    model = SmootherModel.from_design(des)
    y = rng.normal(size=(T, m)) * sp + DT * np.cumsum(rng.normal(size=(T, m)) * su, axis=0)
    seg = segment(model, y, np.zeros((T, m)))
    assert seg.onsets.size == 0


def test_fit_rate_follows_the_log() -> None:
    """The fitted intensity follows the data: a channel whose d is an integrated random walk
    of intensity q gets q within the grid's resolution (a decade either side), a constant
    channel the grid's smallest."""
    rng = np.random.default_rng(4)
    m, T = 2, 6000
    sp = np.array([0.002, 0.002])
    q_true = 50.0
    design_q = np.array([1.0, 1.0])
    des = JumpFilterDesign(sp, np.full(m, 0.01), np.zeros(m), design_q, DT, 40, 200.0, 9.0,
                           jump_std=np.full(m, 30.0))  # fmt: skip
    model = SmootherModel.from_design(des)
    s = np.cumsum(rng.normal(size=T) * np.sqrt(q_true))  # ḋ
    d = np.zeros((T, m))
    d[:, 0] = DT * np.cumsum(s)
    d[:, 1] = 5.0
    p = np.zeros((T, m))
    p[1:] = DT * np.cumsum(d[:-1], axis=0)
    y = p + rng.normal(size=(T, m)) * sp
    q = fit_rate(model, y, np.zeros((T, m)), [], np.ones(T, bool), tolerance=0.0)
    assert 0.1 * q_true <= q[0] <= 10.0 * q_true
    assert q[1] == pytest.approx(1e-5 * design_q[1])
    assert np.all(fit_rate(model, y, np.zeros((T, m)), [], np.zeros(T, bool)) == model.Q[2])
