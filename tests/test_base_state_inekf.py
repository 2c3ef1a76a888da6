"""The compiled InEKF kernels (base_state.inekf) against a dense numpy/scipy reference of the
same right-invariant EKF step (Hartley et al., IJRR 2020): Φ = I + A dt + A² dt²/2 and
Q = Ad_X Cov(w) Ad_Xᵀ dt as dense matrices, the Kalman update with a dense H, and the
SE_{2+K}(3) correction exp(−ξ̂^∧) X̂ by the matrix exponential (scipy.linalg.expm), on random
states, covariances and foot counts."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from contact_residuals.base_state import inekf as I

G = np.array([0.0, 0.0, -I.GRAVITY])


def skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def random_filter(k: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(xs, P, par): a random state in the kernels' layout, a random SPD covariance and
    noise parameters."""
    rng = np.random.default_rng(seed)
    n = I.error_size(k)
    xs = np.zeros(I.state_size(k))
    xs[0:9] = Rotation.random(random_state=seed).as_matrix().reshape(-1)
    xs[9:12] = rng.normal(0.0, 0.5, 3)  # v
    xs[12:15] = rng.normal(0.0, 1.0, 3)  # p
    xs[15 : 15 + 3 * k] = rng.normal(0.0, 1.0, 3 * k)  # d_j
    xb = 15 + 3 * k
    xs[xb : xb + 3] = rng.normal(0.0, 0.01, 3)  # b_g
    xs[xb + 3 : xb + 6] = rng.normal(0.0, 0.1, 3)  # b_a
    xs[xb + 8 : xb + 11] = G * -1.0 + rng.normal(0.0, 1.0, 3)  # previous accelerometer
    A = rng.normal(size=(n, n))
    P = 1e-3 * (A @ A.T) + 1e-4 * np.eye(n)
    par = np.zeros(I.NPAR)
    par[I.P_GYRO], par[I.P_ACC], par[I.P_BG], par[I.P_BA] = 2e-2, 0.2, 1e-3, 1e-2
    par[I.P_FOOT], par[I.P_KIN], par[I.P_DT] = 2e-3, 1e-2, 1e-3
    return xs, P, par


