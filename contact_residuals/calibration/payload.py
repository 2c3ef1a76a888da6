"""A known payload: the constant load rigidly held at a frame (a tool on a flange), its mass
and centre of mass fitted from the contact-free residual of a log (``estimate
--payload-frame tool0``).

A rigid payload of mass m with centre of mass c (in the payload frame P) acts on the robot
as the external joint torque τ_ext = −Y_L(q, q̇, q̈) π_L, the inverse dynamics of one more
body welded to P's body, linear in π_L = [m, m c_x, m c_y, m c_z] and in its inertia about
the body's origin. The payload is taken as a point mass (a compact tool's own rotational
inertia is small and poorly excited), whose inertia about the body origin, m (|c_b|² 1 −
c_b c_bᵀ), follows from m and c (parallel axis): it is updated from the previous estimate and
the linear fit repeated until it settles (a few passes). The momentum
residual r of eq. 7 filters τ_ext, ṙ = K (τ_ext − r) (first-order observer); inverted over
a window [t_a, t_b]:

    ∫ τ_ext dt = ∫ r dt + (r(t_b) − r(t_a)) / K,

and the left side is, exactly, −(Y_p,L(t_b) − Y_p,L(t_a) − ∫ Y_β,L dt) π_L: the window
regressor of :mod:`.regressor` restricted to P's body (no acceleration is differentiated,
the same integrated form as the calibration). Windows in which the whole arm stays still
(every |q̇_j| below ``still_velocity``) are left out: there stiction holds a friction torque
anywhere in ±F_s that no model of the motion predicts (on the UR10e data this is what moved
unloaded runs to −0.2 kg). The windows are stacked and solved by weighted
least squares with, per joint, an unknown constant torque (what the calibration's bias left:
a current offset of the day) as nuisance; the weights are the per-joint noise of the window
residual, which also gives the covariance of π_L and so ``mass_std``.

The result's ``force_world`` is the payload's weight m g (world, N) and ``moment_world`` its
moment about P's origin, (world_R_P c) × m g, averaged over the log (N·m): the static wrench
the payload applies at P.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_residuals.calibration.regressor import window_system
from contact_residuals.dynamics.floating_base import GRAVITY
from contact_residuals.dynamics.kinematics import body_poses_world
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.errors import ContactResidualsError

__all__ = ["PayloadEstimate", "payload_regressor", "fit_payload", "integrated_residual"]

Array = NDArray[np.float64]
#: m: a payload's centre of mass farther than this from its frame is not a payload held there
MAX_REACH = 1.0


@dataclass(frozen=True)
class PayloadEstimate:
    """The payload at a frame, from a log's residual.

    Attributes:
        frame: the URDF frame P the payload is held at.
        mass: kg; mass_std: its standard deviation (from the residual noise), kg.
        com: (3,) centre of mass in P, m; com_std: (3,) its standard deviation, m.
        force_world: (3,) the payload's weight m g in the world, N.
        moment_world: (3,) its moment about P's origin, world axes, averaged over the log, N·m.
        joint_bias: (n,) the constant bias of the measured joint torques fitted alongside
            (nuisance; as the calibration's torque_bias, the residual sees −joint_bias), N·m.
        residual_rms: (n,) RMS window-mean residual per joint after the fit, N·m.
        windows: windows used.
    """

    frame: str
    mass: float
    mass_std: float
    com: Array
    com_std: Array
    force_world: Array
    moment_world: Array
    joint_bias: Array
    residual_rms: Array
    windows: int

    def to_metadata(self) -> dict[str, object]:
        """The estimate's ``metadata["payload"]`` (DESIGN.md)."""
        return {
            "frame": self.frame,
            "mass": self.mass,
            "mass_std": self.mass_std,
            "com": self.com.tolist(),
            "com_std": self.com_std.tolist(),
            "force_world": self.force_world.tolist(),
            "moment_world": self.moment_world.tolist(),
            "joint_bias": self.joint_bias.tolist(),
            "residual_rms": self.residual_rms.tolist(),
            "windows": self.windows,
        }


def _point_inertia(mass: float, h_body: Array) -> Array:
    """Inertia about the body origin of a point mass with first moment h = m c_b (body
    axes), as [I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]: m (|c|² 1 − c cᵀ) = (|h|² 1 − h hᵀ) / m."""
    if abs(mass) < 1e-9:
        return np.zeros(6)
    I = (float(h_body @ h_body) * np.eye(3) - np.outer(h_body, h_body)) / mass
    return np.array([I[0, 0], I[0, 1], I[1, 1], I[0, 2], I[1, 2], I[2, 2]])


def _body_of_frame(robot: RobotModel, frame: str) -> tuple[int, Array, Array]:
    f = robot.frame(frame)  # unknown frame → clear error
    if f.body == 0 and not robot.floating:
        raise ContactResidualsError(
            f"payload frame {frame!r} is on the fixed mount: it never moves"
        )
    return f.body, np.asarray(f.body_R_frame, dtype=float), np.asarray(f.body_p_frame, dtype=float)


def payload_regressor(
    robot: RobotModel,
    frame: str,
    time: Array,
    q: Array,
    dq: Array,
    window: float = 0.1,
    base: tuple[Array, Array, Array] | None = None,
) -> tuple[Array, NDArray[np.int64], NDArray[np.int64], Array]:
    """The window regressor of a payload at ``frame`` (module docstring), (nw, m, 4).

    Column c of window w is −∫ (joint torque of the payload's parameter c) dt over the
    window, so that ``∫ τ_ext dt = W π_L`` with π_L = [m, m c_x, m c_y, m c_z] in P. Rows
    are the joints on a fixed base, the n + 6 channels on a floating one (``base`` =
    quaternion, angular and linear velocity, (T, ·) each).

    Returns:
        ``(W, starts, stops, W_inertia)``: the regressor, the windows' first and last samples,
        and the (nw, m, 6) columns of the body's inertia about its origin
        ([I_xx, I_xy, I_yy, I_xz, I_yz, I_zz], body axes, sign as W).
    """
    b, R, p = _body_of_frame(robot, frame)
    T, n = np.shape(q)
    zeros = np.zeros((T, n))
    if base is None:
        if robot.floating:
            raise ContactResidualsError("a floating-base payload fit needs the base state")
        base = (np.tile([0.0, 0.0, 0.0, 1.0], (T, 1)), np.zeros((T, 3)), np.zeros((T, 3)))
    sys_ = window_system(
        robot, time, q, dq, base[0], base[1], base[2], zeros, (), np.zeros((T, 0, 3)),
        np.zeros((T, 0, 3)), window=window,
    )  # fmt: skip
    Wb = sys_.W_inertia[:, :, 10 * b : 10 * b + 4]  # [m, m c] about the body origin
    Wi = sys_.W_inertia[:, :, 10 * b + 4 : 10 * b + 10]
    # body parameters of a point-like payload at P: m, m c_b = R (m c_P) + m p
    A = np.zeros((4, 4))
    A[0, 0] = 1.0
    A[1:4, 0] = p
    A[1:4, 1:4] = R
    # the window equations read W_inertia π = ∫ τ (the robot's own inverse dynamics); the
    # payload's τ_ext is minus its inverse dynamics
    return -(Wb @ A), sys_.starts, sys_.stops, -Wi


def integrated_residual(
    time: Array,
    r: Array,
    gain: float | ArrayLike,
    starts: NDArray[np.int64],
    stops: NDArray[np.int64],
) -> Array:
    """∫ τ_ext dt over each window from a first-order residual r (T, m): ∫ r dt (trapezoid)
    + (r(t_b) − r(t_a)) / K (the observer's filter inverted, module docstring)."""
    K = np.broadcast_to(np.asarray(gain, dtype=float), (r.shape[1],))
    seg = 0.5 * np.diff(time)[:, None] * (r[1:] + r[:-1])
    cum = np.concatenate([np.zeros((1, r.shape[1])), np.cumsum(seg, axis=0)])
    return np.asarray(cum[stops] - cum[starts] + (r[stops] - r[starts]) / K)


def fit_payload(
    robot: RobotModel,
    frame: str,
    time: ArrayLike,
    q: ArrayLike,
    dq: ArrayLike,
    r: ArrayLike,
    gain: float | ArrayLike,
    *,
    window: float = 0.1,
    bias: bool = True,
    base: tuple[Array, Array, Array] | None = None,
    still_velocity: float | None = 0.02,
) -> PayloadEstimate:
    """Fit the payload at ``frame`` to a log's contact-free residual (module docstring).

    Args:
        robot: the model the residual was computed with (calibrated, without the payload).
        frame: URDF frame P of the payload (e.g. ``tool0``).
        time: (T,) s; q, dq: (T, n).
        r: (T, n) the fixed-base residual of eq. 7 (any observer whose r follows
            ṙ = K (τ_ext − r)); on a floating base (T, n + 6), base rows first.
        gain: K of that observer (1/s), one value or one per row.
        window: integration window, s.
        bias: fit a constant torque per joint alongside (recommended on real data).
        base: floating base only: (quaternion, ω0, v0) arrays of the log.
        still_velocity: rad/s; windows where every joint stays below it are not used
            (stiction); None: use every window.

    Raises:
        ContactResidualsError: unknown frame, shapes, too short a log, a payload the data
            cannot see (the frame never moves).
    """
    t = np.ascontiguousarray(time, dtype=float)
    qa = np.ascontiguousarray(q, dtype=float)
    dqa = np.ascontiguousarray(dq, dtype=float)
    ra = np.ascontiguousarray(r, dtype=float)
    T, n = qa.shape
    m = n + (6 if robot.floating else 0)
    if ra.shape != (T, m) or dqa.shape != (T, n) or t.shape != (T,):
        raise ContactResidualsError(f"payload fit: r must be (T, {m}), q and dq (T, {n})")
    if not np.all(np.isfinite(ra)):
        raise ContactResidualsError("payload fit: the residual has NaN or Inf")
    W, starts, stops, W_rot = payload_regressor(robot, frame, t, qa, dqa, window, base)
    _, R_bP, p_bP = _body_of_frame(robot, frame)
    if still_velocity is not None:
        speed = np.abs(dqa).max(axis=1)
        moving = np.array(
            [speed[a : b + 1].max() >= still_velocity for a, b in zip(starts, stops, strict=True)]
        )
        W, starts, stops, W_rot = W[moving], starts[moving], stops[moving], W_rot[moving]
    nw = W.shape[0]
    if nw < 10:
        raise ContactResidualsError(
            f"payload fit: {nw} windows of {window} s in motion, need >= 10 (a still arm: "
            "stiction hides the payload's torque)"
        )
    y = integrated_residual(t, ra, gain, starts, stops)
    length = t[stops] - t[starts]
    cols = [W]
    if bias:  # a constant torque per joint row: ∫ τ_0 dt = (t_b − t_a) τ_0
        Wb = np.zeros((nw, m, n))
        Wb[:, m - n + np.arange(n), np.arange(n)] = length[:, None]
        cols.append(Wb)
    A = np.concatenate(cols, axis=2)  # (nw, m, p)
    p = A.shape[2]
    sigma = np.ones(m)
    y_rot = np.zeros_like(y)  # the point mass's inertia about the body origin, known part
    for _ in range(6):  # noise weights and the point-mass inertia, re-estimated from the fit
        w = 1.0 / (sigma[None, :] * length[:, None])
        Aw = (A * w[:, :, None]).reshape(-1, p)
        yw = ((y - y_rot) * w).reshape(-1)
        N = Aw.T @ Aw
        d = np.sqrt(np.maximum(np.diag(N), 1e-300))  # the condition of the scaled columns
        if np.linalg.cond(N / d[:, None] / d[None, :]) > 1e12:
            raise ContactResidualsError(
                f"payload fit: the motion does not excite a payload at {frame!r}"
            )
        theta = np.linalg.solve(N, Aw.T @ yw)
        e = (y - y_rot - A @ theta) / length[:, None]
        sigma = np.sqrt(np.mean(e**2, axis=0)) + 1e-12
        # a row fitted almost exactly must not outweigh the others by more than 1000:1
        sigma = np.maximum(sigma, 1e-3 * sigma.max())
        # only for a payload that is one: a positive mass within MAX_REACH of P (for m ≈ 0,
        # m c / m is noise and |h|² / m would run away)
        plausible = theta[0] > 0 and np.linalg.norm(theta[1:4]) <= MAX_REACH * theta[0]
        h_body = R_bP @ theta[1:4] + theta[0] * p_bP
        y_rot = W_rot @ _point_inertia(theta[0], h_body) if plausible else np.zeros_like(y)
    cov = np.linalg.inv(N) * float(np.mean((yw - Aw @ theta) ** 2)) * nw * m / max(nw * m - p, 1)
    mass = float(theta[0])
    std = np.sqrt(np.maximum(np.diag(cov)[:4], 0.0))
    if abs(mass) > 1e-9:
        com = theta[1:4] / mass
        # first-order propagation of m c / m
        J = np.zeros((3, 4))
        J[:, 0] = -theta[1:4] / mass**2
        J[:, 1:4] = np.eye(3) / mass
        com_std = np.sqrt(np.maximum(np.diag(J @ cov[:4, :4] @ J.T), 0.0))
    else:
        com, com_std = np.full(3, np.nan), np.full(3, np.nan)
    g = np.array([0.0, 0.0, -GRAVITY])
    b, R, _ = _body_of_frame(robot, frame)
    quat = base[0] if base is not None else np.tile([0.0, 0.0, 0.0, 1.0], (T, 1))
    world_R_body, _ = body_poses_world(robot, qa, quat)
    world_R_P = world_R_body[:, b] @ R
    lever = world_R_P @ theta[1:4]  # m c in world axes, (T, 3)
    moment = np.cross(lever, g).mean(axis=0)
    return PayloadEstimate(
        frame=frame,
        mass=mass,
        mass_std=float(std[0]),
        com=com,
        com_std=com_std,
        force_world=mass * g,
        moment_world=moment,
        joint_bias=-theta[4 : 4 + n] if bias else np.zeros(n),  # r ≈ −τ_0 of the torques
        residual_rms=sigma[m - n :],
        windows=nw,
    )
