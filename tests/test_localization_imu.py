"""The localization benchmark's estimated-base residuals are those of ``estimate --noise
standard --base-state imu`` (the pipeline), and its base-frame errors remove the estimate's
pose error."""

from __future__ import annotations

import dataclasses

import numpy as np

from contact_residuals.dynamics.model import load_robot
from contact_residuals.dynamics.spatial import quaternion_to_rotation
from contact_residuals.io.log import log_from_dict
from contact_residuals.jobs.localization_benchmark import with_standard_noise
from contact_residuals.jobs.localization_imu import base_frame_rows, estimated_residuals
from contact_residuals.pipeline.estimation import estimate_log
from contact_residuals.sim import ForceProfile, ForceSpec, load_scenario, simulate
from contact_residuals.sim.scenario import STANDARD_IMU_NOISE


def test_estimated_residuals_are_the_pipelines() -> None:
    robot = load_robot("talos")
    sc = load_scenario("standing")
    push = ForceProfile("step", np.array([0.0, 20.0, -10.0]), np.zeros(3), t0=0.6, stop=1.0)
    sc = sc.with_(
        duration=1.2,
        robot="talos",
        seed=5,
        forces=(ForceSpec("arm_left_4_link", np.zeros(3), push),),
        imu=dataclasses.replace(sc.imu, noise=dict(STANDARD_IMU_NOISE), base_state=True),
    )
    clean = simulate(sc, robot=robot)
    noisy = with_standard_noise(clean, np.random.default_rng(0))
    used, ri, re, sigma, flags, _ = estimated_residuals(robot, noisy, True)
    out = estimate_log(
        robot, log_from_dict(noisy, robot), classical=False, localize=True, noise="standard",
        base_state="imu",
    )  # fmt: skip
    assert np.array_equal(ri, out["r_int"])
    assert np.array_equal(re, np.hstack([out["r_ext_moment"], out["r_ext_force"]]))
    assert np.array_equal(flags, out["contact_detected"]) and flags[700:990].all()
    assert np.array_equal(used.base_quaternion, out["base_quaternion"])
    # the estimate is not the given base state (which only gave its first yaw / position)
    assert 1e-5 < np.abs(used.base_position - clean["base_position"]).max() < 0.02
    assert sigma.shape == (robot.n + 6,) and np.all(sigma > 0)


def test_base_frame_rows_remove_the_pose_error() -> None:
    """A point localized exactly in the base frame of a wrong (shifted, yawed) estimate has
    a world error but no base-frame error; the pose errors are reported."""
    yaw = np.radians(2.0)
    quat_true = np.array([0.0, 0.0, 0.0, 1.0])
    quat_est = np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])
    pos_true, pos_est = np.array([0.1, 0.2, 1.0]), np.array([0.11, 0.2, 1.0])
    clean = {"base_quaternion": quat_true[None], "base_position": pos_true[None]}
    used = {
        "q": np.zeros((1, 1)),
        "base_quaternion": quat_est[None],
        "base_position": pos_est[None],
    }
    base_p = np.array([0.3, -0.2, 0.1])
    p_true = pos_true + base_p
    p_est = pos_est + quaternion_to_rotation(quat_est) @ base_p
    rows: dict[str, list[float]] = {}
    base_frame_rows(rows, clean, used, 0, p_true, p_est)
    assert rows["err_base"][0] < 1e-12
    assert np.linalg.norm(p_est - p_true) > 0.01
    assert np.isclose(rows["base_pos_err"][0], 0.01)
    assert np.isclose(rows["base_rot_err_deg"][0], 2.0)
    assert np.isclose(rows["base_yaw_err_deg"][0], 2.0)
