"""Identification of inertial parameters, joint friction and F/T offsets from contact-free logs.

The window equations of :mod:`.regressor` (the integrated momentum form, no joint
accelerations) are stacked over all logs, θ = [π (10 per body) | viscous (n) | Coulomb (n) |
F/T offsets (6 per sensor) | rotor inertia I_a (n) | torque bias τ_0 (n)], and solved in four
steps. A fixed-base robot (an arm) has the n joint rows of eq. 7 only (the mount takes the
base rows; the mount body is not identified) and, by default, its drive train identified
too: the rotor inertia (armature) that no URDF lists, M + diag(I_a), and a constant bias of
the measured torque (a current sensor's offset), τ = gain × current − τ_0.

1. **Scaling and base parameters.** Columns are scaled by the prior uncertainty σ_θ (URDF
   values ± 20 %, CoMs ± 2 cm, friction 1 N·m(·s/rad), offsets 10 N / 1 N·m) and rows by the
   noise level of their channel, ``A = diag(1/σ_row) W diag(σ_θ)``. The eigen-decomposition
   of ``AᵀA`` separates the *identifiable* combinations (eigenvalue ≥ ``rank_threshold``: the
   data pin them down ≥ 10× better than the prior) from the rest, which the data cannot see
   (e.g. the inertia about a joint axis that never turns, combinations that only appear
   together in the regressor). Only the identifiable combinations are moved from the prior:
   ``z = V_r Λ_r⁻¹ V_rᵀ Aᵀ e`` (truncated least squares, e = weighted prior residual).
2. **Outliers.** Windows whose normalized residual (RMS over the channels, after the fit) is
   above ``outlier_threshold`` (a contact during the "contact-free" log, a foot slipping, ...)
   are dropped with their neighbours and the fit repeated until the set is stable; the
   dropped intervals are reported. Channel noise levels are robust (MAD) estimates.
3. **Physical consistency** (Wensing et al. 2017; Rucker & Wensing 2022). If a body's
   parameters leave the consistent set (m > 0, Ī_c ≻ 0, triangle inequalities ⇔ J(π) ≻ 0) or a
   friction coefficient is negative, the fit is redone over log-Cholesky coordinates (every
   value consistent by construction) and non-negative friction: minimize the same data cost
   ``‖Λ_r^{½} V_rᵀ (z − z_ls)‖²`` plus ``μ ‖V_0ᵀ z‖²`` (μ large: the unidentifiable
   combinations stay at the prior unless consistency forces them to move).
4. **Report**: residual floor per channel before (URDF, no friction, no offsets) and after,
   parameters changed, unidentifiable combinations.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import cho_factor, cho_solve

from contact_residuals.calibration.consistency import (
    inertia_from_params,
    is_physically_consistent,
    log_cholesky_to_params,
    params_to_log_cholesky,
    project_consistent,
    robot_parameters,
)
from contact_residuals.calibration.regressor import PARAM_NAMES, WindowSystem, window_system
from contact_residuals.dynamics.calibrated import RobotCalibration
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.dynamics.spatial import spatial_inertia
from contact_residuals.errors import ContactResidualsError

__all__ = [
    "CalibrationLog",
    "CalibrationResult",
    "DroppedInterval",
    "calibrate",
    "parameter_names",
    "body_links",
]

Array = NDArray[np.float64]

OFFSET_NAMES = ("moment_x", "moment_y", "moment_z", "force_x", "force_y", "force_z")
MIN_MASS = 1e-6  # kg: bodies lighter than this are not identified (massless links)


class CalibrationLog(Protocol):
    """What calibration reads of a robot log (``io.RobotLog`` has it), robot joint order."""

    time: Array
    q: Array
    dq: Array
    tau_motor: Array
    base_quaternion: Array
    base_angular_velocity: Array
    base_linear_velocity: Array
    ft_frames: tuple[str, ...]
    ft_force: Array
    ft_moment: Array


@dataclass(frozen=True)
class DroppedInterval:
    """A stretch of a calibration log left out of the fit as an outlier.

    Attributes:
        log: index of the log.
        start, stop: s.
        score: largest normalized window residual in it (RMS over channels, in noise units).
    """

    log: int
    start: float
    stop: float
    score: float


@dataclass(frozen=True)
class CalibrationResult:
    """Identified parameters and the fit's report.

    Attributes:
        robot: the nominal model the calibration started from.
        params_prior, params: (nb, 10) inertial parameters per body (Pinocchio order, about
            the body origin, body axes) before and after.
        viscous, coulomb: (n,) joint friction (N·m·s/rad, N·m); velocity_scale: rad/s.
        armature: (n,) rotor inertia I_a, kg·m² (M + diag(I_a)); torque_bias: (n,) N·m, the
            constant part of the measured torque the model does not explain (subtracted).
        ft_frames: F/T frames; ft_force_offset, ft_moment_offset: (k, 3) in the sensor
            frames, to be subtracted from the measured wrenches.
        parameter_names: name of every entry of θ.
        identifiable: (p,) bool, parameters moved by the identifiable subspace (the
            projection of their unit vector on it ≥ 0.5).
        rank: number of identifiable combinations of the p parameters.
        unidentifiable: the combinations the data could not identify (strings).
        dropped: outlier intervals left out.
        channel_names: names of the n + 6 equation rows (base moment/force, joints).
        floor_before, floor_after: (n + 6,) RMS window-mean residual per channel (N·m or N)
            on the kept windows, with the prior and the identified parameters.
        windows_used, windows_total: numbers of windows.
        window: window length (s).
        consistency_step: True when the log-Cholesky step was needed.
        samples: number of samples.
    """

    robot: RobotModel
    params_prior: Array
    params: Array
    viscous: Array
    coulomb: Array
    velocity_scale: float
    ft_frames: tuple[str, ...]
    ft_force_offset: Array
    ft_moment_offset: Array
    parameter_names: tuple[str, ...]
    identifiable: NDArray[np.bool_]
    rank: int
    unidentifiable: tuple[str, ...]
    dropped: tuple[DroppedInterval, ...]
    channel_names: tuple[str, ...]
    floor_before: Array
    floor_after: Array
    windows_used: int
    windows_total: int
    window: float
    consistency_step: bool
    samples: int
    extra: dict[str, Any] = field(default_factory=dict)
    armature: Array | None = None
    torque_bias: Array | None = None

    @property
    def calibration(self) -> RobotCalibration:
        """Friction and F/T offsets as a :class:`~contact_residuals.model.RobotCalibration`."""
        return RobotCalibration(
            viscous=self.viscous.copy(),
            coulomb=self.coulomb.copy(),
            velocity_scale=self.velocity_scale,
            ft_offsets={
                f: (self.ft_force_offset[s].copy(), self.ft_moment_offset[s].copy())
                for s, f in enumerate(self.ft_frames)
            },
            path="",
            armature=None if self.armature is None else self.armature.copy(),
            torque_bias=None if self.torque_bias is None else self.torque_bias.copy(),
            drive_gains=(
                None
                if self.extra.get("drive_gains") is None
                else np.asarray(self.extra["drive_gains"], dtype=float).copy()
            ),
        )

    def calibrated_robot(self) -> RobotModel:
        """The nominal model with the identified inertias, friction and F/T offsets (in memory;
        :func:`~contact_residuals.calibration.writer.write_calibration` writes it out)."""
        m, c, Ic = inertia_from_params(self.params)
        inertia = np.array([spatial_inertia(float(m[b]), c[b], Ic[b]) for b in range(m.shape[0])])
        return replace(
            self.robot,
            mass=m,
            com=c,
            inertia_com=Ic,
            inertia=inertia,
            calibration=self.calibration,
        )


def body_links(robot: RobotModel) -> list[str]:
    """The URDF link that names each moving body: the root link, then each joint's child."""
    out = [robot.root_link]
    pm = robot.pinocchio_model
    by_body: dict[int, str] = {}
    for f in robot.frames.values():
        if f.kind == "link" and f.body not in by_body:
            if np.allclose(f.body_p_frame, 0) and np.allclose(f.body_R_frame, np.eye(3)):
                by_body[f.body] = f.name
    for b in range(1, robot.nbodies):
        pin_joint = b + 1 if robot.floating else b  # Pinocchio: universe (, root_joint), …
        out.append(by_body.get(b, pm.names[pin_joint] if pm is not None else f"body_{b}"))
    return out


