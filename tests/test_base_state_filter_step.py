"""The packed memory and the reshape-free matrix views of the compiled base state step."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from contact_residuals.base_state.estimator import BaseStateEstimator
from contact_residuals.base_state.filter_step import (
    constants_size,
    matrix_view,
    memory_size,
    pack_memory,
    track_output,
)
from contact_residuals.dynamics.model import load_robot


@njit(cache=True)
def _views(a, ai, o, r, c):  # type: ignore[no-untyped-def]
    m = matrix_view(a[o : o + r * c], r, c)
    mi = matrix_view(ai[o : o + r * c], r, c)
    m[r - 1, c - 1] = -1.0  # a view: writes reach a
    return m.copy(), mi.copy(), m.shape[0], m.shape[1], m.strides[0], m.strides[1]


@pytest.mark.parametrize("seed", range(5))
def test_matrix_view_is_reshape(seed: int) -> None:
    rng = np.random.default_rng(seed)
    r, c, o = (int(x) for x in rng.integers(1, 12, size=3))
    a = rng.normal(size=o + r * c + 3)
    ai = rng.integers(-100, 100, size=o + r * c + 3)
    ref = a[o : o + r * c].reshape(r, c).copy()
    m, mi, r_, c_, s0, s1 = _views(a, ai, o, r, c)
    ref[r - 1, c - 1] = -1.0
    np.testing.assert_array_equal(m, ref)
    np.testing.assert_array_equal(mi, ai[o : o + r * c].reshape(r, c))
    assert (r_, c_, s0, s1) == (r, c, 8 * c, 8)
    assert a[o + r * c - 1] == -1.0


@pytest.mark.parametrize("robot_name", ["talos", "g1"])
def test_pack_memory_layout(robot_name: str) -> None:
    robot = load_robot(robot_name)
    est = BaseStateEstimator(robot, robot.root_link)
    ci, cf, mem = est._ci, est._cf, est._mem
    nc = constants_size(mem)
    assert nc == ci.shape[0] + cf.shape[0]
    assert mem.shape[0] == memory_size(robot.nbodies, est.k, nc)
    np.testing.assert_array_equal(mem[: ci.shape[0]].view(np.int64), ci)
    np.testing.assert_array_equal(mem[ci.shape[0] : nc], cf)
    with pytest.raises(ValueError, match="packed layouts"):
        pack_memory(ci, cf[:-1])
    # the state views of the estimator lie after the constants
    assert np.shares_memory(est._xs, mem) and est._xs.ctypes.data == mem[nc:].ctypes.data


@njit(cache=True)
def _tracker_run(u, dt, wn):  # type: ignore[no-untyped-def]
    sm = np.zeros(12)
    out = np.zeros(10)
    y = np.zeros((u.shape[0], 6))
    for i in range(u.shape[0]):
        out[4:10] = u[i]
        track_output(sm, out, dt[i], wn, wn, i == 0)
        y[i] = out[4:10]
    return y


def _tracker_map(dt: float, wn: float) -> np.ndarray:
    """The tracker's step as a 2×2 map of (x − u, r) for a constant input u = 0."""
    cols = []
    for x0, r0 in ((1.0, 0.0), (0.0, 1.0)):
        sm = np.zeros(12)
        sm[0], sm[6] = x0, r0
        out = np.zeros(10)
        track_output(sm, out, dt, wn, wn, False)
        cols.append([sm[0], sm[6]])
    return np.array(cols).T


@pytest.mark.parametrize("seed", range(3))
def test_output_tracker_is_critically_damped_at_any_step(seed: int) -> None:
    """The output tracker's step has both poles exactly at e^{−ω dt} (the critically damped
    continuous tracker sampled) at any step (0.05 ms bursts, 10 ms, 27 and 170 ms gaps); as
    dt → 0 it is that continuous tracker (reference: scipy's expm of ẋ = r + 2ω(u − x),
    ṙ = ω²(u − x)); it stays bounded and reaches a constant input where the first-order α-β
    gains it replaces (2ω dt > 2) diverge."""
    from scipy.linalg import expm

    rng = np.random.default_rng(seed)
    wn = 2 * np.pi * 8.0 * 3.6  # the 8 Hz tracker's rolling bandwidth
    for dt in (5e-5, 1e-2, 2.7e-2, 0.17, float(rng.uniform(1e-4, 0.3))):
        M, p = _tracker_map(dt, wn), np.exp(-wn * dt)
        # a double pole p: characteristic polynomial z² − 2p z + p² (its roots are
        # ill-conditioned, its coefficients are not)
        assert np.trace(M) == pytest.approx(2 * p, rel=1e-9, abs=1e-15)
        assert np.linalg.det(M) == pytest.approx(p * p, rel=1e-9, abs=1e-15)
    A = np.array([[-2 * wn, 1.0], [-wn * wn, 0.0]])
    T = 2000
    dt = rng.uniform(0.5e-5, 1.5e-5, size=T)
    u = np.sin(np.cumsum(dt)[:, None] * rng.uniform(5, 30, size=6)) + 0.0
    y = _tracker_run(u, dt, wn)
    for c in range(2):
        z = np.array([u[0, c], 0.0])
        for i in range(1, T):
            z = expm(A * dt[i]) @ (z - [u[i, c], 0.0]) + [u[i, c], 0.0]
        assert abs(y[-1, c] - z[0]) < 1e-3
    T = 400
    steps = rng.choice([5e-5, 1e-2, 2.7e-2, 0.17], size=T)
    y = _tracker_run(np.ones((T, 6)) * 2.0, steps, wn)
    assert np.all(np.isfinite(y)) and np.allclose(y[-1], 2.0)
    y = _tracker_run(np.cumsum(rng.normal(size=(T, 6)), axis=0), steps, wn)
    assert np.all(np.abs(y) < 1e3)