def reference_propagate(
    xs: np.ndarray, P: np.ndarray, k: int, gyro: np.ndarray, dt: float, par: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Dense Φ P Φᵀ + Q and the strapdown mean (held inputs over dt)."""
    n = I.error_size(k)
    R = xs[0:9].reshape(3, 3)
    v, p = xs[9:12], xs[12:15]
    d = xs[15 : 15 + 3 * k].reshape(k, 3)
    xb = 15 + 3 * k
    bg, ba, a_prev = xs[xb : xb + 3], xs[xb + 3 : xb + 6], xs[xb + 8 : xb + 11]
    ig, ia = 9 + 3 * k, 12 + 3 * k
    A = np.zeros((n, n))
    A[3:6, 0:3] = skew(G)
    A[6:9, 3:6] = np.eye(3)
    A[0:3, ig : ig + 3] = -R
    A[3:6, ig : ig + 3] = -skew(v) @ R
    A[3:6, ia : ia + 3] = -R
    A[6:9, ig : ig + 3] = -skew(p) @ R
    for j in range(k):
        A[9 + 3 * j : 12 + 3 * j, ig : ig + 3] = -skew(d[j]) @ R
    Phi = np.eye(n) + A * dt + A @ A * (dt * dt / 2.0)
    # Q = Ad_X Cov(w) Ad_Xᵀ (w: gyro, accelerometer, no position noise, foot walks) + biases
    nx = 9 + 3 * k
    Ad = np.zeros((nx, nx))
    for b, lever in enumerate([np.zeros(3), v, p, *d]):
        Ad[3 * b : 3 * b + 3, 0:3] = skew(lever) @ R
        if b > 0:
            Ad[3 * b : 3 * b + 3, 3 * b : 3 * b + 3] = R
    Ad[0:3, 0:3] = R
    dtn = par[I.P_DT]
    cov = np.zeros(nx)
    cov[0:3] = par[I.P_GYRO] ** 2 * dtn * dt
    cov[3:6] = par[I.P_ACC] ** 2 * dtn * dt
    cov[9:] = par[I.P_FOOT] ** 2 * dt
    Q = np.zeros((n, n))
    Q[:nx, :nx] = Ad @ np.diag(cov) @ Ad.T
    Q[ig : ig + 3, ig : ig + 3] = par[I.P_BG] ** 2 * dt * np.eye(3)
    Q[ia : ia + 3, ia : ia + 3] = par[I.P_BA] ** 2 * dt * np.eye(3)
    P_new = Phi @ P @ Phi.T + Q
    out = xs.copy()
    acc = R @ (a_prev - ba) + G
    out[0:9] = (R @ expm(skew((gyro - bg) * dt))).reshape(-1)
    out[9:12] = v + acc * dt
    out[12:15] = p + v * dt + acc * (dt * dt / 2.0)
    return out, P_new


def reference_correct(
    xs: np.ndarray, P: np.ndarray, k: int, H: np.ndarray, z: np.ndarray, noise: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Dense Kalman update and X ← exp(−ξ̂^∧) X̂ in the (5 + K) × (5 + K) matrix group."""
    S = H @ P @ H.T + np.diag(noise)
    Kg = P @ H.T @ np.linalg.inv(S)
    xi = Kg @ z
    P_new = P - Kg @ H @ P
    m = 5 + k
    X = np.eye(m)
    X[0:3, 0:3] = xs[0:9].reshape(3, 3)
    X[0:3, 3:] = xs[9 : 15 + 3 * k].reshape(2 + k, 3).T
    Xi = np.zeros((m, m))
    Xi[0:3, 0:3] = skew(xi[0:3])
    Xi[0:3, 3:] = xi[3 : 9 + 3 * k].reshape(2 + k, 3).T
    X_new = expm(-Xi) @ X
    out = xs.copy()
    out[0:9] = X_new[0:3, 0:3].reshape(-1)
    out[9 : 15 + 3 * k] = X_new[0:3, 3:].T.reshape(-1)
    xb = 15 + 3 * k
    out[xb : xb + 6] -= xi[9 + 3 * k :]
    return out, P_new


def measurement_rows(
    xs: np.ndarray, k: int, feet: list[int], tilt: bool, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The sparse rows the step builds (hidx, hval, z, noise): foot positions
    z = R s + p − d_j (H = [0 0 I −I]) for random kinematics s near the truth, and the two
    level-sole rows (ξ_R,y, −ξ_R,x)."""
    R = xs[0:9].reshape(3, 3)
    hidx, hval, z, noise = [], [], [], []
    for j in feet:
        d = xs[15 + 3 * j : 18 + 3 * j]
        s = R.T @ (d - xs[12:15]) + rng.normal(0.0, 0.01, 3)
        for a in range(3):
            hidx.append((6 + a, 9 + 3 * j + a))
            hval.append((1.0, -1.0))
            noise.append(1e-4)
        z.extend(R @ s + xs[12:15] - d)
    if tilt:
        hidx += [(1, -1), (0, -1)]
        hval += [(1.0, 0.0), (-1.0, 0.0)]
        z += list(rng.normal(0.0, 0.01, 2))
        noise += [4e-4, 4e-4]
    return (np.array(hidx, dtype=float), np.array(hval), np.array(z), np.array(noise))


def dense_h(hidx: np.ndarray, hval: np.ndarray, n: int) -> np.ndarray:
    H = np.zeros((len(hidx), n))
    for i, ((i0, i1), (v0, v1)) in enumerate(zip(hidx.astype(int), hval, strict=True)):
        H[i, i0] += v0
        if i1 >= 0:
            H[i, i1] += v1
    return H


@pytest.mark.parametrize("k", [1, 2, 3])
@pytest.mark.parametrize("which", ["one foot", "all feet + tilt"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_propagate_and_correct_match_dense_reference(k: int, which: str, seed: int) -> None:
    xs, P, par = random_filter(k, seed)
    rng = np.random.default_rng(100 + seed)
    gyro = rng.normal(0.0, 1.0, 3)
    dt = 5e-3
    work = np.zeros(I.work_shape(1, k))
    xs_ref, P_ref = reference_propagate(xs, P, k, gyro, dt, par)
    xs_k, P_k = xs.copy(), P.copy()
    I.propagate(xs_k, P_k, k, gyro, dt, par, work)
    np.testing.assert_allclose(P_k, P_ref, rtol=0, atol=1e-10 * np.abs(P_ref).max())
    np.testing.assert_allclose(xs_k, xs_ref, rtol=0, atol=1e-10)
    assert np.array_equal(P_k, P_k.T)  # exactly symmetric after propagation

    feet = [seed % k] if which == "one foot" else list(range(k))
    hidx, hval, z, noise = measurement_rows(xs_k, k, feet, which != "one foot", rng)
    H = dense_h(hidx, hval, I.error_size(k))
    xs_ref2, P_ref2 = reference_correct(xs_k, P_k, k, H, z, noise)
    P_prop = P_k.copy()
    I.correct(xs_k, P_k, k, len(z), hidx, hval, z, noise, work)
    np.testing.assert_allclose(P_k, P_ref2, rtol=0, atol=1e-10 * np.abs(P_ref2).max())
    np.testing.assert_allclose(xs_k, xs_ref2, rtol=0, atol=1e-10)
    # the update moved the state and shrank the covariance (the comparison is not vacuous)
    assert np.abs(xs_ref2 - xs_ref).max() > 1e-4
    assert np.trace(P_k) < np.trace(P_prop) - 1e-5
