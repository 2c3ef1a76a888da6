"""CSV logs: round trip, residuals equal to the npz path, joint matching, bad input."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
import warnings
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from contact_residuals import ContactResidualsError, load_robot
from contact_residuals.cli import main
from contact_residuals.io.csv_log import log_to_columns, read_csv, write_csv
from contact_residuals.io.estimate import read_estimate
from contact_residuals.io.log import log_from_dict
from contact_residuals.pipeline.estimation import estimate_log
from contact_residuals.sim import load_scenario, simulate


@cache
def robot() -> Any:
    return load_robot("talos")


@cache
def sim_log() -> dict[str, np.ndarray]:
    return simulate(load_scenario("shoulder-sine").with_(duration=1.2), robot=robot())


def with_imu(log: Any) -> Any:
    imu = {
        "imu_frame": "imu_link",
        "imu_angular_velocity": log.base_angular_velocity + 0.1,
        "imu_linear_acceleration": np.tile([0.0, 0.0, 9.81], (len(log), 1)),
    }
    return type(log)(**{**log.__dict__, **imu})


def test_round_trip_and_residuals(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = with_imu(log_from_dict(sim_log(), robot()))
    p = write_csv(tmp_path / "log.csv", log)
    header = [ln for ln in p.read_text().splitlines() if not ln.startswith("#")][0].split(",")
    assert header[0] == "time" and "q/leg_left_1_joint" in header
    assert "ft/left_sole_link/force_x" in header and "ft/right_sole_link/moment_z" in header
    assert "imu/imu_link/angular_velocity_x" in header and "base/quaternion_w" in header
    back = read_csv(p, robot())
    for key in ("time", "q", "dq", "tau_motor", "base_quaternion", "ft_force", "ft_moment"):
        np.testing.assert_array_equal(getattr(back, key), getattr(log, key), err_msg=key)
    np.testing.assert_array_equal(back.base_position, log.base_position)
    np.testing.assert_array_equal(back.imu_angular_velocity, log.imu_angular_velocity)
    assert back.imu_frame == "imu_link"
    assert back.metadata == log.metadata  # "# metadata:" line: the torque hold survives
    a = estimate_log(robot(), log)
    b = estimate_log(robot(), back)
    for k in ("r_int", "r_ext_force", "r_ext_moment", "r_classical"):
        np.testing.assert_array_equal(a[k], b[k])
    out = tmp_path / "est.npz"
    rc = main(["estimate", str(p), "--robot", "talos", "--no-classical", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    np.testing.assert_array_equal(read_estimate(out)["r_int"], a["r_int"])


def test_column_order_and_extra_joints(tmp_path: Path) -> None:
    log = log_from_dict(sim_log(), robot())
    names, table = log_to_columns(log)
    rng = np.random.default_rng(0)
    perm = rng.permutation(len(names))
    names = [names[i] for i in perm] + ["q/finger", "dq/finger", "tau/finger"]
    table = np.concatenate([table[:, perm], np.zeros((len(log), 3))], axis=1)
    p = tmp_path / "shuffled.csv"
    with open(p, "w") as f:
        f.write(",".join(names) + "\n")
        np.savetxt(f, table, delimiter=",", fmt="%.17g")
    with pytest.warns(UserWarning, match="finger"):
        back = read_csv(p, robot())
    assert back.joint_names == robot().joint_names
    np.testing.assert_array_equal(back.q, log.q)
    np.testing.assert_array_equal(back.ft_moment, log.ft_moment)


def _write(tmp_path: Path, edit: Any) -> Path:
    log = log_from_dict(sim_log(), robot())
    names, table = log_to_columns(log)
    names, table = edit(list(names), table.copy())
    p = tmp_path / "bad.csv"
    with open(p, "w") as f:
        f.write(",".join(names) + "\n")
        np.savetxt(f, table, delimiter=",", fmt="%.17g")
    return p


def _drop(col: str) -> Any:
    def edit(names: list[str], table: np.ndarray) -> tuple[list[str], np.ndarray]:
        i = names.index(col)
        return names[:i] + names[i + 1 :], np.delete(table, i, axis=1)

    return edit


def _set(col: str, row: int, value: float) -> Any:
    def edit(names: list[str], table: np.ndarray) -> tuple[list[str], np.ndarray]:
        table[row, names.index(col)] = value
        return names, table

    return edit


def _rename(old: str, new: str) -> Any:
    def edit(names: list[str], table: np.ndarray) -> tuple[list[str], np.ndarray]:
        names[names.index(old)] = new
        return names, table

    return edit


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (_set("ft/left_sole_link/force_z", 300, np.nan), "'ft/left_sole_link/force_z' is NaN"),
        (_set("time", 500, 0.1), "time is not strictly increasing at sample 500"),
        (
            lambda n, t: _drop("tau/head_2_joint")(
                *_drop("dq/head_2_joint")(*_drop("q/head_2_joint")(n, t))
            ),
            "1 joint(s) of robot 'talos' missing: head_2_joint",
        ),
        (_drop("tau/head_1_joint"), "missing column 'tau/head_1_joint'"),
        (_rename("base/quaternion_w", "base/quat_w"), "unknown column 'base/quat_w'"),
        (_rename("time", "t"), "no 'time' column"),
        (_rename("ft/left_sole_link/force_x", "ft/nowhere/force_x"), "missing column"),
    ],
)
def test_bad_csv(
    tmp_path: Path, edit: Any, needle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    p = _write(tmp_path, edit)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(ContactResidualsError, match=None) as exc:
            read_csv(p, robot())
    assert needle in str(exc.value)
    out = tmp_path / "e.npz"
    rc = main(["estimate", str(p), "--robot", "talos", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("error: ") and not out.exists()


def test_truncated_and_unknown_frames(tmp_path: Path) -> None:
    log = log_from_dict(sim_log(), robot())
    p = write_csv(tmp_path / "log.csv", log)
    text = p.read_text()
    p.write_text(text[: len(text) // 2])
    with pytest.raises(ContactResidualsError, match=r"line \d+ has \d+ values .* \(truncated\?\)"):
        read_csv(p, robot())
    p = _write(tmp_path, _set("q/leg_left_1_joint", 3, 0.0))
    p.write_text(p.read_text().replace("ft/left_sole_link/", "ft/no_link/"))
    with pytest.raises(ContactResidualsError, match="'no_link' is not a frame"):
        read_csv(p, robot())
    p.write_text("time,q/a\n0.0,abc\n")
    with pytest.raises(ContactResidualsError, match="column 'q/a': 'abc' is not a number"):
        read_csv(p)
