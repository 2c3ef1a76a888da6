"""Kalman-type momentum observer with a disturbance model (after Wahrburg et al. 2018).

The first-order residual (eq. 11, 16) differentiates the measured momentum: its output is
``K/(s + K)`` of ``ṗ − β − τ_m``, so the white noise of ``p = M ν`` (from the q̇ and v0
noise) passes through with gain K at all frequencies (σ_r ≈ K σ_p). Here every channel c of
``p = [H_fb q̇; h0]`` (n joints, then [moment; force] in F0) is a two-state linear system

    p_k = p_k−1 + dt (β̄_k + ū_k + d_k−1),     d_k = d_k−1 + w_k,     y_k = p_k + v_k

(β̄: trapezoid of the state-dependent integrand, ū: the motor torque / known-contact inputs
held as the first-order residual holds them, d: the unknown generalized force, a random walk)
and a steady-state Kalman filter estimates ``[p, d]``; ``d̂`` is the residual. Its transfer
from the momentum noise rolls off as 1/ω above its bandwidth (a second-order filter of the
derivative), so at the same bandwidth it passes far less noise; with ``L1 = 1`` and
``L2 = (1 − e^{−K dt}) / dt`` it *is* the first-order residual (test of the noise-free limit).

Gains from a noise model (:func:`design_gains`): measurement noise ``R = σ_p²`` and input
noise ``σ_u²`` per channel from :func:`~contact_residuals.observers.noise.momentum_noise`; the
disturbance is a random walk, and the family of its intensities (``(F_ref lever_c)² / interval``,
steady-state gains of the discrete Riccati equation, solved by doubling) is searched per
channel for the member that minimizes the expected squared error against the unfiltered truth
of a reference push (a step of ``F_ref = 30 N`` at a typical point, ``lever_c``, held 1 s):
the lag of its step response plus the propagated noise variance over the hold.

:meth:`KalmanResidualObserver.from_noise` (``model="jump"``, the default and the
``--observer kalman`` of the CLI) instead builds the three-state filter of
:mod:`~contact_residuals.observers.jump_filter`: ``[p, d, ḋ]`` with an integrated random walk
(no lag on ramps, gains from the noise model for a reference smooth push) and contact onsets
and releases estimated as jumps of d by a multichannel GLR (Willsky & Jones 1976) with a
common onset; ``model="steady"`` (``--observer kalman-steady``) is the two-state filter above.

The update reuses the first-order observer's compiled step (momenta, integrands and input
checks: :func:`~contact_residuals.observers.residual.observer_step_kernel`) and adds O(n)
flops (two-state: ≈ 1.05 × the first-order update; three-state with a GLR window of W
candidate onsets: O(n W), ≈ 1.4 ×), with no allocation.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from contact_residuals.dynamics.model import RobotModel
from contact_residuals.dynamics.state import RobotState
from contact_residuals.errors import ContactResidualsError
from contact_residuals.observers.friction import JointFriction
from contact_residuals.observers.jump_filter import (
    G_MISC,
    J_N,
    J_X,
    JumpFilterDesign,
    dare_filter,
    design_jump_filter,
    glr_detection_threshold,
    jump_filter_step,
    residual_responses,
)
from contact_residuals.observers.momentum_filter import (
    M_DT,
    M_HOLD_FT,
    M_HOLD_TAU,
    M_INIT,
    M_T_PREV,
    OK,
    S_MISC,
    S_R,
)
from contact_residuals.observers.noise import MomentumNoise, SensorNoise, momentum_noise
from contact_residuals.observers.residual import (
    ResidualObserver,
    ResidualOutput,
    observer_step_kernel,
)

__all__ = [
    "OBSERVERS",
    "KalmanResidualObserver",
    "kalman_gains",
    "design_gains",
    "filter_riccati",
    "first_order_as_kalman",
    "residual_noise_std",
    "make_observer",
    "run_kalman_observer",
    "glr_jumps",
    "observer_filter_gains",
    "observer_noise_std",
]

Array = NDArray[np.float64]

OBSERVERS = ("first-order", "kalman", "kalman-steady")

# rows of the Kalman state: p̂, d̂, gains L1, L2, previous β, motor input, known wrench,
# this sample's measured momentum y and input rate u (for the jump filter)
K_P, K_D, K_L1, K_L2, K_B, K_T, K_W, K_Y, K_U = 0, 1, 2, 3, 4, 5, 6, 7, 8
KALMAN_ROWS = 9

#: default reference contact (N) and its mean interval (s) of the disturbance model
CONTACT_FORCE = 30.0
CONTACT_INTERVAL = 1.0
#: hold time of the reference push of the gain design, s
REFERENCE_HOLD = 1.0
#: lower bounds of the per-sample noise in the gain design (a noise-free log still needs a
#: finite bandwidth): momentum (N·s or N·m·s) and input (N or N·m)
SIGMA_P_FLOOR = 1e-6
SIGMA_U_FLOOR = 1e-4


def kalman_gains(
    noise: MomentumNoise,
    dt: float,
    contact_force: float = CONTACT_FORCE,
    contact_interval: float = CONTACT_INTERVAL,
) -> tuple[Array, Array]:
    """Steady-state Kalman gains ``(L1, L2)`` (n + 6 each) from the noise model (module doc).

    Args:
        noise: per-channel momentum and input noise.
        dt: sample period, s.
        contact_force: reference contact force of the disturbance model, N.
        contact_interval: mean time between such contacts, s.
    """
    if not (dt > 0 and contact_force > 0 and contact_interval > 0):
        raise ContactResidualsError("dt, contact_force and contact_interval must be positive")
    sp = np.maximum(noise.sigma_p, SIGMA_P_FLOOR)
    su = np.maximum(noise.sigma_u, SIGMA_U_FLOOR)
    m = sp.shape[0]
    # each channel scaled so that R = 1; Q = diag((dt σ_u)², Var(w)) / σ_p²
    Q = np.zeros((m, 2, 2))
    Q[:, 0, 0] = (dt * su / sp) ** 2
    Q[:, 1, 1] = (contact_force * noise.lever) ** 2 * dt / contact_interval / sp**2
    P = filter_riccati(np.array([[1.0, dt], [0.0, 1.0]]), Q)
    L1 = P[:, 0, 0] / (P[:, 0, 0] + 1.0)
    L2 = P[:, 1, 0] / (P[:, 0, 0] + 1.0)
    return L1, L2


def _responses(L1: Array, L2: Array, dt: float, samples: int) -> tuple[Array, Array, Array]:
    """Per channel: response of d̂ to a unit step of d (samples, m), and the sums of squares
    of its impulse responses to a unit measurement and a unit input (m,) each."""
    m = L1.shape[0]
    step = np.zeros((samples, m))
    hy2, hu2 = np.zeros(m), np.zeros(m)
    for kind in range(3):
        p, d = np.zeros(m), np.zeros(m)
        for k in range(samples):
            u = dt if (kind == 2 and k == 0) else 0.0
            y = 1.0 if (kind == 1 and k == 0) else 0.0
            if kind == 0:  # true momentum of a unit disturbance from k = 0: p_k = k dt
                y = (k + 1) * dt
            e = y - (p + u + dt * d)
            p = p + u + dt * d + L1 * e
            d = d + L2 * e
            if kind == 0:
                step[k] = d
            elif kind == 1:
                hy2 += d * d
            else:
                hu2 += d * d
    return step, hy2, hu2


def filter_riccati(A: Array, Q: Array, iterations: int = 60) -> Array:
    """A priori steady-state covariances P (m, 2, 2) of ``x' = A x + w`` (Cov w = Q[c]),
    ``y = x_0 + v`` (Var v = 1), one per channel: the filter DARE by structure-preserving
    doubling (:func:`~contact_residuals.observers.jump_filter.dare_filter`)."""
    return dare_filter(A, Q, np.ones(Q.shape[0]), iterations)


def design_gains(
    noise: MomentumNoise,
    dt: float,
    contact_force: float = CONTACT_FORCE,
    hold: float = REFERENCE_HOLD,
    grid: int = 25,
) -> tuple[Array, Array]:
    """Gains minimizing, per channel, the expected squared error over a reference push.

    The family is the steady-state Kalman gains of :func:`kalman_gains` for disturbance
    intervals spanning 1e-3-1e3 s; per channel c the member minimizing
    ``Σ_k (D_c (1 − s_k))² + hold/dt · σ_r,c²`` is kept: the lag error of a step
    ``D_c = contact_force · lever_c`` held ``hold`` s (s: unit step response) plus the noise
    variance of the residual (propagated σ_p and σ_u) over the same time. This is the pooled
    squared error against the unfiltered truth of such a push.
    """
    samples = max(int(round(hold / dt)), 10)
    m = noise.lever.shape[0]
    intervals = np.logspace(-3, 3, grid)
    family = [kalman_gains(noise, dt, contact_force, float(iv)) for iv in intervals]
    L1 = np.concatenate([f[0] for f in family])
    L2 = np.concatenate([f[1] for f in family])
    step, hy2, hu2 = _responses(L1, L2, dt, samples)
    D = np.tile(contact_force * noise.lever, grid)
    sp = np.tile(np.maximum(noise.sigma_p, SIGMA_P_FLOOR), grid)
    su = np.tile(np.maximum(noise.sigma_u, SIGMA_U_FLOOR), grid)
    J = (D**2) * ((1.0 - step) ** 2).sum(axis=0) + samples * (hy2 * sp**2 + hu2 * su**2)
    best = np.argmin(J.reshape(grid, m), axis=0) * m + np.arange(m)
    L1b, L2b = L1[best], L2[best]
    return L1b, L2b


def first_order_as_kalman(gain: ArrayLike, dt: float, m: int) -> tuple[Array, Array]:
    """The gains with which the Kalman update equals the first-order residual of gain K."""
    K = np.broadcast_to(np.asarray(gain, dtype=float), (m,))
    return np.ones(m), (1.0 - np.exp(-K * dt)) / dt


def residual_noise_std(
    L1: ArrayLike,
    L2: ArrayLike,
    noise: MomentumNoise,
    dt: float,
    smoothing: int = 1,
    samples: int = 4000,
    L3: ArrayLike | None = None,
) -> Array:
    """Per-channel std of the residual's noise, propagated through the observer's steady
    linear filter (impulse responses to the momentum noise σ_p and input noise σ_u),
    optionally after a causal moving average of ``smoothing`` samples (as the detector
    applies).

    Works for every observer: first-order (:func:`first_order_as_kalman` gains), the
    two-state filter (L1, L2) and the three-state one of :mod:`.jump_filter` (L3 on ḋ; its
    steady state, between GLR corrections).
    """
    l1 = np.asarray(L1, dtype=float)
    L = np.zeros((l1.shape[0], 3))
    L[:, 0], L[:, 1] = l1, np.asarray(L2, dtype=float)
    if L3 is not None:
        L[:, 2] = np.asarray(L3, dtype=float)
    hy, hu = residual_responses(L, dt, samples, smoothing)
    var = (hy**2).sum(axis=0) * noise.sigma_p**2 + (hu**2).sum(axis=0) * noise.sigma_u**2
    return np.asarray(np.sqrt(var), dtype=np.float64)


@njit(cache=True)
def _kalman_update(  # type: ignore[no-untyped-def]
    kst, st, scratch, n, warm, dt, jst, sig, ring, tot, misc
):
    """One Kalman step of every channel (module docstring) from the momenta and integrands
    the first-order step left in ``scratch``: the steady two-state filter, or (``jst`` has
    columns) the three-state filter with GLR jumps of :mod:`.jump_filter`."""
    m = n + 6
    o = 3 * n + 18
    wt = 0.0 if st[S_MISC, M_HOLD_TAU] == 1.0 else 0.5
    ww = 0.0 if st[S_MISC, M_HOLD_FT] == 1.0 else 0.5
    jump = jst.shape[1] > 0
    for c in range(m):
        p = scratch[o + c]
        beta = scratch[o + m + c]
        wrench = scratch[o + 2 * m + c]
        tau = scratch[o + 3 * m + c] if c < n else 0.0
        kst[K_Y, c] = p
        if warm:
            kst[K_P, c] = p
            kst[K_D, c] = 0.0
        else:
            u = 0.5 * (beta + kst[K_B, c])
            u += ww * wrench + (1.0 - ww) * kst[K_W, c]
            if c < n:
                u += wt * tau + (1.0 - wt) * kst[K_T, c]
            kst[K_U, c] = u
            if not jump:
                p_pred = kst[K_P, c] + dt * (u + kst[K_D, c])
                e = p - p_pred
                kst[K_P, c] = p_pred + kst[K_L1, c] * e
                kst[K_D, c] += kst[K_L2, c] * e
        kst[K_B, c] = beta
        kst[K_W, c] = wrench
        kst[K_T, c] = tau
    if jump:
        jump_filter_step(jst, sig, ring, tot, misc, kst[K_Y], kst[K_U], dt, warm)
        for c in range(m):
            kst[K_P, c] = jst[J_X, c]
            kst[K_D, c] = jst[J_X + 1, c]


@njit(cache=True)
def kalman_step(  # type: ignore[no-untyped-def]
    ci, cf, q, dq, base, tau, ftf, ftm, t, st, work, kst, jst, sig, ring, tot, misc
):
    """First-order step (inputs, momenta, checks) then the Kalman update; returns a status."""
    warm = st[S_MISC, M_INIT] == 0.0
    status = observer_step_kernel(ci, cf, q, dq, base, tau, ftf, ftm, t, st, work)
    if status != OK:
        return status
    n = ci[0] - 1
    _kalman_update(kst, st, work[n + 1], n, warm, st[S_MISC, M_DT], jst, sig, ring, tot, misc)
    return OK


@njit(cache=True)
def _run_kalman_batch(  # type: ignore[no-untyped-def]
    ci,
    cf,
    time,
    q,
    dq,
    base,
    tau,
    ftf,
    ftm,
    st,
    work,
    kst,
    jst,
    sig,
    ring,
    tot,
    misc,
    r_out,
    r1_out,
    k_start,
    y_out,
    u_out,
    onset_out,
    glr_out,
    level_out,
):
    """Kalman (r_out) and first-order (r1_out) residuals of every sample from ``k_start``;
    −1 or bad sample. With rows in ``y_out``, ``u_out`` (T, m) and ``onset_out`` (T,) it also
    records the measured momenta, the input rates and the GLR onset of a jump declared at
    the sample (−1 when none), the inputs of :mod:`~contact_residuals.observers.smoother`;
    with rows in ``glr_out`` (T,) and ``level_out`` (T, m) the GLR detection evidence (the
    best candidate's statistic and the jumped level of d̂, :func:`.jump_filter.glr_decide`)."""
    record = y_out.shape[0] > 0
    evidence = glr_out.shape[0] > 0 and jst.shape[1] > 0
    for k in range(k_start, time.shape[0]):
        jumps = misc[4]
        status = kalman_step(
            ci, cf, q[k], dq[k], base[k], tau[k], ftf[k], ftm[k], time[k], st, work, kst,
            jst, sig, ring, tot, misc,
        )  # fmt: skip
        if status != OK:
            return k * 8 + status
        r_out[k] = kst[K_D]
        r1_out[k] = st[S_R]
        if record:
            y_out[k] = kst[K_Y]
            u_out[k] = kst[K_U]
            onset_out[k] = k - int(misc[5]) if misc[4] > jumps else -1
        if evidence:
            glr_out[k] = misc[9]
            level_out[k] = jst[J_N]
    return -1


class KalmanResidualObserver:
    """Internal and external residuals by a steady-state Kalman filter on the momentum.

    Same ``update``/output as :class:`~contact_residuals.observers.ResidualObserver`
    (``r_int`` (n,), ``r_ext`` (6,) [moment; force] in F0). ``first_order`` holds the
    first-order residual of gain ``gain_first_order`` computed in the same pass.
    """

    def __init__(
        self,
        robot: RobotModel,
        dt: float,
        L1: ArrayLike,
        L2: ArrayLike,
        ft_frames: Sequence[str] = (),
        friction: JointFriction | None = None,
        torque_hold: str = "trapezoid",
        wrench_hold: str | None = None,
        gain_first_order: float = 50.0,
        jumps: JumpFilterDesign | None = None,
    ) -> None:
        """Create the observer with explicit gains (see :meth:`from_noise`).

        Args:
            robot: floating-base robot.
            dt: nominal sample period, s (the gains are designed for it).
            L1, L2: Kalman gains per channel (n + 6 each; scalars broadcast).
            ft_frames, friction, torque_hold, wrench_hold: as ResidualObserver.
            gain_first_order: gain of the first-order residual computed alongside.
            jumps: a designed three-state filter with GLR jump estimation
                (:mod:`.jump_filter`); then L1, L2 are its steady gains on [p, d] (L3 on ḋ
                in ``self.L3``) and the filter is time-varying around them.
        """
        self.first_order = ResidualObserver(
            robot,
            dt,
            gain_first_order,
            gain_first_order,
            ft_frames=ft_frames,
            friction=friction,
            torque_hold=torque_hold,
            wrench_hold=wrench_hold,
        )
        n = robot.n
        self.robot, self.n, self.dt = robot, n, float(dt)
        self.sensors = self.first_order.sensors
        self.L1 = _gains("L1", L1, n + 6, upper=2.0)
        self.L2 = _gains("L2", L2, n + 6, upper=2.0 / dt)
        self.jumps = jumps
        self.L3 = np.zeros(n + 6)
        if jumps is not None:
            if jumps.L.shape != (n + 6, 3):
                raise ContactResidualsError(f"jump filter must have {n + 6} channels")
            self.L1, self.L2, self.L3 = (jumps.L[:, i].copy() for i in range(3))
            self._jarrays = jumps.kernel_arrays()
        else:
            self._jarrays = (np.zeros((1, 0)), np.zeros((7, 0, 1)), np.zeros((0, 1)),
                             np.zeros(1), np.zeros(G_MISC))  # fmt: skip
        self._kst = np.zeros((KALMAN_ROWS, n + 6))
        self._kst[K_L1] = self.L1
        self._kst[K_L2] = self.L2
        r = self._kst[K_D]
        self._out = ResidualOutput(r[:n], r[n:], r[n + 3 :], r[n : n + 3])
        self.noise: MomentumNoise | None = None
        self._no_ft = np.zeros((0, 3))

    @classmethod
    def from_noise(
        cls,
        robot: RobotModel,
        dt: float,
        noise: SensorNoise | MomentumNoise,
        state: RobotState | None = None,
        ft_frames: Sequence[str] = (),
        contact_force: float = CONTACT_FORCE,
        hold: float = REFERENCE_HOLD,
        model: str = "jump",
        jump_options: dict[str, Any] | None = None,
        **options: Any,
    ) -> KalmanResidualObserver:
        """Gains from a noise model, the noise propagated at ``state`` (default: the robot's
        zero configuration) when a SensorNoise is given.

        ``model="jump"``: the three-state filter with GLR jumps
        (:func:`~contact_residuals.observers.jump_filter.design_jump_filter`, options in
        ``jump_options``); ``model="steady"``: the two-state filter (:func:`design_gains` for
        a reference push of ``contact_force`` N held ``hold`` s).
        """
        if isinstance(noise, SensorNoise):
            if state is None:
                state = RobotState(
                    np.zeros(robot.n), np.zeros(robot.n), np.array([0, 0, 0, 1.0]),
                    np.zeros(3), np.zeros(3),
                )  # fmt: skip
            noise = momentum_noise(robot, state, noise, ft_frames)
        if model == "jump":
            design = design_jump_filter(noise, dt, contact_force, **(jump_options or {}))
            L1, L2 = design.L[:, 0], design.L[:, 1]
            obs = cls(robot, dt, L1, L2, ft_frames=ft_frames, jumps=design, **options)
        elif model == "steady":
            L1, L2 = design_gains(noise, dt, contact_force, hold)
            obs = cls(robot, dt, L1, L2, ft_frames=ft_frames, **options)
        else:
            raise ContactResidualsError(f"Kalman model must be 'jump' or 'steady', got {model!r}")
        obs.noise = noise
        return obs

    @property
    def kernel_arrays(self) -> tuple[Any, ...]:
        return (*self.first_order.kernel_arrays, self._kst, *self._jarrays)

    @property
    def glr_statistic(self) -> float:
        """The last update's GLR detection statistic ``max_c max_θ l_c(θ)`` over the channels
        and candidate onsets (0 without the three-state filter or candidates), to compare
        with :attr:`glr_threshold`."""
        return float(self._jarrays[4][9]) if self.jumps is not None else 0.0

    @property
    def glr_level(self) -> Array:
        """(n + 6,) the last update's residual with its best candidate jump applied (the
        residual itself without the three-state filter); a view."""
        return self._jarrays[0][J_N] if self.jumps is not None else self._kst[K_D]

    @property
    def glr_threshold(self) -> float:
        """Detection threshold of :attr:`glr_statistic` for the per-sample false-alarm
        probability :data:`~.jump_filter.GLR_FALSE_ALARM` under the noise model (inf without
        the three-state filter)."""
        if self.jumps is None:
            return float("inf")
        return glr_detection_threshold(self.n + 6, self.jumps.window)

    @property
    def jumps_declared(self) -> int:
        """Number of GLR jump corrections since the last reset."""
        return int(self._jarrays[4][4])

    def reset(self) -> None:
        """Forget the history: the next update is a warm start with r = 0."""
        self.first_order.reset()
        self._kst[[K_P, K_D, K_B, K_T, K_W]] = 0.0
        _, _, ring, tot, misc = self._jarrays  # the warm start resets the filter state
        ring[...] = 0.0
        tot[...] = 0.0
        misc[[0, 1, 4, 5, 9]] = 0.0
        misc[10] = -1.0

    @property
    def r_int(self) -> Array:
        return self._out.r_int

    @property
    def r_ext(self) -> Array:
        return self._out.r_ext

    def update(
        self,
        state: RobotState,
        tau_motor: Array,
        ft_wrenches: tuple[Array, Array] | None = None,
        t: float | None = None,
    ) -> ResidualOutput:
        """Process one sample (arguments and errors as ResidualObserver.update)."""
        ci, cf, st, work = self.first_order.kernel_arrays
        ftf, ftm = (self._no_ft, self._no_ft) if ft_wrenches is None else ft_wrenches
        if self.sensors.has_offsets and ft_wrenches is not None:
            ftf, ftm = self.first_order.offset_corrected(ftf, ftm)
        try:
            status = kalman_step(
                ci, cf, state.q, state.dq, state.packed_base, tau_motor, ftf, ftm,
                np.nan if t is None else t, st, work, self._kst, *self._jarrays,
            )  # fmt: skip
        except Exception:  # not float arrays: let the first-order observer name the problem
            status = -1
        if status != OK:
            self.first_order.update(state, tau_motor, ft_wrenches, t)  # raises the error
            raise ContactResidualsError("invalid observer input")
        self._out.time = st[S_MISC, M_T_PREV]
        return self._out


def _gains(name: str, value: ArrayLike, m: int, upper: float) -> Array:
    g = np.broadcast_to(np.asarray(value, dtype=float), (m,)).copy()
    if not np.all(np.isfinite(g)) or np.any(g <= 0) or np.any(g > upper):
        raise ContactResidualsError(f"Kalman gain {name} must be in (0, {upper:g}]")
    return g


def run_kalman_observer(
    observer: KalmanResidualObserver,
    time: Array,
    q: Array,
    dq: Array,
    base_quaternion: Array,
    base_angular_velocity: Array,
    base_linear_velocity: Array,
    tau_motor: Array,
    ft_force: Array,
    ft_moment: Array,
    progress: Callable[[int], object] | None = None,
    record: dict[str, Any] | None = None,
    resume: bool = False,
    evidence: dict[str, Any] | None = None,
) -> tuple[Array, Array]:
    """Batch run (as :func:`~contact_residuals.observers.run_observers`): the Kalman and the
    first-order residuals, (T, n + 6) each ``[r_int | r_ext]``.

    ``record`` (a dict) receives ``y``, ``u`` (T, n + 6: measured momenta, input rates) and
    ``onsets`` (the GLR onset samples of the declared jumps; ``declared``: the samples that
    declared them), the smoother's inputs
    (:mod:`~contact_residuals.observers.smoother`). ``evidence`` (a dict; the three-state
    filter only) receives the GLR detection evidence per sample: ``glr`` (T,), the best
    candidate onset's statistic, and ``glr_level`` (T, n + 6), the residual with that jump
    applied (:attr:`KalmanResidualObserver.glr_statistic`). With ``resume`` the observer is not
    reset and sample 0 is the previous call's last sample (as ``run_observers``; its rows
    are zero and it declares no jump).
    """
    if not resume:
        observer.reset()
    T = int(np.shape(time)[0])

    def c(a: ArrayLike) -> Array:
        return np.ascontiguousarray(a, dtype=float)

    quat = c(base_quaternion)
    base = np.ascontiguousarray(
        np.concatenate([quat, c(base_angular_velocity), c(base_linear_velocity)], axis=1)
    )
    if base.shape != (T, 10):
        raise ContactResidualsError("base arrays must be (T, 4), (T, 3) and (T, 3)")
    norms = np.linalg.norm(quat, axis=1)
    if np.any(np.abs(norms - 1.0) > 1e-3):
        raise ContactResidualsError("base_quaternion must have unit norm")
    base[:, :4] /= norms[:, None]
    k_ft = observer.sensors.k
    ftf, ftm = c(ft_force), c(ft_moment)
    if ftf.shape != (T, k_ft, 3) or ftm.shape != (T, k_ft, 3):
        raise ContactResidualsError(f"ft_force and ft_moment must have shape ({T}, {k_ft}, 3)")
    ftf, ftm = observer.sensors.corrected(ftf, ftm)  # calibrated sensor offsets
    ftf, ftm = np.ascontiguousarray(ftf), np.ascontiguousarray(ftm)
    ci, cf, st, work, kst, jst, sig, ring, tot, misc = observer.kernel_arrays
    m = observer.n + 6
    r_out, r1_out = np.zeros((T, m)), np.zeros((T, m))
    rows = T if record is not None else 0
    y_out, u_out = np.zeros((rows, m)), np.zeros((rows, m))
    onset_out = np.full(rows, -1, dtype=np.int64)
    ev_rows = T if evidence is not None and observer.jumps is not None else 0
    glr_out, level_out = np.zeros(ev_rows), np.zeros((ev_rows, m))
    bad = _run_kalman_batch(
        ci, cf, c(time), c(q), c(dq), base, c(tau_motor), ftf, ftm, st, work, kst,
        jst, sig, ring, tot, misc, r_out, r1_out, 1 if resume else 0, y_out, u_out, onset_out,
        glr_out, level_out,
    )  # fmt: skip
    if bad >= 0:
        raise ContactResidualsError(f"invalid input (NaN, size or time) at sample {bad // 8}")
    if record is not None:
        record.update(
            y=y_out, u=u_out, onsets=onset_out[onset_out >= 0],
            declared=np.flatnonzero(onset_out >= 0),
        )  # fmt: skip
    if evidence is not None and ev_rows:
        evidence.update(glr=glr_out, glr_level=level_out)
    if progress is not None:
        progress(T)
    return r_out, r1_out


def glr_jumps(observer: Any, evidence: dict[str, Any]) -> tuple[Array, Array, float] | None:
    """``(statistic (T,), jumped level (T, n + 6), threshold)`` of a batch run's GLR
    detection evidence (``run_kalman_observer(..., evidence=evidence)``), the ``jumps`` of
    :func:`~contact_residuals.pipeline.estimated_base.detect` and ``localize_log``; None when
    the run has none (first-order or steady observers)."""
    if not isinstance(observer, KalmanResidualObserver) or "glr" not in evidence:
        return None
    return evidence["glr"], evidence["glr_level"], observer.glr_threshold


def make_observer(
    kind: str,
    robot: RobotModel,
    dt: float,
    *,
    noise: SensorNoise | MomentumNoise | None = None,
    state: RobotState | None = None,
    gain_internal: float | ArrayLike = 50.0,
    gain_external: float | ArrayLike = 50.0,
    ft_frames: Sequence[str] = (),
    **options: Any,
) -> ResidualObserver | KalmanResidualObserver:
    """``"first-order"`` (the paper's residual at the given gains), ``"kalman"`` (the
    three-state filter with GLR jumps, :mod:`.jump_filter`) or ``"kalman-steady"`` (the steady
    two-state filter); the Kalman gains come from ``noise`` (required)."""
    if kind == "first-order":
        return ResidualObserver(robot, dt, gain_internal, gain_external, ft_frames, **options)
    if kind in ("kalman", "kalman-steady"):
        if noise is None:
            raise ContactResidualsError("the kalman observer needs a noise model (--noise)")
        model = "jump" if kind == "kalman" else "steady"
        return KalmanResidualObserver.from_noise(
            robot, dt, noise, state, ft_frames=ft_frames, model=model, **options
        )
    raise ContactResidualsError(f"observer must be one of {', '.join(OBSERVERS)}, got {kind!r}")


def observer_filter_gains(observer: ResidualObserver | KalmanResidualObserver) -> Array:
    """Steady-state gains (n + 6, 3) on [p, d, ḋ] of each residual channel's linear filter,
    as :func:`observer_noise_std` propagates them (first-order: :func:`first_order_as_kalman`,
    no ḋ; Kalman: its L1, L2, L3). Driven by a momentum that integrates a signal, this filter
    gives that signal as the residual sees it (``contacts.foot_reactions`` filters its
    regressor so)."""
    m = observer.n + 6
    if isinstance(observer, KalmanResidualObserver):
        L1, L2, L3 = observer.L1, observer.L2, observer.L3
    else:
        K = np.concatenate([observer.gain_internal, observer.gain_external])
        (L1, L2), L3 = first_order_as_kalman(K, observer.dt, m), None
    L = np.zeros((m, 3))
    L[:, 0], L[:, 1] = np.asarray(L1, dtype=float), np.asarray(L2, dtype=float)
    if L3 is not None:
        L[:, 2] = np.asarray(L3, dtype=float)
    return L


def observer_noise_std(
    observer: ResidualObserver | KalmanResidualObserver,
    noise: MomentumNoise,
    smoothing: int = 1,
) -> Array:
    """Propagated per-channel noise std of an observer's residuals (n + 6,)."""
    m = observer.n + 6
    if isinstance(observer, KalmanResidualObserver):
        return residual_noise_std(
            observer.L1, observer.L2, noise, observer.dt, smoothing, L3=observer.L3
        )
    K = np.concatenate([observer.gain_internal, observer.gain_external])
    L1, L2 = first_order_as_kalman(K, observer.dt, m)
    return residual_noise_std(L1, L2, noise, observer.dt, smoothing)
