"""Small compiled linear-algebra kernels of ``dynamics.kernels`` against numpy."""

from __future__ import annotations

import numpy as np


def test_cholesky_factor_and_substitute_vs_numpy() -> None:
    """The allocation-free factor / substitution on the leading m × m block of a larger buffer
    (as the feet's kernel uses them) against numpy's solve, and with a ridge."""
    from contact_residuals.dynamics.kernels import (
        cholesky_factor,
        cholesky_solve,
        cholesky_substitute,
    )

    rng = np.random.default_rng(3)
    for m in (1, 3, 6, 9):
        A = rng.normal(size=(m, m))
        N = np.zeros((12, 12))
        N[:m, :m] = A @ A.T + 0.1 * np.eye(m)
        b = rng.normal(size=m)
        L, x, z = np.zeros((12, 12)), np.zeros(12), np.zeros(12)
        cholesky_factor(N, m, L)
        np.testing.assert_allclose(L[:m, :m] @ L[:m, :m].T, N[:m, :m], atol=1e-12)
        cholesky_substitute(L, m, b, x, z)
        np.testing.assert_allclose(x[:m], np.linalg.solve(N[:m, :m], b), rtol=1e-10)
        xr = np.zeros(m)
        cholesky_solve(N[:m, :m].copy(), b, xr, 0.5)
        np.testing.assert_allclose(xr, np.linalg.solve(N[:m, :m] + 0.5 * np.eye(m), b), rtol=1e-10)
