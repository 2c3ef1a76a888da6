"""The base-state estimator on a real humanoid: iCub recordings with motion capture (issue 28).

Two recordings of DILIGENT-KIO (Ramadoss et al., ICRA 2021; data and model: see
``benchmarks/icub_log.py``): ``com-sinusoid`` (20 s, both feet down, the CoM moving) and
``walking`` (12 s). The estimator (:func:`~contact_residuals.base_state.estimate_base_state`,
default settings, the soles' normal forces as F/T forces, no moments) and a plain leg odometry
(the more loaded sole held still in the world, encoders only: no IMU, no filter; Pinocchio's
kinematics) are compared with the Vicon pose of ``root_link``. The Vicon is the truth, never an
input beyond the first sample's yaw and position.

Figures: base-frame velocity error RMS (norm; the truth is the slope of a line fitted to the
Vicon positions within ± 50 ms, so "vs filtered truth"), tilt error RMS / max (angle between
the estimated and true world z in the base frame: yaw-free), position error at the end,
non-finite samples, and stance: the fraction of the samples where a sole carries ≥ 20 % of
the weight (stance expected) or < 2 % (swing expected) on which the estimator's stance flag
(the feet it fused) agrees.

Goals: no non-finite output; velocity error ≤ 0.5 × the leg odometry's; tilt ≤ 0.5° RMS;
position ≤ 10 cm after the walk; stance right on ≥ 99 % of those samples.

Usage: python benchmarks/bench_icub.py [DATA_DIR] (default /work/data/icub: walking.mat,
com-sinusoid.mat, model.urdf)
"""

from __future__ import annotations

import argparse
import sys
import time as _time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

sys.path.insert(0, str(Path(__file__).resolve().parent))

from icub_log import icub_log  # noqa: E402

from contact_residuals.base_state import BaseStateNoise, estimate_base_state  # noqa: E402
from contact_residuals.dynamics.model import RobotModel  # noqa: E402
from contact_residuals.dynamics.spatial import quaternion_to_rotation  # noqa: E402
from contact_residuals.io.clock import log_times  # noqa: E402

Array = NDArray[np.float64]
RECORDINGS = ("com-sinusoid", "walking")


def rotations(quat: Array) -> Array:
    return np.array([quaternion_to_rotation(x) for x in quat])


def truth_velocity(time: Array, pos: Array, R: Array, half_window: float = 0.05) -> Array:
    """(T, 3) base-frame velocity of the Vicon: the slope of a straight line fitted to the
    positions within ± ``half_window`` s of each sample (by time: the recordings' samples come
    in bursts, 0.05 ms apart, between gaps of up to 170 ms)."""
    v = np.zeros_like(pos)
    lo = np.searchsorted(time, time - half_window)
    hi = np.searchsorted(time, time + half_window, side="right")
    for i in range(len(time)):
        a, b = lo[i], hi[i]
        if b - a < 3:
            a, b = max(0, i - 1), min(len(time), i + 2)
        tt = time[a:b] - time[a:b].mean()
        v[i] = tt @ (pos[a:b] - pos[a:b].mean(axis=0)) / (tt @ tt)
    return np.einsum("tji,tj->ti", R, v)


