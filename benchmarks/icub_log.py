"""iCub recordings with motion capture (DILIGENT-KIO, Ramadoss et al., ICRA 2021) as robot logs.

The data are the public repository ami-iit/paper_ramadoss_2021_icra_proprioceptive-base-estimator
(BSD-3-Clause), ``matlab/resources/{walking,com-sinusoid}.mat`` (MATLAB v7.3 = HDF5, read with
h5py, an optional dependency of the benchmarks only: ``pip install h5py``) and
``matlab/resources/model.urdf`` (iCubGenova04). Keep them out of the repository, e.g. under
``/work/data/icub``.

What a recording holds (``main.m`` of that repository): ``estimatorJointsTime`` (s, ≈ 100 Hz,
gaps up to 27 ms), ``estimatorJointsPos`` / ``Vel`` (26 joints in the order of ``main.m``'s
``joints_list``, :data:`JOINTS`), the IMU on ``root_link_imu_acc`` (= the URDF frame
``root_link_imu_frame``): ``imuAcc`` (specific force, m/s²) and ``imuOmega`` (rad/s); each
sole's normal force only (``lfForceZ``, ``rfForceZ``, N; no tangential forces, no moments);
the Vicon pose of ``root_link``: ``linkBasePos`` (m, world) and ``linkBaseRot`` (iDynTree
RPY, world_R_base = Rz(yaw) Ry(pitch) Rx(roll)). The wrists are not in the log: they are
held at 0 (:data:`HELD_JOINTS`).

:func:`icub_log` returns the DESIGN.md robot-log keys without ``tau_motor`` and without the
``base_*`` keys (the base state is to be estimated; ``contact-residuals base-state``), with the
soles (``l_sole``, ``r_sole``) as the F/T frames (force (0, 0, f_z), moment 0), the Vicon as
``truth_base_position`` / ``truth_base_quaternion``. Usage::

    python benchmarks/icub_log.py /work/data/icub/walking.mat --out walking.npz
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["JOINTS", "HELD_JOINTS", "IMU_FRAME", "SOLES", "rpy_to_rotation", "icub_log"]

#: the joint columns of the recordings (``joints_list`` of the repository's ``matlab/main.m``)
JOINTS = (
    "neck_pitch", "neck_roll", "neck_yaw",
    "torso_pitch", "torso_roll", "torso_yaw",
    "l_shoulder_pitch", "l_shoulder_roll", "l_shoulder_yaw", "l_elbow",
    "r_shoulder_pitch", "r_shoulder_roll", "r_shoulder_yaw", "r_elbow",
    "l_hip_pitch", "l_hip_roll", "l_hip_yaw", "l_knee", "l_ankle_pitch", "l_ankle_roll",
    "r_hip_pitch", "r_hip_roll", "r_hip_yaw", "r_knee", "r_ankle_pitch", "r_ankle_roll",
)  # fmt: skip
#: joints of model.urdf the recordings do not hold (held at 0 rad)
HELD_JOINTS = tuple(f"{s}_wrist_{j}" for s in ("l", "r") for j in ("prosup", "pitch", "yaw"))
#: the IMU: ``root_link_imu_acc`` of the recordings is this URDF frame
IMU_FRAME = "root_link_imu_frame"
#: the soles, whose normal forces the recordings hold (lfForceZ, rfForceZ)
SOLES = ("l_sole", "r_sole")


def rpy_to_rotation(rpy: NDArray[np.float64]) -> NDArray[np.float64]:
    """(T, 3) iDynTree roll, pitch, yaw → (T, 3, 3) Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy[:, 0], rpy[:, 1], rpy[:, 2]
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    R = np.empty((len(rpy), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
    R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr
    R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = -sp, cp * sr, cp * cr
    return R


def _quaternions(R: NDArray[np.float64]) -> NDArray[np.float64]:
    from scipy.spatial.transform import Rotation

    return np.asarray(Rotation.from_matrix(R).as_quat())  # (x, y, z, w)


def read_mat(path: str | Path) -> dict[str, NDArray[np.float64]]:
    """The arrays of a recording (MATLAB v7.3), one row per sample."""
    try:
        import h5py
    except ImportError:  # pragma: no cover
        raise SystemExit("reading the iCub .mat files needs h5py: pip install h5py") from None
    names = ("estimatorJointsTime", "estimatorJointsPos", "estimatorJointsVel", "imuAcc",
             "imuOmega", "lfForceZ", "rfForceZ", "linkBasePos", "linkBaseRot")  # fmt: skip
    with h5py.File(path, "r") as f:
        return {k: np.asarray(f[k], dtype=float).T for k in names}


def icub_log(path: str | Path, robot_joints: tuple[str, ...] | None = None) -> dict[str, Any]:
    """A recording as robot-log keys (see the module docstring).

    Args:
        path: ``walking.mat`` or ``com-sinusoid.mat``.
        robot_joints: the model's joint names (default: :data:`JOINTS` + :data:`HELD_JOINTS`).

    Returns:
        ``time`` (from 0), ``joint_names``, ``q``, ``dq``, ``ft_frames``, ``ft_force``,
        ``ft_moment``, ``imu_*``, ``truth_base_position``, ``truth_base_quaternion``.
    """
    m = read_mat(path)
    names = robot_joints or (JOINTS + HELD_JOINTS)
    unknown = set(JOINTS) - set(names)
    if unknown:
        raise ValueError(f"the model lacks the recorded joints {sorted(unknown)}")
    col = {j: i for i, j in enumerate(JOINTS)}
    T = m["estimatorJointsTime"].shape[0]
    q = np.zeros((T, len(names)))
    dq = np.zeros((T, len(names)))
    for i, j in enumerate(names):
        if j in col:
            q[:, i] = m["estimatorJointsPos"][:, col[j]]
            dq[:, i] = m["estimatorJointsVel"][:, col[j]]
    t = m["estimatorJointsTime"][:, 0]
    ft_force = np.zeros((T, 2, 3))
    ft_force[:, 0, 2] = m["lfForceZ"][:, 0]
    ft_force[:, 1, 2] = m["rfForceZ"][:, 0]
    return {
        "time": t - t[0],
        "joint_names": np.array(names),
        "q": q,
        "dq": dq,
        "ft_frames": np.array(SOLES),
        "ft_force": ft_force,
        "ft_moment": np.zeros((T, 2, 3)),
        "imu_frame": np.array(IMU_FRAME),
        "imu_angular_velocity": m["imuOmega"],
        "imu_linear_acceleration": m["imuAcc"],
        "truth_base_position": m["linkBasePos"],
        "truth_base_quaternion": _quaternions(rpy_to_rotation(m["linkBaseRot"])),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mat", help="walking.mat or com-sinusoid.mat")
    ap.add_argument("--out", required=True, help="robot log .npz (no tau_motor, no base_*)")
    a = ap.parse_args()
    log = icub_log(a.mat)
    np.savez(a.out, **log)
    print(f"wrote {a.out} ({len(log['time'])} samples)")


if __name__ == "__main__":
    main()
