"""The localization benchmark on the base state estimated from the IMU (``benchmark-localization
--base-state imu``): the residuals as ``estimate --noise standard --base-state imu`` computes
them, the errors in the estimate's base frame and its pose error, and per-push details (the
pushes missed by 3 cm, false detections after a release).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from contact_residuals.dynamics.model import RobotModel

Array = np.ndarray

__all__ = ["estimated_residuals", "base_arrays", "base_frame_rows", "push_details"]


def estimated_residuals(
    robot: RobotModel, log: dict[str, Any], noisy: bool
) -> tuple[Any, Array, Array, Array, Array, Any]:
    """The residuals on the base state estimated from the IMU, encoders and feet, as
    ``estimate --noise standard --base-state imu`` computes them
    (:func:`~contact_residuals.pipeline.estimation.estimate_log`): the Kalman observer on
    noisy logs (first-order, K = 50 s⁻¹, on noise-free ones), the estimator's output tracker
    for it (:func:`~contact_residuals.pipeline.estimated_base.tracker_bandwidth_for`), the
    noise model following the estimate
    (:func:`~contact_residuals.pipeline.estimated_base.noise_for_base_state`) and the
    detection with the estimator's transients after its settle
    (:func:`~contact_residuals.pipeline.estimated_base.detect`). The initial yaw and
    horizontal position (unobservable) come from the log's given base state.

    Returns:
        (the log with the estimated base state (a RobotLog: world frame of the estimate),
        r_int (T, n), r_ext (T, 6) [moment; force] in F0, the residuals' noise std after the
        detector's smoothing (n + 6,), contact flags (T,), the detector).
    """
    from contact_residuals.contacts.detection import DetectorConfig
    from contact_residuals.io.log import log_from_dict
    from contact_residuals.observers.kalman import glr_jumps, make_observer, observer_noise_std
    from contact_residuals.observers.noise import (
        momentum_noise,
        noise_from_mapping,
        standard_noise,
    )
    from contact_residuals.pipeline.estimated_base import (
        BASE_STATE_SETTLE_S,
        detect,
        estimator_covariance,
        noise_for_base_state,
        tracker_bandwidth_for,
        with_base_state,
    )
    from contact_residuals.pipeline.estimation import run_on_log

    kind = "kalman" if noisy else "first-order"
    tracker = tracker_bandwidth_for(kind)
    lg, est = with_base_state(robot, log_from_dict(log, robot), "imu", velocity_bandwidth=tracker)
    ft = list(lg.ft_frames)
    cov = estimator_covariance(robot, lg)
    nz = (
        standard_noise(robot.n, len(ft)) if noisy else noise_from_mapping({}, robot.joint_names, ft)
    )
    nz = noise_for_base_state(nz, est, cov, tracker)
    mn = momentum_noise(robot, lg.state(0), nz, ft, lg.ft_force[0], lg.ft_moment[0], dt=lg.dt)
    obs = make_observer(kind, robot, lg.dt, noise=mn, ft_frames=ft, torque_hold="previous")
    ev: dict[str, Any] = {}
    R = run_on_log(obs, lg, evidence=ev)
    sigma = observer_noise_std(obs, mn, DetectorConfig().smoothing)
    jumps = glr_jumps(obs, ev)
    flags, det = detect(
        robot, lg, R, sigma, cov, BASE_STATE_SETTLE_S, velocity_bandwidth=tracker, jumps=jumps
    )
    return lg, R[:, : robot.n], R[:, robot.n :], sigma, flags, det


def base_arrays(log: Any) -> tuple[Array, Array, Array]:
    """q, base_quaternion, base_position of a log dictionary or RobotLog."""
    if isinstance(log, dict):
        return log["q"], log["base_quaternion"], log["base_position"]
    return log.q, log.base_quaternion, log.base_position


def base_frame_rows(
    rows: dict[str, list[Any]], clean: dict[str, Any], used: Any, k: int, p_true: Array,
    p_est: Array,
) -> None:  # fmt: skip
    """Append the error of a localized point in the base frame (true point in the true base
    frame, localized one in the estimated base frame: the estimate's pose error removed)
    and the estimated base pose's error at sample k (position m, rotation deg, yaw deg)."""
    from contact_residuals.dynamics.spatial import quaternion_to_rotation

    _, quat_est, pos_est = base_arrays(used)
    world_R_base = quaternion_to_rotation(clean["base_quaternion"][k])
    world_R_base_est = quaternion_to_rotation(quat_est[k])
    base_p_true = world_R_base.T @ (p_true - clean["base_position"][k])
    base_p_est = world_R_base_est.T @ (p_est - pos_est[k])
    rows.setdefault("err_base", []).append(
        float(np.linalg.norm(base_p_est - base_p_true)) if np.all(np.isfinite(p_est)) else np.inf
    )
    rows.setdefault("base_pos_err", []).append(
        float(np.linalg.norm(pos_est[k] - clean["base_position"][k]))
    )
    dR = world_R_base_est @ world_R_base.T
    cos = np.clip((np.trace(dR) - 1.0) / 2.0, -1.0, 1.0)
    rows.setdefault("base_rot_err_deg", []).append(float(np.degrees(np.arccos(cos))))
    rows.setdefault("base_yaw_err_deg", []).append(
        float(np.degrees(np.arctan2(dR[1, 0] - dR[0, 1], dR[0, 0] + dR[1, 1])))
    )


def push_details(rows: dict[str, list[Any]], count: int = 20) -> dict[str, Any]:
    """With per-push details (``--base-state imu``): the estimated base state's figures and
    the pushes not localized within 3 cm (link, force, onset, errors, delay)."""
    out: dict[str, Any] = {}
    err = np.array(rows["err"])
    if "err_base" in rows:
        eb = np.array(rows["err_base"])
        out["within_2cm_base_frame"] = float(np.mean(eb < 0.02))
        out["within_3cm_base_frame"] = float(np.mean(eb < 0.03))
        out["median_error_base_frame_m"] = float(np.median(eb))
        for key, name in (
            ("base_pos_err", "base_position_error_m"),
            ("base_rot_err_deg", "base_rotation_error_deg"),
            ("base_yaw_err_deg", "base_yaw_error_deg"),
        ):
            v = np.abs(np.array(rows[key]))
            out[f"median_{name}"] = float(np.median(v))
            out[f"max_{name}"] = float(np.max(v))
    if "t0" in rows:
        out["false_detections_after_release"] = int(np.sum(rows["fd_release"]))
        # rising edges between pushes, s after the previous release (first pushes: after the
        # log's start, the estimator's settle and convergence)
        later = [x for i, xs in enumerate(rows["fd_after"]) if not rows["first"][i] for x in xs]
        first = [x for i, xs in enumerate(rows["fd_after"]) if rows["first"][i] for x in xs]
        out["rising_edges_between_pushes_s_after_release"] = sorted(round(x, 3) for x in later)
        out["rising_edges_before_first_push_s"] = sorted(round(x, 3) for x in first)
        miss = np.flatnonzero(~(err < 0.03))
        out["misses_3cm"] = [
            {
                "link": str(rows["push_link"][i]),
                "force_N": round(float(rows["push_force"][i]), 1),
                "onset_s": round(float(rows["t0"][i]), 3),
                "error_cm": round(float(err[i]) * 100, 2) if np.isfinite(err[i]) else None,
                **(
                    {"error_base_frame_cm": round(float(rows["err_base"][i]) * 100, 2)}
                    if "err_base" in rows and np.isfinite(rows["err_base"][i])
                    else {}
                ),
                "body_ok": bool(rows["body"][i]),
                "force_error_N": round(float(rows["ferr"][i]), 2)
                if np.isfinite(rows["ferr"][i])
                else None,
                "delay_ms": round(float(rows["delay"][i]) * 1e3, 1)
                if np.isfinite(rows["delay"][i])
                else None,
            }
            for i in miss[:count]
        ]
    return out