def leg_odometry(robot: RobotModel, log: dict[str, Any], R0: Array, p0: Array) -> dict[str, Array]:
    """The more loaded sole held still in the world; base pose and twist from the encoders.

    The first held sole starts level, at the yaw of ``R0`` (world_R_base) and with the base at
    ``p0``; when the other sole becomes the more loaded, it is held where the odometry has it.

    Returns base_rotation (T, 3, 3), base_position (T, 3), base_linear_velocity (T, 3, F0).
    """
    import pinocchio as pin

    pm = robot.pinocchio_model
    pd = pm.createData()
    ids = [pm.getFrameId(f) for f in log["ft_frames"]]
    T = len(log["time"])
    out_R, out_p, out_v = np.zeros((T, 3, 3)), np.zeros((T, 3)), np.zeros((T, 3))
    from contact_residuals.dynamics.state import RobotState

    world_T_foot = None
    held = -1
    for t in range(T):
        st = RobotState(log["q"][t], log["dq"][t], np.array([0, 0, 0, 1.0]), np.zeros(3),
                        np.zeros(3), np.zeros(3))  # fmt: skip
        qp, vp = robot.pinocchio_configuration(st)
        pin.forwardKinematics(pm, pd, qp, vp)
        pin.updateFramePlacements(pm, pd)
        j = int(np.argmax(log["ft_force"][t, :, 2]))
        base_T_foot = pd.oMf[ids[j]]  # base at the identity: F0 coordinates
        if world_T_foot is None:  # level sole, the Vicon's yaw and position (no tilt)
            Rf = R0 @ base_T_foot.rotation
            yaw = np.arctan2(Rf[1, 0], Rf[0, 0])
            Rz = np.array(
                [[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]]
            )
            world_T_foot = pin.SE3(Rz, np.zeros(3))
            world_T_foot.translation = p0 - (world_T_foot * base_T_foot.inverse()).translation
        elif j != held:  # the other sole takes over: anchor it where the odometry has it
            world_T_foot = pin.SE3(out_R[t - 1], out_p[t - 1]) * base_T_foot
        held = j
        world_T_base = world_T_foot * base_T_foot.inverse()
        out_R[t], out_p[t] = world_T_base.rotation, world_T_base.translation
        # foot still: 0 = v_F + ω0 × p_F + v0 (F0, the foot's velocity relative to the base)
        vf = pin.getFrameVelocity(pm, pd, ids[j], pin.LOCAL_WORLD_ALIGNED)
        w0 = -vf.angular
        out_v[t] = -vf.linear - np.cross(w0, base_T_foot.translation)
    return {"base_rotation": out_R, "base_position": out_p, "base_linear_velocity": out_v}


def tilt_deg(R_est: Array, R_true: Array) -> Array:
    """(T,) angle (°) between the estimated and true world z axes seen from the base."""
    ze, zt = R_est[:, 2, :], R_true[:, 2, :]
    c = np.clip(np.einsum("ti,ti->t", ze, zt), -1.0, 1.0)
    return np.degrees(np.arccos(c))


def stance_agreement(
    ft_force: Array, stance: NDArray[np.bool_], weight: float
) -> tuple[float, int]:
    """Fraction of the clear samples (a sole ≥ 20 % of the weight or < 2 %) the flags agree."""
    fz = ft_force[:, :, 2]
    on, off = fz >= 0.2 * weight, fz < 0.02 * weight
    n = int(on.sum() + off.sum())
    ok = int((stance & on).sum() + (~stance & off).sum())
    return ok / max(n, 1), n


def rms(x: Array) -> float:
    return float(np.sqrt(np.mean(x**2)))


