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
