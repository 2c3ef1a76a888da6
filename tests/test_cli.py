"""The command line: every user error is one ``error:`` line, exit 2, and no output file."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from helpers import make_estimate, make_log

from contact_residuals import load_robot
from contact_residuals.cli import main
from contact_residuals.commands import parse_gains
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.estimate import read_estimate
from contact_residuals.io.log import read_log

T = 6
KEEP = b"pre-existing output"


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return load_robot("talos")


def save_raw(path: Path, data: dict[str, Any]) -> Path:
    with open(path, "wb") as f:
        np.savez(f, **data)
    return path


def run_main(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    rc = main(argv)
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


def assert_user_error(rc: int, err: str, contains: str = "") -> None:
    assert rc == 2, err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: "), err
    assert "Traceback" not in err
    assert contains in lines[0], err


# ---------------------------------------------------------------------------- bad inputs
def _log_with(robot: RobotModel, change: Callable[[dict[str, Any]], Any]) -> dict[str, Any]:
    log = make_log(robot, T=T)
    change(log)
    return log


def _rename_joint(log: dict[str, Any]) -> None:
    log["joint_names"] = log["joint_names"].copy()
    log["joint_names"][0] = "bogus_joint"


def _drop_joint(log: dict[str, Any]) -> None:
    log["joint_names"] = log["joint_names"][1:]
    for key in ("q", "dq", "tau_motor", "truth_tau_int"):
        log[key] = log[key][:, 1:]


BAD_LOGS: dict[str, tuple[Callable[[dict[str, Any]], Any], str]] = {
    "nan-q": (lambda d: d["q"].__setitem__((2, 3), np.nan), "q contains NaN at sample 2"),
    "inf-ft": (lambda d: d["ft_moment"].__setitem__((1, 0, 2), np.inf), "ft_moment contains Inf"),
    "nan-base": (
        lambda d: d["base_linear_velocity"].__setitem__((4, 0), np.nan),
        "base_linear_velocity contains NaN at sample 4",
    ),
    "shape": (lambda d: d.__setitem__("dq", np.zeros((T, 5))), "dq has shape (6, 5)"),
    "missing-key": (lambda d: d.pop("tau_motor"), "missing key 'tau_motor'"),
    "time-decreasing": (
        lambda d: d["time"].__setitem__(3, -1.0),
        "not strictly increasing at sample 3",
    ),
    "time-repeated": (
        lambda d: d["time"].__setitem__(3, d["time"][2]),
        "not strictly increasing at sample 3 (repeated",
    ),
    "quaternion": (lambda d: d["base_quaternion"].__setitem__((2, 3), 2.0), "base_quaternion"),
    "unknown-joint": (_rename_joint, "'bogus_joint'"),
    "missing-joint": (_drop_joint, "'leg_left_1_joint'"),
    "unknown-frame": (
        lambda d: d.__setitem__("ft_frames", np.array(["left_sole_link", "moon"])),
        "'moon'",
    ),
}


@pytest.mark.parametrize("preexisting", [False, True])
@pytest.mark.parametrize("case", sorted(BAD_LOGS))
def test_estimate_bad_log(
    tmp_path: Path,
    robot: RobotModel,
    capsys: pytest.CaptureFixture[str],
    case: str,
    preexisting: bool,
) -> None:
    change, expected = BAD_LOGS[case]
    log = save_raw(tmp_path / "log.npz", _log_with(robot, change))
    out = tmp_path / "out" / "est.npz"
    if preexisting:
        out.parent.mkdir()
        out.write_bytes(KEEP)
    rc, _, err = run_main(["estimate", str(log), "--robot", "talos", "--out", str(out)], capsys)
    assert_user_error(rc, err, expected)
    if preexisting:
        assert out.read_bytes() == KEEP
        assert sorted(p.name for p in out.parent.iterdir()) == ["est.npz"]
    else:
        assert not out.parent.exists()


BAD_FILES: dict[str, bytes] = {
    "text": b"time,q\n0.0,1.0\n",
    "empty": b"",
    "truncated": b"",  # filled in below from a real log
    "pickle": b"",  # filled in below
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_estimate_bad_file(
    tmp_path: Path, robot: RobotModel, capsys: pytest.CaptureFixture[str], case: str
) -> None:
    p = tmp_path / "log.npz"
    if case == "truncated":
        save_raw(p, make_log(robot, T=T))
        p.write_bytes(p.read_bytes()[:3000])
    elif case == "pickle":
        log = make_log(robot, T=T)
        log["ft_frames"] = np.array(list(log["ft_frames"]), dtype=object)
        np.savez(p, **log)
    else:
        p.write_bytes(BAD_FILES[case])
    out = tmp_path / "est.npz"
    rc, _, err = run_main(["estimate", str(p), "--robot", "talos", "--out", str(out)], capsys)
    assert_user_error(rc, err, str(p))
    assert not out.exists()


@pytest.fixture
def good_log(tmp_path: Path, robot: RobotModel) -> Path:
    return save_raw(tmp_path / "log.npz", make_log(robot, T=T))


@pytest.mark.parametrize(
    ("extra", "expected"),
    [
        (["--gain-int", "0"], "--gain-int gains must be positive"),
        (["--gain-int", "-5"], "--gain-int gains must be positive"),
        (["--gain-int", "abc"], "--gain-int expects a positive number"),
        (["--gain-int", "nan"], "must be positive"),
        (["--gain-int", "1,2,3"], "--gain-int has 3 values, expected 1 or 32"),
        (["--gain-ext", "1,2,3,4,5"], "--gain-ext has 5 values, expected 1 or 6"),
        (["--gain-ext", "1,,2"], "--gain-ext expects"),
    ],
)
def test_estimate_bad_gains(
    tmp_path: Path,
    good_log: Path,
    capsys: pytest.CaptureFixture[str],
    extra: list[str],
    expected: str,
) -> None:
    out = tmp_path / "est.npz"
    argv = ["estimate", str(good_log), "--robot", "talos", "--out", str(out), *extra]
    rc, _, err = run_main(argv, capsys)
    assert_user_error(rc, err, expected)
    assert not out.exists()


def test_estimate_bad_robot_and_paths(
    tmp_path: Path, good_log: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "est.npz"
    cases = [
        (["--robot", "nao", "--out", str(out)], "unknown robot 'nao'"),
        (["--robot", str(tmp_path / "missing.urdf"), "--out", str(out)], "not found"),
        (["--robot", "talos", "--out", str(good_log)], "is the input file"),
        (["--robot", "talos", "--out", str(tmp_path)], "is a directory"),
        (["--robot", "talos"], "required: --out"),
        (["--out", str(out)], "required: --robot"),
    ]
    for extra, expected in cases:
        rc, _, err = run_main(["estimate", str(good_log), *extra], capsys)
        assert_user_error(rc, err, expected)
        assert not out.exists()
    before = good_log.read_bytes()
    assert good_log.read_bytes() == before
    rc, _, err = run_main(
        ["estimate", str(tmp_path / "nope.npz"), "--robot", "talos", "--out", str(out)], capsys
    )
    assert_user_error(rc, err, "log file not found")


def test_usage_errors(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    for argv, expected in [
        ([], "COMMAND"),
        (["frobnicate"], "invalid choice"),
        (["demo", "--duration", "0"], "positive"),
        (["demo", "--duration", "x"], "positive"),
        (["demo", "--robot", "nao", "--out", str(tmp_path / "d")], "unknown robot"),
        (["simulate", str(tmp_path / "none.toml"), "--out", "x.npz"], "scenario file not found"),
        (["simulate", "walk", "--out", "x.npz", "--seed", "-1"], "non-negative"),
        (["benchmark", "--robot", "nao"], "unknown robot"),
        (["list-robots", "--bogus"], "unrecognized arguments"),
    ]:
        rc, _, err = run_main(argv, capsys)
        assert_user_error(rc, err, expected)
    assert not (tmp_path / "d").exists()


def test_simulate_output_is_scenario(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scen = tmp_path / "s.toml"
    scen.write_text("duration = 1.0\n")
    rc, _, err = run_main(["simulate", str(scen), "--out", str(scen)], capsys)
    assert_user_error(rc, err, "is the input file")
    assert scen.read_text() == "duration = 1.0\n"


def test_demo_out_is_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "file"
    f.write_bytes(KEEP)
    rc, _, err = run_main(["demo", "--out", str(f)], capsys)
    assert_user_error(rc, err, "not a directory")
    assert f.read_bytes() == KEEP


def test_help_and_list_robots(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = run_main(["--help"], capsys)
    assert rc == 0 and "estimate" in out
    rc, out, _ = run_main(["estimate", "--help"], capsys)
    assert rc == 0 and "--gain-int" in out and "--localize" in out
    rc, out, err = run_main(["list-robots"], capsys)
    assert rc == 0 and err == ""
    rows = {line.split()[0]: line for line in out.splitlines()}
    assert list(rows) == [
        "anymal-c", "b1-z1", "g1", "go2", "icub", "panda", "romeo", "solo12", "talos",
        "ur10", "ur5",
    ]  # fmt: skip
    for arm in ("panda", "ur10", "ur5"):
        assert "fixed" in rows[arm], rows[arm]
    for quadruped in ("anymal-c", "b1-z1", "go2", "solo12"):
        assert "feet (point)" in rows[quadruped] and "no foot F/T" in rows[quadruped]


def test_parse_gains() -> None:
    assert parse_gains("50", "--g") == 50.0
    np.testing.assert_array_equal(parse_gains("1, 2,3", "--g"), [1.0, 2.0, 3.0])
    for bad in ("", "0", "-1", "inf", "1,0", "a,b"):
        with pytest.raises(ContactResidualsError):
            parse_gains(bad, "--g")


# ---------------------------------------------------------------------------- wiring (fakes)
def _fake_module(monkeypatch: pytest.MonkeyPatch, name: str, **attrs: Any) -> None:
    mod = types.ModuleType(name)
    for key, value in attrs.items():
        setattr(mod, key, value)
    monkeypatch.setitem(sys.modules, name, mod)


def test_estimate_wiring(
    tmp_path: Path,
    robot: RobotModel,
    good_log: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    calls: list[dict[str, Any]] = []

    def estimate_log(robot_: RobotModel, log: Any, **kwargs: Any) -> dict[str, Any]:
        calls.append({"robot": robot_, "log": log, **kwargs})
        return make_estimate(robot_, T=len(log))

    _fake_module(monkeypatch, "contact_residuals.pipeline.estimation", estimate_log=estimate_log)
    out = tmp_path / "new" / "est.npz"
    argv = ["estimate", str(good_log), "--robot", "talos", "--out", str(out)]
    rc, stdout, err = run_main([*argv, "--gain-int", "20", "--gain-ext", "1,2,3,4,5,6"], capsys)
    assert rc == 0, err
    assert str(out) in stdout
    (call,) = calls
    assert call["robot"].joint_names == robot.joint_names
    assert call["log"].joint_names == robot.joint_names
    opts = call["options"]
    assert opts.gain_internal == 20.0
    np.testing.assert_array_equal(opts.gain_external, [1, 2, 3, 4, 5, 6])
    assert opts.classical is True and opts.localize is False
    assert call["progress"] is False  # stderr is not a TTY under pytest
    assert read_estimate(out)["r_int"].shape == (T, robot.n)
    rc, _, err = run_main(["--progress", *argv, "--no-classical", "--localize"], capsys)
    assert rc == 0, err
    assert calls[-1]["options"].classical is False and calls[-1]["options"].localize is True
    assert calls[-1]["progress"] is True
    assert calls[-1]["options"].gain_internal == 50.0  # the library's defaults
    rc, _, err = run_main([*argv, "--no-progress"], capsys)
    assert rc == 0 and calls[-1]["progress"] is False


def test_estimate_invalid_result_writes_nothing(
    tmp_path: Path,
    robot: RobotModel,
    good_log: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def estimate_log(robot_: RobotModel, log: Any, **kwargs: Any) -> dict[str, Any]:
        est = make_estimate(robot_, T=len(log))
        est["r_int"][1, 1] = np.nan
        return est

    _fake_module(monkeypatch, "contact_residuals.pipeline.estimation", estimate_log=estimate_log)
    out = tmp_path / "est.npz"
    out.write_bytes(KEEP)
    argv = ["estimate", str(good_log), "--robot", "talos", "--out", str(out)]
    rc, _, err = run_main(argv, capsys)
    assert_user_error(rc, err, "r_int contains NaN at sample 1")
    assert out.read_bytes() == KEEP
    assert sorted(p.name for p in tmp_path.iterdir()) == ["est.npz", "log.npz"]


@pytest.mark.parametrize("debug", ["", "before", "after"])
def test_internal_error(
    tmp_path: Path,
    good_log: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    debug: str,
) -> None:
    def estimate_log(robot_: RobotModel, log: Any, **kwargs: Any) -> dict[str, Any]:
        raise RuntimeError("boom\nsecond line")

    _fake_module(monkeypatch, "contact_residuals.pipeline.estimation", estimate_log=estimate_log)
    out = tmp_path / "est.npz"
    argv = ["estimate", str(good_log), "--robot", "talos", "--out", str(out)]
    if debug:
        argv = ["--debug", *argv] if debug == "before" else [*argv, "--debug"]
    rc, _, err = run_main(argv, capsys)
    assert rc == 1
    last = err.splitlines()[-1]
    assert last.startswith("internal error: RuntimeError: boom second line")
    assert "--debug" in last
    assert ("Traceback" in err) is bool(debug)
    if not debug:
        assert len(err.splitlines()) == 1
    assert not out.exists()


def test_interrupt_and_missing_module(
    tmp_path: Path,
    good_log: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def estimate_log(robot_: RobotModel, log: Any, **kwargs: Any) -> dict[str, Any]:
        raise KeyboardInterrupt

    out = tmp_path / "est.npz"
    argv = ["estimate", str(good_log), "--robot", "talos", "--out", str(out)]
    _fake_module(monkeypatch, "contact_residuals.pipeline.estimation", estimate_log=estimate_log)
    rc, _, err = run_main(argv, capsys)
    assert_user_error(rc, err, "interrupted")
    monkeypatch.setitem(
        sys.modules, "contact_residuals.pipeline.estimation", None
    )  # not importable
    rc, _, err = run_main(argv, capsys)
    assert_user_error(rc, err, "contact_residuals.pipeline.estimation is missing")
    _fake_module(
        monkeypatch, "contact_residuals.pipeline.estimation"
    )  # module without the function
    rc, _, err = run_main(argv, capsys)
    assert_user_error(rc, err, "estimate_log is missing")
    assert not out.exists()


def test_simulate_wiring(
    tmp_path: Path,
    robot: RobotModel,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    seen: dict[str, Any] = {}

    def load_scenario(path_or_name: str) -> dict[str, Any]:
        seen["path"] = path_or_name
        return {"duration": 1.0, "seed": 0}

    def simulate(scenario: dict[str, Any], progress: bool = False) -> dict[str, Any]:
        seen["scenario"], seen["progress"] = scenario, progress
        return make_log(robot, T=T)

    _fake_module(
        monkeypatch, "contact_residuals.sim", load_scenario=load_scenario, simulate=simulate
    )
    scen = tmp_path / "s.toml"
    scen.write_text("")
    out = tmp_path / "logs" / "log.npz"
    argv = ["simulate", str(scen), "--out", str(out), "--duration", "0.5", "--seed", "3"]
    rc, _, err = run_main(argv, capsys)
    assert rc == 0, err
    assert seen["path"] == str(scen)
    assert seen["scenario"] == {"duration": 0.5, "seed": 3}
    assert read_log(out, robot).n == robot.n

    # A simulator producing an invalid log: error, nothing written.
    def bad_simulate(scenario: Any, progress: bool = False) -> dict[str, Any]:
        log = make_log(robot, T=T)
        log["time"][2] = log["time"][1]
        return log

    _fake_module(
        monkeypatch, "contact_residuals.sim", load_scenario=load_scenario, simulate=bad_simulate
    )
    out2 = tmp_path / "log2.npz"
    rc, _, err = run_main(["simulate", str(scen), "--out", str(out2)], capsys)
    assert_user_error(rc, err, "not strictly increasing at sample 2")
    assert not out2.exists()


def test_demo_wiring(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    seen: dict[str, Any] = {}

    def run_demo(robot: str, out_dir: Path, duration: float | None, progress: bool) -> Path:
        seen.update(robot=robot, out_dir=out_dir, duration=duration, progress=progress)
        return out_dir

    _fake_module(monkeypatch, "contact_residuals.experiments.report", run_demo=run_demo)
    argv = ["demo", "--out", str(tmp_path / "d"), "--duration", "2", "--no-progress"]
    rc, _, err = run_main(argv, capsys)
    assert rc == 0, err
    assert seen == {"robot": "talos", "out_dir": tmp_path / "d", "duration": 2.0, "progress": False}
    monkeypatch.setitem(sys.modules, "contact_residuals.experiments.report", None)
    rc, _, err = run_main(["demo", "--out", str(tmp_path / "d")], capsys)
    assert_user_error(rc, err, "the demo is not available")


def test_estimate_end_to_end(
    tmp_path: Path, robot: RobotModel, good_log: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """With the real estimator (skipped until contact_residuals.pipeline.estimation exists)."""
    pytest.importorskip("contact_residuals.pipeline.estimation")
    out = tmp_path / "est.npz"
    argv = ["estimate", str(good_log), "--robot", "talos", "--out", str(out), "--no-classical"]
    rc, _, err = run_main(argv, capsys)
    assert rc == 0, err
    est = read_estimate(out, robot)
    assert est["r_int"].shape == (T, robot.n)


# ---------------------------------------------------------------------------- subprocess
def _run(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "contact_residuals", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=120,
    )


def test_subprocess(tmp_path: Path, robot: RobotModel) -> None:
    r = _run("list-robots", cwd=tmp_path)
    assert r.returncode == 0 and "talos" in r.stdout
    r = _run(cwd=tmp_path)
    assert_user_error(r.returncode, r.stderr, "COMMAND")

    (tmp_path / "text.npz").write_text("not numpy\n")
    r = _run("estimate", "text.npz", "--robot", "talos", "--out", "est.npz", cwd=tmp_path)
    assert_user_error(r.returncode, r.stderr, "text.npz")
    assert not (tmp_path / "est.npz").exists()

    log = make_log(robot, T=T)
    log["tau_motor"][5, 31] = np.inf
    save_raw(tmp_path / "log.npz", log)
    (tmp_path / "est.npz").write_bytes(KEEP)
    r = _run("estimate", "log.npz", "--robot", "talos", "--out", "est.npz", cwd=tmp_path)
    assert_user_error(r.returncode, r.stderr, "tau_motor contains Inf at sample 5")
    assert (tmp_path / "est.npz").read_bytes() == KEEP
    assert sorted(p.name for p in tmp_path.iterdir()) == ["est.npz", "log.npz", "text.npz"]


def test_benchmark_localization_command(tmp_path: Path) -> None:
    """A tiny Monte-Carlo run through the console command, results also written as JSON."""
    out = tmp_path / "bench.json"
    proc = subprocess.run(
        [sys.executable, "-m", "contact_residuals", "benchmark-localization", "--contacts", "2",
         "--pairs", "0", "--json", str(out), "--no-progress"],
        capture_output=True, text=True, timeout=300, env={**os.environ, "MUJOCO_GL": "egl"},
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    res = json.loads(out.read_text())
    assert res["contacts"] == 2 and 0.0 <= res["noise_free"]["within_2cm"] <= 1.0
    proc = subprocess.run(
        [sys.executable, "-m", "contact_residuals", "benchmark-localization", "--robot", "nope"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "error:" in proc.stderr


def test_simulate_and_localize_on_a_copied_urdf(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Issue 15: a Talos URDF copied elsewhere finds its meshes (no ROS_PACKAGE_PATH)."""
    from contact_residuals.dynamics.robot_files import robot_urdf_path

    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    urdf = tmp_path / "edited" / "talos_reduced.urdf"
    urdf.parent.mkdir()
    urdf.write_text(robot_urdf_path("talos").read_text())
    scenario = tmp_path / "push.toml"
    scenario.write_text(
        f'robot = "{urdf}"\nduration = 1.4\n[[forces]]\nlink = "arm_right_4_link"\n'
        'point = [0.0, 0.0, 0.0]\nprofile = "step"\nvalue = [30.0, 0.0, 0.0]\nt0 = 1.1\n'
    )
    log, est = tmp_path / "log.npz", tmp_path / "est.npz"
    rc, _, err = run_main(["simulate", str(scenario), "--out", str(log), "--no-progress"], capsys)
    assert rc == 0, err
    argv = ["estimate", str(log), "--robot", str(urdf), "--out", str(est), "--localize"]
    rc, _, err = run_main([*argv, "--no-classical", "--no-progress"], capsys)
    assert rc == 0, err
    with np.load(est, allow_pickle=False) as e:
        detected, links = e["contact_detected"], e["contact_link"]
        time = e["time"]
    assert not detected[time < 1.1].any() and detected[time > 1.2].all()
    # the pushed point is arm_right_4_joint's origin: on arm_right_4_link or its parent
    assert set(links[time > 1.2]) <= {"arm_right_4_link", "arm_right_3_link"}