def parameter_names(robot: RobotModel, ft_frames: Sequence[str]) -> tuple[str, ...]:
    """Names of θ's entries: ``link.m`` …, ``joint.viscous``, ``joint.coulomb``,
    ``frame.force_x`` … (the offsets)."""
    names = [f"{lk}.{p}" for lk in body_links(robot) for p in PARAM_NAMES]
    names += [f"{j}.viscous" for j in robot.joint_names]
    names += [f"{j}.coulomb" for j in robot.joint_names]
    names += [f"{f}.{o}_offset" for f in ft_frames for o in OFFSET_NAMES]
    names += [f"{j}.armature" for j in robot.joint_names]
    names += [f"{j}.torque_bias" for j in robot.joint_names]
    return tuple(names)


def _prior_scale(robot: RobotModel, pi0: Array, k: int) -> Array:
    """σ_θ: the prior's uncertainty per parameter (module docstring)."""
    m = pi0[:, 0]
    s = np.zeros_like(pi0)
    s[:, 0] = 0.2 * m + 1e-3
    s[:, 1:4] = 0.2 * np.abs(pi0[:, 1:4]) + 0.02 * m[:, None] + 1e-5
    tr = pi0[:, 4] + pi0[:, 6] + pi0[:, 9]
    s[:, 4:] = (0.2 * tr / 3 + m * 0.02**2 + 1e-7)[:, None]
    n = robot.n
    drive = np.ones(2 * n)  # rotor inertia 1 kg·m² (reflected, N² I_m), torque bias 1 N·m
    return np.concatenate(
        [s.reshape(-1), np.ones(2 * n), np.tile([1.0, 1, 1, 10, 10, 10], k), drive]
    )