def evaluate(
    robot: RobotModel, name: str, data: Path, clock_mode: str = "auto", **options: Any
) -> dict[str, Any]:
    log = icub_log(data / f"{name}.mat", robot.joint_names)
    # the rows' sample times from the clock model, as ``base-state`` / ``estimate`` read an
    # npz log (``--clock auto``): com-sinusoid's logger stalls and delivers in bursts
    t, clock = log_times(log["time"], clock_mode)
    log["time"] = t
    R_true = rotations(log["truth_base_quaternion"])
    p_true = log["truth_base_position"]
    v_true = truth_velocity(t, p_true, R_true)
    t0 = _time.perf_counter()
    est = estimate_base_state(
        robot, t, log["q"], log["dq"], str(log["imu_frame"]), log["imu_angular_velocity"],
        log["imu_linear_acceleration"], list(log["ft_frames"]), log["ft_force"],
        initial_quaternion=log["truth_base_quaternion"][0], initial_position=p_true[0],
        ft_moment=log["ft_moment"], **options,
    )  # fmt: skip
    wall = _time.perf_counter() - t0
    finite = np.isfinite(
        np.concatenate([est[k] for k in ("base_quaternion", "base_linear_velocity",
                                         "base_angular_velocity", "base_position")], axis=1)
    ).all(axis=1)  # fmt: skip
    R_est = rotations(np.where(finite[:, None], est["base_quaternion"], [0, 0, 0, 1.0]))
    lo = leg_odometry(robot, log, R_true[0], p_true[0])
    weight = robot.total_mass * 9.81
    agree, nclear = stance_agreement(log["ft_force"], est["stance"], weight)
    ev = np.linalg.norm(est["base_linear_velocity"] - v_true, axis=1)
    eo = np.linalg.norm(lo["base_linear_velocity"] - v_true, axis=1)
    # the Vicon's own glitches: a jump faster than 0.8 m/s between two samples (the walk:
    # 18 of them, the pose frozen, then 5 cm in 40 ms); ± 0.1 s around each left out
    step = np.r_[0.0, np.linalg.norm(np.diff(p_true, axis=0), axis=1) / np.diff(t)]
    glitch = np.zeros(len(t), dtype=bool)
    for k in np.flatnonzero(step > 0.8):
        glitch[np.abs(t - t[k]) <= 0.1] = True
    tilt = tilt_deg(R_est, R_true)
    return {
        "samples": len(t),
        "nonfinite": int((~finite).sum()),
        "speed": rms(np.linalg.norm(v_true, axis=1)),
        "v_est": rms(ev[finite]) if finite.any() else np.nan,
        "v_legodo": rms(eo),
        "v_est_no_glitch": rms(ev[finite & ~glitch]) if (finite & ~glitch).any() else np.nan,
        "v_legodo_no_glitch": rms(eo[~glitch]) if (~glitch).any() else np.nan,
        "glitch_share": float(glitch.mean()),
        "tilt_rms": rms(tilt[finite]) if finite.any() else np.nan,
        "tilt_max": float(tilt[finite].max()) if finite.any() else np.nan,
        "tilt_legodo": rms(tilt_deg(lo["base_rotation"], R_true)),
        "pos_end": float(np.linalg.norm(est["base_position"][-1] - p_true[-1])),
        "pos_end_legodo": float(np.linalg.norm(lo["base_position"][-1] - p_true[-1])),
        "stance": agree,
        "stance_n": nclear,
        "wall_s": wall,
        "clock": f"{clock.mode} ({clock.reason})",
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", nargs="?", default="/work/data/icub", help="folder of the data")
    ap.add_argument(
        "--set",
        nargs="*",
        default=[],
        metavar="NAME=VALUE",
        help="BaseStateEstimator options (numbers) other than the defaults, e.g. "
        "velocity_bandwidth=0",
    )
    ap.add_argument("--recordings", nargs="+", default=list(RECORDINGS))
    ap.add_argument(
        "--clock", default="auto", choices=("auto", "regular", "stamps"),
        help="the rows' sample times (io.clock; stamps: as recorded)",
    )  # fmt: skip
    a = ap.parse_args()
    data = Path(a.data)
    options: dict[str, Any] = {}
    noise: dict[str, float] = {}
    for k, v in (item.split("=", 1) for item in a.set):
        if k.startswith("noise."):
            noise[k[6:]] = float(v)
        else:
            options[k] = float(v)
    if noise:
        options["noise"] = BaseStateNoise(**noise)
    robot = RobotModel.from_urdf(data / "model.urdf")
    rows = {name: evaluate(robot, name, data, a.clock, **options) for name in a.recordings}
    print(
        "| recording | samples | non-finite | speed mm/s | v err mm/s est / leg odo "
        "| tilt RMS (max) ° est / leg odo | end position cm est / leg odo | stance right "
        "| clock | v err without the Vicon's jumps (share left out) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, r in rows.items():
        print(
            f"| {name} | {r['samples']} | {r['nonfinite']} | {1e3 * r['speed']:.0f} "
            f"| {1e3 * r['v_est']:.1f} / {1e3 * r['v_legodo']:.1f} "
            f"| {r['tilt_rms']:.2f} ({r['tilt_max']:.2f}) / {r['tilt_legodo']:.2f} "
            f"| {1e2 * r['pos_end']:.1f} / {1e2 * r['pos_end_legodo']:.1f} "
            f"| {100 * r['stance']:.2f} % of {r['stance_n']} | {r['clock']} "
            f"| {1e3 * r['v_est_no_glitch']:.1f} / {1e3 * r['v_legodo_no_glitch']:.1f} "
            f"({100 * r['glitch_share']:.1f} %) |"
        )


if __name__ == "__main__":
    main()
