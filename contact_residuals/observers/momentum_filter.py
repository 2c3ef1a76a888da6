"""The discrete momentum-observer step shared by every residual (eq. 7, 11, 16).

``τ̄_k = (p_k − p_{k−1}) / dt_k − ½ (β_k + β_{k−1})``, ``r_k = a r_{k−1} + (1 − a) τ̄_k``,
``a = exp(−K dt_k)``: the exact first-order filter of a generalized force constant over the
step (see :mod:`~contact_residuals.observers.residual`). Also the layout of the observer
state array, kernel status codes and the checks of gains, time steps and hold modes.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from contact_residuals.errors import ContactResidualsError

Array = NDArray[np.float64]


__all__ = [
    "S_P",
    "S_B",
    "S_R",
    "S_A",
    "S_K",
    "S_MISC",
    "S_T",
    "S_W",
    "STATE_ROWS",
    "TORQUE_HOLDS",
    "gain_vector",
    "residual_update_kernel",
    "OK",
    "BAD_VALUE",
    "BAD_TIME",
    "BAD_SIZE",
    "BAD_FT",
    "M_INIT",
    "M_DT",
    "M_HOLD_TAU",
    "M_HOLD_FT",
    "M_T_PREV",
    "M_DT_NOMINAL",
    "check_dt",
    "hold_code",
    "float_array",
]

# rows of the observer state array: momentum, β without τ_m, residual, exp(−K dt), gain,
# misc (initialised flag, last dt, torque and wrench hold modes), previous motor torques
# (τ − τ_μ) and previous known-contact terms (τ̄_c, f̄_sum)
S_P, S_B, S_R, S_A, S_K, S_MISC, S_T, S_W = 0, 1, 2, 3, 4, 5, 6, 7
STATE_ROWS = 8
TORQUE_HOLDS = ("trapezoid", "previous")


def gain_vector(name: str, gain: float | ArrayLike, size: int) -> Array:
    g = np.asarray(gain, dtype=float)
    if g.ndim == 0:
        g = np.full(size, float(g))
    if g.shape != (size,):
        raise ContactResidualsError(
            f"{name} must be a scalar or have {size} entries, got {g.shape}"
        )
    if not np.all(np.isfinite(g)) or np.any(g <= 0):
        raise ContactResidualsError(f"{name} must be positive and finite")
    return g


@njit(cache=True)
def residual_update_kernel(st, p, beta, tau, wrench, dt):  # type: ignore[no-untyped-def]
    """One exact first-order-filter step of the momentum observer (module docstring).

    The integrand is ``beta`` (state dependent, trapezoid rule) + ``tau`` (motor torques
    τ − τ_μ, the first ``tau.shape[0]`` channels) + ``wrench`` (known contacts τ̄_c, f̄_sum).
    Each input acts over the step as ½(x_k + x_{k−1}) in the "trapezoid" mode (measured
    signals) or as x_{k−1} in the "previous" mode (a value held from one sample to the next,
    as a simulator applies commands and computes contact forces at the start of a step).
    """
    m = p.shape[0]
    nt = tau.shape[0]
    if st[S_MISC, 0] == 0.0:  # warm start
        for c in range(m):
            st[S_P, c] = p[c]
            st[S_B, c] = beta[c]
            st[S_W, c] = wrench[c]
            st[S_R, c] = 0.0
        for c in range(nt):
            st[S_T, c] = tau[c]
        st[S_MISC, 0] = 1.0
        st[S_MISC, 1] = -1.0
        return
    if abs(dt - st[S_MISC, 1]) > 1e-12 * dt:  # timestamps jitter in the last bits
        for c in range(m):
            st[S_A, c] = np.exp(-st[S_K, c] * dt)
        st[S_MISC, 1] = dt
    wt = 0.0 if st[S_MISC, 2] == 1.0 else 0.5
    ww = 0.0 if st[S_MISC, 3] == 1.0 else 0.5
    for c in range(m):
        tau_bar = (p[c] - st[S_P, c]) / dt - 0.5 * (beta[c] + st[S_B, c])
        tau_bar -= ww * wrench[c] + (1.0 - ww) * st[S_W, c]
        st[S_W, c] = wrench[c]
        if c < nt:
            tau_bar -= wt * tau[c] + (1.0 - wt) * st[S_T, c]
            st[S_T, c] = tau[c]
        a = st[S_A, c]
        st[S_R, c] = a * st[S_R, c] + (1.0 - a) * tau_bar
        st[S_P, c] = p[c]
        st[S_B, c] = beta[c]


# status codes of the compiled steps
OK, BAD_VALUE, BAD_TIME, BAD_SIZE, BAD_FT = 0, 1, 2, 3, 4
# st[S_MISC] columns
M_INIT, M_DT, M_HOLD_TAU, M_HOLD_FT, M_T_PREV, M_DT_NOMINAL = 0, 1, 2, 3, 4, 5


def check_dt(t: float | None, t_prev: float, dt_nominal: float) -> tuple[float, float]:
    if t is None:
        return dt_nominal, (0.0 if np.isnan(t_prev) else t_prev) + dt_nominal
    if np.isnan(t_prev):
        return dt_nominal, float(t)
    dt = float(t) - t_prev
    if not dt > 0:
        raise ContactResidualsError(f"timestamps must increase strictly: {t} after {t_prev}")
    return dt, float(t)


def hold_code(name: str, hold: str) -> float:
    if hold not in TORQUE_HOLDS:
        raise ContactResidualsError(
            f"{name} must be one of {', '.join(TORQUE_HOLDS)}, got {hold!r}"
        )
    return float(TORQUE_HOLDS.index(hold))


def float_array(name: str, a: Any, ndim: int) -> Array:
    try:
        arr = np.ascontiguousarray(a, dtype=float)
    except (TypeError, ValueError):
        raise ContactResidualsError(f"{name} must be numeric") from None
    if arr.ndim != ndim:
        raise ContactResidualsError(f"{name} must have {ndim} dimension(s), got shape {arr.shape}")
    return arr