def _stack(
    robot: RobotModel, systems: Sequence[WindowSystem], frames: tuple[str, ...]
) -> tuple[Array, Array]:
    """W (nw_total, n + 6, p) and y (nw_total, n + 6) with the offsets of every log mapped to
    the union of sensor frames."""
    k = len(frames)
    Ws, ys = [], []
    for sys_ in systems:
        nw, m, _ = sys_.W_inertia.shape
        Wo = np.zeros((nw, m, 6 * k))
        for s, f in enumerate(sys_.ft_frames):
            u = frames.index(f)
            Wo[:, :, 6 * u : 6 * u + 6] = sys_.W_offset[:, :, 6 * s : 6 * s + 6]
        Ws.append(np.concatenate([sys_.W_inertia, sys_.W_friction, Wo, sys_.drive], axis=2))
        ys.append(sys_.y)
    return np.concatenate(Ws), np.concatenate(ys)


def _robust_scale(E: Array) -> Array:
    """1.4826 × median absolute deviation per column, floored."""
    med = np.median(E, axis=0)
    s = 1.4826 * np.median(np.abs(E - med), axis=0)
    floor = 1e-9 + 1e-6 * float(np.max(s)) if s.size else 1e-9
    return np.asarray(np.maximum(s, floor))


def _describe(v: Array, names: Sequence[str], terms: int = 4) -> str:
    order = np.argsort(-np.abs(v))[:terms]
    parts = [f"{v[i]:+.3f} {names[i]}" for i in order if abs(v[i]) >= 0.1]
    return " ".join(parts) if parts else f"{v[order[0]]:+.3f} {names[order[0]]}"


def calibrate(
    robot: RobotModel,
    logs: Sequence[CalibrationLog],
    *,
    torque_hold: str | Sequence[str] = "trapezoid",
    wrench_hold: str | Sequence[str] | None = None,
    window: float = 0.1,
    velocity_scale: float = 0.01,
    rank_threshold: float = 100.0,
    outlier_threshold: float = 4.0,
    max_outlier_passes: int = 6,
    estimate_friction: bool = True,
    estimate_offsets: bool = True,
    estimate_drive: bool | None = None,
) -> CalibrationResult:
    """Identify inertial parameters, joint friction and F/T offsets (module docstring).

    Args:
        robot: the nominal (URDF) model, the prior.
        logs: contact-free logs (feet on the floor, F/T at the feet), joints in robot order.
        torque_hold, wrench_hold: per log or for all: "trapezoid" (measured signals) or
            "previous" (held from the previous sample, simulator logs); wrench_hold defaults
            to torque_hold.
        window: integration window, s.
        velocity_scale: s of the Coulomb model c tanh(q̇ / s), rad/s.
        rank_threshold: eigenvalue of the noise- and prior-scaled normal matrix above which a
            combination counts as identifiable.
        outlier_threshold: normalized window residual (RMS over channels) above which a window
            is dropped.
        max_outlier_passes: fits repeated at most this often while the dropped set changes.
        estimate_friction, estimate_offsets: set False to keep friction / offsets at zero.
        estimate_drive: identify rotor inertia and torque bias (default: on a fixed base).

    Returns:
        The :class:`CalibrationResult`.

    Raises:
        ContactResidualsError: no logs, bad arrays, too few windows.
    """
    if not logs:
        raise ContactResidualsError("calibration needs at least one log")
    L = len(logs)
    holds = [torque_hold] * L if isinstance(torque_hold, str) else list(torque_hold)
    if wrench_hold is None:
        whs = holds
    else:
        whs = [wrench_hold] * L if isinstance(wrench_hold, str) else list(wrench_hold)
    if len(holds) != L or len(whs) != L:
        raise ContactResidualsError("give one torque_hold / wrench_hold per log (or one for all)")
    n, nb = robot.n, robot.nbodies
    keys = ("time", "q", "dq", "tau_motor", "base_quaternion", "base_angular_velocity")
    for i, log in enumerate(logs):
        for key in (*keys, "base_linear_velocity", "ft_force", "ft_moment"):
            if not np.all(np.isfinite(np.asarray(getattr(log, key), dtype=float))):
                hint = " (no base state: estimate it first)" if key.startswith("base_") else ""
                raise ContactResidualsError(f"calibration log {i + 1}: {key} is not finite{hint}")
    frames: list[str] = []
    for log in logs:
        for f in log.ft_frames:
            if f not in frames:
                frames.append(f)
    ft_frames = tuple(frames)
    k = len(ft_frames)
    systems = []
    for i, log in enumerate(logs):
        try:
            systems.append(
                window_system(
                    robot,
                    log.time,
                    log.q,
                    log.dq,
                    log.base_quaternion,
                    log.base_angular_velocity,
                    log.base_linear_velocity,
                    log.tau_motor,
                    log.ft_frames,
                    log.ft_force,
                    log.ft_moment,
                    window=window,
                    torque_hold=holds[i],
                    wrench_hold=whs[i],
                    velocity_scale=velocity_scale,
                )
            )
        except ContactResidualsError as exc:
            raise ContactResidualsError(f"log {i + 1}: {exc}") from None
    W, y = _stack(robot, systems, ft_frames)
    log_of = np.concatenate([np.full(s.y.shape[0], i) for i, s in enumerate(systems)])
    t0 = np.concatenate([s.t0 for s in systems])
    t1 = np.concatenate([s.t1 for s in systems])
    length = t1 - t0
    nw, m, p = W.shape

    pi0 = robot_parameters(robot.mass, robot.com, robot.inertia_com)
    if estimate_drive is None:
        estimate_drive = not robot.floating
    cal0 = robot.calibration
    arm0 = np.zeros(n) if cal0 is None or cal0.armature is None else cal0.armature
    theta0 = np.concatenate([pi0.reshape(-1), np.zeros(2 * n + 6 * k), arm0, np.zeros(n)])
    sigma = _prior_scale(robot, pi0, k)
    free = np.ones(p, dtype=bool)
    massless = pi0[:, 0] <= MIN_MASS
    if not robot.floating:
        massless[0] = True  # the mount does not move: nothing of it is seen
    free[: 10 * nb] = np.repeat(~massless, 10)
    off_lo, off_hi = 10 * nb + 2 * n, 10 * nb + 2 * n + 6 * k
    if not estimate_friction:
        free[10 * nb : 10 * nb + 2 * n] = False
    if not estimate_offsets:
        free[off_lo:off_hi] = False
    if not estimate_drive:
        free[off_hi:] = False
    cols = np.flatnonzero(free)
    if nw * m < cols.size // 4 or nw < 10:
        raise ContactResidualsError(
            f"too little data: {nw} windows of {window} s for {cols.size} parameters"
        )
    e0 = y - W @ theta0  # prior residual (nw, m)
    Ws = W[:, :, cols] * sigma[cols]  # prior-scaled columns

    keep = np.ones(nw, dtype=bool)
    # Channel noise levels (window-mean units) from a nearly full least-squares fit: a
    # truncated fit would leave model error in the residual and call it noise.
    chan = np.sqrt(np.mean((y / length[:, None]) ** 2, axis=0)) + 1e-12
    _, _, z = _truncated_solve(Ws, e0, keep, chan, length, 0.0, relative=1e-10)
    chan = _robust_scale((e0 - Ws @ z) / length[:, None])
    score = np.zeros(nw)
    for it in range(max_outlier_passes + 1):
        lam, V, z = _truncated_solve(Ws, e0, keep, chan, length, rank_threshold)
        if it == max_outlier_passes:
            break
        res = (e0 - Ws @ z) / length[:, None]  # window-mean residual, all windows
        chan_new = _robust_scale(res[keep])
        score = np.sqrt(np.mean((res / chan_new) ** 2, axis=1))
        bad = score > outlier_threshold
        bad = bad | np.roll(bad, 1) | np.roll(bad, -1)  # neighbours (partial overlap)
        new_keep = ~bad
        settled = np.all(np.abs(np.log(chan_new / chan)) < 0.2)
        chan = chan_new
        if it > 0 and np.array_equal(new_keep, keep) and settled:
            break
        keep = new_keep
        if keep.sum() < max(10, cols.size // (4 * m)):
            raise ContactResidualsError(
                "calibration: almost every window is an outlier; are the logs contact-free?"
            )
    # Non-negative friction and rotor inertia: coefficients the fit makes negative are fixed
    # at 0 (active set).
    fric_lo, fric_hi = 10 * nb, 10 * nb + 2 * n
    arm_lo, arm_hi = off_hi, off_hi + n
    for _ in range(3 * n + 1):
        th = theta0[cols] + sigma[cols] * z
        positive = ((cols >= fric_lo) & (cols < fric_hi)) | ((cols >= arm_lo) & (cols < arm_hi))
        neg = positive & (th < 0)
        if not neg.any():
            break
        free[cols[neg]] = False
        sel = ~neg
        cols, Ws = cols[sel], Ws[:, :, sel]
        lam, V, z = _truncated_solve(Ws, e0, keep, chan, length, rank_threshold)
    r_sel = lam >= rank_threshold
    rank = int(r_sel.sum())
    theta = theta0.copy()
    theta[cols] += sigma[cols] * z

    # Physical consistency (log-Cholesky).
    pis = theta[: 10 * nb].reshape(nb, 10)
    ok = is_physically_consistent(pis) | massless
    consistency_step = not bool(ok.all())
    if consistency_step:
        theta = _consistent_fit(
            theta, theta0, sigma, cols, lam, V, z, rank_threshold, nb, massless, ok
        )

    # Report.
    wrow_keep = 1.0 / length[keep, None]
    e_before = e0[keep] * wrow_keep
    e_after = (y[keep] - W[keep] @ theta) * wrow_keep
    names = parameter_names(robot, ft_frames)
    names_free = [names[c] for c in cols]
    unident = tuple(_describe(V[:, i] * 1.0, names_free) for i in np.flatnonzero(~r_sel))
    proj = np.sum(V[:, r_sel] ** 2, axis=1)
    identifiable = np.zeros(p, dtype=bool)
    identifiable[cols] = proj >= 0.5
    dropped = _intervals(~keep, log_of, t0, t1, score)
    base_rows = ["base_moment_x", "base_moment_y", "base_moment_z"]
    base_rows += ["base_force_x", "base_force_y", "base_force_z"]
    channel = tuple((base_rows if robot.floating else []) + list(robot.joint_names))
    off = theta[off_lo:off_hi].reshape(k, 6) if k else np.zeros((0, 6))
    return CalibrationResult(
        robot=robot,
        params_prior=pi0,
        params=theta[: 10 * nb].reshape(nb, 10).copy(),
        viscous=np.maximum(theta[10 * nb : 10 * nb + n], 0.0),
        coulomb=np.maximum(theta[10 * nb + n : 10 * nb + 2 * n], 0.0),
        velocity_scale=float(velocity_scale),
        ft_frames=ft_frames,
        ft_force_offset=off[:, 3:].copy(),
        ft_moment_offset=off[:, :3].copy(),
        parameter_names=names,
        identifiable=identifiable,
        rank=rank,
        unidentifiable=unident,
        dropped=dropped,
        channel_names=channel,
        floor_before=np.sqrt(np.mean(e_before**2, axis=0)),
        floor_after=np.sqrt(np.mean(e_after**2, axis=0)),
        windows_used=int(keep.sum()),
        windows_total=int(nw),
        window=float(window),
        consistency_step=consistency_step,
        samples=int(sum(len(log.time) for log in logs)),
        armature=np.maximum(theta[arm_lo:arm_hi], 0.0) if estimate_drive else None,
        torque_bias=theta[arm_hi:].copy() if estimate_drive else None,
        extra={
            "eigenvalues": lam,
            "eigenvectors": V,
            "free_columns": cols,
            "theta": theta,
            "theta_prior": theta0,
            "sigma": sigma,
            "kept_windows": keep,
        },
    )


def _truncated_solve(
    Ws: Array,
    e0: Array,
    keep: NDArray[np.bool_],
    chan: Array,
    length: Array,
    rank_threshold: float,
    relative: float = 0.0,
) -> tuple[Array, Array, Array]:
    """Eigen-decomposition (λ, V) of the weighted, prior-scaled normal matrix over the kept
    windows and the truncated solution z (only combinations with λ ≥ rank_threshold and
    λ ≥ relative · λ_max)."""
    q = Ws.shape[2]
    wrow = 1.0 / (chan[None, :] * length[keep, None])  # (nk, m)
    A = (Ws[keep] * wrow[:, :, None]).reshape(-1, q)
    b = (e0[keep] * wrow).reshape(-1)
    N = A.T @ A
    g = A.T @ b
    lam, V = np.linalg.eigh(0.5 * (N + N.T))
    r = (lam >= rank_threshold) & (lam >= relative * lam.max()) & (lam > 0)
    z = V[:, r] @ ((V[:, r].T @ g) / lam[r])
    return lam, V, z


def _intervals(
    bad: NDArray[np.bool_], log_of: NDArray[Any], t0: Array, t1: Array, score: Array
) -> tuple[DroppedInterval, ...]:
    out: list[DroppedInterval] = []
    w = 0
    nw = bad.shape[0]
    while w < nw:
        if not bad[w]:
            w += 1
            continue
        e = w
        while e + 1 < nw and bad[e + 1] and log_of[e + 1] == log_of[w]:
            e += 1
        out.append(
            DroppedInterval(
                int(log_of[w]), float(t0[w]), float(t1[e]), float(score[w : e + 1].max())
            )
        )
        w = e + 1
    return tuple(out)


def _consistent_fit(
    theta_ls: Array,
    theta0: Array,
    sigma: Array,
    cols: NDArray[np.int64],
    lam: Array,
    V: Array,
    z_ls: Array,
    rank_threshold: float,
    nb: int,
    massless: NDArray[np.bool_],
    ok: NDArray[np.bool_],
    max_iter: int = 30,
) -> Array:
    """Step 3 of the module docstring: the data cost over log-Cholesky coordinates
    (Levenberg-Marquardt; friction and offsets keep their linear coordinates)."""
    bodies = np.flatnonzero(~massless)
    nbf = bodies.size
    r_sel = lam >= rank_threshold
    # cost ‖B (z − z_ls)‖², B = [Λ_r^½ V_rᵀ; √μ V_0ᵀ] with z_ls having no V_0 component
    mu = 100.0 * rank_threshold
    B = np.concatenate(
        [np.sqrt(lam[r_sel])[:, None] * V[:, r_sel].T, math.sqrt(mu) * V[:, ~r_sel].T]
    )
    H = B.T @ B  # (q, q) in z coordinates
    col_pos = {c: i for i, c in enumerate(cols)}
    body_cols = np.array([[col_pos[10 * b + c] for c in range(10)] for b in bodies]).reshape(-1, 10)
    in_body = np.zeros(cols.size, dtype=bool)
    in_body[body_cols.reshape(-1)] = True
    lin_cols = np.flatnonzero(~in_body)  # friction, offsets: z coordinates directly
    pis_ls = theta_ls[: 10 * nb].reshape(nb, 10)
    pis0 = theta0[: 10 * nb].reshape(nb, 10)
    start = np.where(ok[:, None], pis_ls, pis0)[bodies]
    psi = params_to_log_cholesky(start, eps=1e-9)
    zl = z_ls[lin_cols].copy()
    s_body = sigma[cols[body_cols]]  # (nbf, 10)
    p0_body = pis0[bodies]

    def z_of(psi_: Array, zl_: Array) -> Array:
        z = np.empty(cols.size)
        z[body_cols] = (log_cholesky_to_params(psi_) - p0_body) / s_body
        z[lin_cols] = zl_
        return z

    def cost(z: Array) -> float:
        d = z - z_ls
        if not np.all(np.isfinite(d)):
            return math.inf
        return float(d @ H @ d)

    def blocks(psi_: Array) -> Array:
        """dz_b/dψ_b (nbf, 10, 10) by central differences."""
        D = np.empty((nbf, 10, 10))
        h = 1e-6
        for c in range(10):
            dp, dm = psi_.copy(), psi_.copy()
            dp[:, c] += h
            dm[:, c] -= h
            D[:, :, c] = (log_cholesky_to_params(dp) - log_cholesky_to_params(dm)) / (2 * h)
        return D / s_body[:, :, None]

    z = z_of(psi, zl)
    f = cost(z)
    damp = 1e-3
    bc = body_cols.reshape(-1)
    nx = 10 * nbf + lin_cols.size
    for _ in range(max_iter):
        D = blocks(psi)
        # J = dz/dx: block diagonal on the bodies, identity on the linear coordinates
        g_z = H @ (z - z_ls)
        # JᵀHJ with J block diagonal (D_i on body i): batched products, no n² einsum
        Hbb = H[np.ix_(bc, bc)].reshape(nbf, 10, nbf * 10)
        X = np.matmul(np.swapaxes(D, 1, 2), Hbb)  # (nbf, 10, nbf·10): D_iᵀ H_ij
        X = X.reshape(nbf * 10, nbf, 10).transpose(1, 0, 2)  # (nbf_j, 10·nbf_i, 10)
        Y = np.matmul(X, D).transpose(1, 0, 2).reshape(nbf * 10, nbf * 10)  # D_iᵀ H_ij D_j
        JHJ = np.zeros((nx, nx))
        JHJ[: 10 * nbf, : 10 * nbf] = Y
        Hl = H[np.ix_(bc, lin_cols)].reshape(nbf, 10, -1)
        cross_ = np.matmul(np.swapaxes(D, 1, 2), Hl).reshape(10 * nbf, -1)
        JHJ[: 10 * nbf, 10 * nbf :] = cross_
        JHJ[10 * nbf :, : 10 * nbf] = cross_.T
        JHJ[10 * nbf :, 10 * nbf :] = H[np.ix_(lin_cols, lin_cols)]
        grad = np.concatenate(
            [np.matmul(np.swapaxes(D, 1, 2), g_z[body_cols][:, :, None]).reshape(-1), g_z[lin_cols]]
        )
        diag = np.diag(JHJ).copy() + 1e-12
        improved = False
        for _ in range(20):
            try:
                step = -cho_solve(cho_factor(JHJ + damp * np.diag(diag)), grad)
            except np.linalg.LinAlgError:
                damp *= 10
                continue
            psi_n = psi + step[: 10 * nbf].reshape(nbf, 10)
            zl_n = zl + step[10 * nbf :]
            with np.errstate(over="ignore", invalid="ignore"):
                z_n = z_of(psi_n, zl_n)
                f_n = cost(z_n)
            if f_n < f:
                improved = True
                rel = (f - f_n) / max(f, 1e-300)
                psi, zl, z, f = psi_n, zl_n, z_n, f_n
                damp = max(damp / 3, 1e-9)
                break
            damp *= 4
        if not improved or rel < 1e-7:
            break
    th = theta0.copy()
    th[cols] = theta0[cols] + sigma[cols] * z
    pis = th[: 10 * nb].reshape(nb, 10)
    pis[bodies] = project_consistent(pis[bodies])  # at the boundary: a margin against rounding
    return th
