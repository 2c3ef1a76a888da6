"""Log and estimate files: round trips, reordering by name, every bad input, atomic writes."""

from __future__ import annotations

import functools
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from helpers import make_estimate, make_log
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from contact_residuals import ContactResidualsError, RobotState, load_robot
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.io import log as crio
from contact_residuals.io.estimate import read_estimate, write_estimate
from contact_residuals.io.files import check_output_path, prepare_output
from contact_residuals.io.log import LOG_KEYS, RobotLog, read_log, write_log

T = 6


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return load_robot("talos")


@pytest.fixture
def log(robot: RobotModel) -> dict[str, Any]:
    return make_log(robot, T=T)


def save_raw(path: Path, data: dict[str, Any]) -> Path:
    """Write with plain np.savez (no validation), as a third-party tool would."""
    with open(path, "wb") as f:
        np.savez(f, **data)
    return path


def read_error(path: Path, robot: RobotModel | None = None) -> str:
    with pytest.raises(ContactResidualsError) as info:
        read_log(path, robot)
    msg = str(info.value)
    assert "\n" not in msg
    assert str(path) in msg
    return msg


def assert_same(a: dict[str, Any], b: dict[str, Any]) -> None:
    assert sorted(a) == sorted(b)
    for key in a:
        x, y = np.asarray(a[key]), np.asarray(b[key])
        assert x.shape == y.shape, key
        np.testing.assert_array_equal(x, y, err_msg=key)


# ---------------------------------------------------------------------------- round trips
def test_log_round_trip(tmp_path: Path, log: dict[str, Any], robot: RobotModel) -> None:
    p = tmp_path / "log.npz"
    write_log(p, log)
    back = read_log(p)
    assert isinstance(back, RobotLog)
    assert_same(back.to_dict(), log)
    assert len(back) == T and back.n == robot.n and back.k == 2
    assert back.dt == pytest.approx(1e-3)
    assert back.metadata == {"robot": "talos", "scenario": "test"}
    assert back.ft_frames == robot.feet
    # With the robot (same order): identical too, and a RobotLog writes back identically.
    back2 = read_log(p, robot)
    assert_same(back2.to_dict(), log)
    p2 = tmp_path / "log2.npz"
    write_log(p2, back2)
    assert_same(read_log(p2).to_dict(), log)


def test_written_files_hold_no_objects(tmp_path: Path, log: dict[str, Any]) -> None:
    log["joint_names"] = np.array(list(log["joint_names"]), dtype=object)
    log["metadata"] = {"robot": "talos"}  # a dict is stored as a JSON string
    p = write_log(tmp_path / "log.npz", log)
    with np.load(p, allow_pickle=False) as raw:
        assert raw["joint_names"].dtype.kind == "U"
        assert raw["ft_frames"].dtype.kind == "U"
        assert raw["metadata"].dtype.kind == "U" and raw["metadata"].shape == ()
        assert all(raw[key].dtype.kind != "O" for key in raw.files)
    assert read_log(p).metadata == {"robot": "talos"}


def test_no_ft_sensors_and_no_base_position(tmp_path: Path, robot: RobotModel) -> None:
    log = make_log(robot, T=T, ft_frames=(), truth=False)
    del log["base_position"]
    assert log["ft_force"].shape == (T, 0, 3)
    p = write_log(tmp_path / "log.npz", log)
    back = read_log(p, robot)
    assert back.k == 0 and back.ft_force.shape == (T, 0, 3) and back.ft_frames == ()
    assert back.base_position is None and back.truth == {} and back.extra == {}
    assert back.state(0).base_position is None


def test_state(tmp_path: Path, log: dict[str, Any], robot: RobotModel) -> None:
    log["q"][3] = np.linspace(-0.1, 0.1, robot.n)
    back = read_log(save_raw(tmp_path / "log.npz", log), robot)
    s = back.state(3)
    assert isinstance(s, RobotState)
    np.testing.assert_array_equal(s.q, log["q"][3])
    np.testing.assert_array_equal(s.base_quaternion, [0, 0, 0, 1])
    np.testing.assert_array_equal(s.base_position, [0, 0, 1])
    assert back.state(-1).n == robot.n
    with pytest.raises(IndexError):
        back.state(T)


def test_integer_arrays_are_accepted(tmp_path: Path, log: dict[str, Any]) -> None:
    log["q"] = np.zeros(log["q"].shape, dtype=np.int32)
    back = read_log(save_raw(tmp_path / "log.npz", log))
    assert back.q.dtype == np.float64


def test_reorder_by_joint_name(tmp_path: Path, log: dict[str, Any], robot: RobotModel) -> None:
    n = robot.n
    log["q"] = np.tile(np.arange(n, dtype=float), (T, 1))
    log["dq"] = 10 * log["q"]
    perm = np.random.default_rng(3).permutation(n)
    shuffled = dict(log)
    shuffled["joint_names"] = log["joint_names"][perm]
    for key in ("q", "dq", "tau_motor", "truth_tau_int"):
        shuffled[key] = log[key][:, perm]
    p = save_raw(tmp_path / "shuffled.npz", shuffled)
    back = read_log(p, robot)
    assert back.joint_names == robot.joint_names
    for key in ("q", "dq", "tau_motor"):
        np.testing.assert_array_equal(getattr(back, key), log[key])
    np.testing.assert_array_equal(back.truth["truth_tau_int"], log["truth_tau_int"])
    # Without a robot the file's order is kept.
    raw = read_log(p)
    assert raw.joint_names == tuple(shuffled["joint_names"])
    np.testing.assert_array_equal(raw.q, shuffled["q"])


# ---------------------------------------------------------------------------- bad logs
@pytest.mark.parametrize("key", LOG_KEYS)
def test_missing_key(tmp_path: Path, log: dict[str, Any], key: str) -> None:
    del log[key]
    assert f"missing key '{key}'" in read_error(save_raw(tmp_path / "log.npz", log))


CHANNELS = [
    "q",
    "dq",
    "tau_motor",
    "base_position",
    "base_quaternion",
    "base_angular_velocity",
    "base_linear_velocity",
    "ft_force",
    "ft_moment",
    "truth_tau_int",
    "truth_ext_force_base",
    "truth_contact_forces_world",
]


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("key", [*CHANNELS, "time"])
def test_non_finite(tmp_path: Path, log: dict[str, Any], key: str, bad: float) -> None:
    a = np.array(log[key], dtype=float)
    a[3, ...] = bad if a.ndim == 1 else a[3, ...]
    if a.ndim > 1:
        a[(3,) + (0,) * (a.ndim - 1)] = bad
    log[key] = a
    msg = read_error(save_raw(tmp_path / "log.npz", log))
    assert key in msg and "sample 3" in msg
    assert ("NaN" if np.isnan(bad) else "Inf") in msg


def test_non_finite_names_the_joint(tmp_path: Path, log: dict[str, Any], robot: RobotModel) -> None:
    log["dq"][4, 5] = np.nan
    msg = read_error(save_raw(tmp_path / "log.npz", log))
    assert "dq contains NaN at sample 4" in msg and robot.joint_names[5] in msg


@pytest.mark.parametrize(
    ("key", "shape"),
    [
        ("q", (T, 31)),
        ("dq", (T - 1, 32)),
        ("tau_motor", (T * 32,)),
        ("base_quaternion", (T, 3)),
        ("base_angular_velocity", (T, 4)),
        ("base_linear_velocity", (3,)),
        ("base_position", (T, 2)),
        ("ft_force", (T, 1, 3)),
        ("ft_moment", (T, 2, 6)),
        ("time", (T, 1)),
        ("joint_names", (4, 8)),
        ("truth_tau_int", (T, 3)),
        ("truth_contact_points_local", (2, 3)),
        ("truth_contact_forces_world", (T, 3)),
    ],
)
def test_wrong_shape(tmp_path: Path, log: dict[str, Any], key: str, shape: tuple[int, ...]) -> None:
    a = np.asarray(log[key])
    log[key] = np.resize(a, shape) if a.dtype.kind == "U" else np.zeros(shape)
    msg = read_error(save_raw(tmp_path / "log.npz", log))
    assert key in msg and ("shape" in msg or "1-d" in msg)


def test_wrong_shape_message(tmp_path: Path, log: dict[str, Any]) -> None:
    log["q"] = np.zeros((T, 31))
    msg = read_error(save_raw(tmp_path / "log.npz", log))
    assert "q has shape (6, 31), expected (T, n) = (6, 32)" in msg


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("q", np.full((T, 32), "x")),
        ("time", np.ones(T, dtype=bool)),
        ("tau_motor", np.zeros((T, 32), dtype=complex)),
        ("joint_names", np.arange(32.0)),
        ("ft_frames", np.array([1, 2])),
        ("metadata", np.array(3.0)),
        ("metadata", np.array("{not json")),
    ],
)
def test_wrong_dtype(tmp_path: Path, log: dict[str, Any], key: str, value: Any) -> None:
    log[key] = value
    assert key in read_error(save_raw(tmp_path / "log.npz", log))


@pytest.mark.parametrize(("offset", "how"), [(-1e-3, "decreasing"), (0.0, "repeated")])
def test_time_not_increasing(tmp_path: Path, log: dict[str, Any], offset: float, how: str) -> None:
    log["time"][3] = log["time"][2] + offset
    msg = read_error(save_raw(tmp_path / "log.npz", log))
    assert "time is not strictly increasing at sample 3" in msg and how in msg


def test_too_few_samples(tmp_path: Path, robot: RobotModel) -> None:
    msg = read_error(save_raw(tmp_path / "log.npz", make_log(robot, T=1)))
    assert "at least 2 samples" in msg


def test_non_unit_quaternion(tmp_path: Path, log: dict[str, Any]) -> None:
    log["base_quaternion"][4] *= 1.01
    msg = read_error(save_raw(tmp_path / "log.npz", log))
    assert "base_quaternion at sample 4" in msg and "unit" in msg
    log["base_quaternion"][4] = [0, 0, 0, 1.0005]  # within 1e-3: accepted
    read_log(save_raw(tmp_path / "log.npz", log))


def test_duplicate_and_empty_names(tmp_path: Path, log: dict[str, Any]) -> None:
    names = log["joint_names"].copy()
    names[3] = names[2]
    log["joint_names"] = names
    assert "twice" in read_error(save_raw(tmp_path / "log.npz", log))
    names[3] = ""
    assert "empty" in read_error(save_raw(tmp_path / "log.npz", log))


def test_unknown_joint(tmp_path: Path, log: dict[str, Any], robot: RobotModel) -> None:
    names = log["joint_names"].copy()
    names[7] = "not_a_joint"
    log["joint_names"] = names
    p = save_raw(tmp_path / "log.npz", log)
    read_log(p)  # fine without a robot
    msg = read_error(p, robot)
    assert "'not_a_joint'" in msg and "talos" in msg


def test_missing_joint(tmp_path: Path, log: dict[str, Any], robot: RobotModel) -> None:
    keep = np.arange(robot.n) != 9
    log["joint_names"] = log["joint_names"][keep]
    for key in ("q", "dq", "tau_motor", "truth_tau_int"):
        log[key] = log[key][:, keep]
    msg = read_error(save_raw(tmp_path / "log.npz", log), robot)
    assert repr(robot.joint_names[9]) in msg and "missing" in msg


def test_unknown_ft_frame(tmp_path: Path, robot: RobotModel) -> None:
    log = make_log(robot, T=T, ft_frames=("left_sole_link", "no_such_frame"))
    msg = read_error(save_raw(tmp_path / "log.npz", log), robot)
    assert "'no_such_frame'" in msg and "ft_frames[1]" in msg


def test_unknown_truth_link(tmp_path: Path, log: dict[str, Any], robot: RobotModel) -> None:
    log["truth_contact_links"] = np.array(["nowhere"])
    assert "'nowhere'" in read_error(save_raw(tmp_path / "log.npz", log), robot)


# ---------------------------------------------------------------------------- bad files
def test_pickled_npz(tmp_path: Path, log: dict[str, Any]) -> None:
    log["joint_names"] = np.array(list(log["joint_names"]), dtype=object)
    p = tmp_path / "log.npz"
    np.savez(p, **log)  # np.savez pickles object arrays
    assert "pickled" in read_error(p)


def test_pickle_file(tmp_path: Path) -> None:
    import pickle

    p = tmp_path / "log.npz"
    p.write_bytes(pickle.dumps({"time": [0, 1]}))
    assert "pickled" in read_error(p)


@pytest.mark.parametrize(
    "content",
    [b"time,q\n0,1\n", b"", b"PK\x03\x04garbage", b"\x93NUMPY garbage"],
    ids=["text", "empty", "bad-zip", "bad-npy"],
)
def test_not_an_npz(tmp_path: Path, content: bytes) -> None:
    p = tmp_path / "log.npz"
    p.write_bytes(content)
    msg = read_error(p)
    if content in (b"time,q\n0,1\n", b""):  # not a zip: said so, not blamed on pickling
        assert "not an .npz archive" in msg and "pickled" not in msg


def test_single_npy(tmp_path: Path) -> None:
    p = tmp_path / "log.npz"
    with open(p, "wb") as f:
        np.save(f, np.zeros(3))
    assert ".npy" in read_error(p)


@pytest.mark.parametrize("fraction", [0.1, 0.5, 0.9, 0.99])
def test_truncated_npz(tmp_path: Path, log: dict[str, Any], fraction: float) -> None:
    p = write_log(tmp_path / "log.npz", log)
    data = p.read_bytes()
    p.write_bytes(data[: int(len(data) * fraction)])
    read_error(p)


def test_corrupt_member(tmp_path: Path, log: dict[str, Any]) -> None:
    p = write_log(tmp_path / "log.npz", log)
    data = bytearray(p.read_bytes())
    i = data.find(b"\x93NUMPY", 200)  # corrupt the header of a later array
    data[i : i + 30] = b"\x00" * 30
    p.write_bytes(bytes(data))
    read_error(p)


def test_missing_file_and_directory(tmp_path: Path) -> None:
    assert "not found" in read_error(tmp_path / "nope.npz")
    assert "directory" in read_error(tmp_path)


# ---------------------------------------------------------------------------- estimates
@pytest.mark.parametrize("localize", [True, False])
def test_estimate_round_trip(tmp_path: Path, robot: RobotModel, localize: bool) -> None:
    est = make_estimate(robot, T=T, localize=localize)
    p = write_estimate(tmp_path / "est.npz", est)
    back = read_estimate(p)
    assert_same(back, est)
    assert_same(read_estimate(p, robot), est)
    with np.load(p, allow_pickle=False) as raw:
        assert all(raw[key].dtype.kind != "O" for key in raw.files)
    if localize:
        assert back["contact_detected"].dtype == bool
        assert back["contact_link"].dtype.kind == "U"


def test_estimate_without_classical(tmp_path: Path, robot: RobotModel) -> None:
    est = make_estimate(robot, T=T)
    del est["r_classical"]
    est["contact_link"] = list(est["contact_link"])  # plain list of str is fine
    back = read_estimate(write_estimate(tmp_path / "est.npz", est))
    assert "r_classical" not in back and back["contact_link"].dtype.kind == "U"


def test_estimate_reorder(tmp_path: Path, robot: RobotModel) -> None:
    est = make_estimate(robot, T=T)
    perm = np.random.default_rng(0).permutation(robot.n)
    shuffled = dict(est)
    shuffled["joint_names"] = est["joint_names"][perm]
    shuffled["r_int"] = est["r_int"][:, perm]
    shuffled["r_classical"] = np.concatenate(
        [est["r_classical"][:, :6], est["r_classical"][:, 6:][:, perm]], axis=1
    )
    back = read_estimate(save_raw(tmp_path / "est.npz", shuffled), robot)
    assert_same(back, est)


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        (lambda e: e.pop("r_int"), "missing key 'r_int'"),
        (lambda e: e.pop("contact_link"), "missing key 'contact_link'"),
        (lambda e: e.update(r_classical=np.zeros((T, 32))), "r_classical has shape"),
        (lambda e: e.update(r_ext_force=np.full((T, 3), np.nan)), "r_ext_force contains NaN"),
        (lambda e: e.update(contact_point_world=np.full((T, 3), np.inf)), "contains Inf"),
        (lambda e: e.update(contact_detected=np.full(T, 0.5)), "contact_detected"),
        (lambda e: e.update(time=np.zeros(T)), "not strictly increasing"),
    ],
)
def test_bad_estimate(tmp_path: Path, robot: RobotModel, change: Any, expected: str) -> None:
    est = make_estimate(robot, T=T)
    change(est)
    out = tmp_path / "est.npz"
    with pytest.raises(ContactResidualsError, match=expected):
        write_estimate(out, est)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ContactResidualsError, match=expected):
        read_estimate(save_raw(out, est))


# ---------------------------------------------------------------------------- atomic writes
def test_unsaveable_value_writes_nothing(tmp_path: Path, robot: RobotModel) -> None:
    est = make_estimate(robot, T=T)
    est["extra_thing"] = object()
    out = tmp_path / "sub" / "est.npz"
    with pytest.raises(ContactResidualsError, match="extra_thing"):
        write_estimate(out, est)
    assert not out.exists()
    assert not (tmp_path / "sub").exists() or list((tmp_path / "sub").iterdir()) == []


@pytest.mark.parametrize("stage", ["savez", "replace"])
def test_failure_mid_write(
    tmp_path: Path, robot: RobotModel, monkeypatch: pytest.MonkeyPatch, stage: str
) -> None:
    out = tmp_path / "est.npz"
    out.write_bytes(b"previous content")
    est = make_estimate(robot, T=T)
    real_savez = np.savez

    def failing_savez(f: Any, **arrays: Any) -> None:
        real_savez(f, **arrays)
        f.write(b"partial")
        raise OSError(28, "No space left on device")

    def failing_replace(src: Any, dst: Any) -> None:
        raise OSError(13, "Permission denied")

    if stage == "savez":
        monkeypatch.setattr(crio.np, "savez", failing_savez)
    else:
        monkeypatch.setattr(crio.os, "replace", failing_replace)
    with pytest.raises(OSError):
        write_estimate(out, est)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["est.npz"]
    assert out.read_bytes() == b"previous content"


def test_write_permissions(tmp_path: Path, log: dict[str, Any]) -> None:
    p = write_log(tmp_path / "log.npz", log)
    umask = os.umask(0)
    os.umask(umask)
    assert p.stat().st_mode & 0o777 == 0o666 & ~umask


def test_invalid_log_is_not_written(tmp_path: Path, log: dict[str, Any]) -> None:
    log["q"][2, 2] = np.nan
    with pytest.raises(ContactResidualsError, match="q contains NaN at sample 2"):
        write_log(tmp_path / "log.npz", log)
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------- output paths
def test_output_path_checks(tmp_path: Path) -> None:
    inp = tmp_path / "log.npz"
    inp.write_bytes(b"x")
    for same in (inp, tmp_path / "." / "log.npz", str(inp)):
        with pytest.raises(ContactResidualsError, match="is the input file"):
            check_output_path(same, [inp])
    link = tmp_path / "link.npz"
    link.symlink_to(inp)
    with pytest.raises(ContactResidualsError, match="is the input file"):
        check_output_path(link, [inp])
    with pytest.raises(ContactResidualsError, match="is a directory"):
        check_output_path(tmp_path, [inp])
    with pytest.raises(ContactResidualsError, match="not a directory"):
        check_output_path(inp / "est.npz", [])
    out = prepare_output(tmp_path / "a" / "b" / "est.npz", [inp])
    assert out.parent.is_dir() and not out.exists()


# ---------------------------------------------------------------------------- fuzzing
LOG_TEMPLATE_T = 4


def _corrupt(data: dict[str, Any], draw: Any) -> None:
    """Apply one random corruption to a log dict, in place."""
    keys = sorted(data)
    key = draw(st.sampled_from(keys))
    op = draw(
        st.sampled_from(
            [
                "drop",
                "dtype",
                "shape",
                "nonfinite",
                "shuffle_time",
                "dup_time",
                "quat",
                "rename",
                "empty",
                "scalar",
                "huge",
            ]
        )
    )
    a = np.asarray(data[key])
    if op == "drop":
        del data[key]
    elif op == "dtype":
        dtype = draw(st.sampled_from([str, bool, np.int8, complex, object, np.float16]))
        try:
            data[key] = a.astype(dtype)
        except (TypeError, ValueError):
            pass  # e.g. joint names to int
    elif op == "shape":
        how = draw(st.sampled_from(["flat", "cut0", "cut1", "axis", "transpose"]))
        if how == "flat":
            data[key] = a.reshape(-1)
        elif how == "cut0" and a.ndim >= 1:
            data[key] = a[:-1]
        elif how == "cut1" and a.ndim >= 2:
            data[key] = a[:, :-1]
        elif how == "axis":
            data[key] = a[..., None]
        else:
            data[key] = a.T
    elif op == "nonfinite" and a.dtype.kind == "f" and a.size:
        b = a.copy()
        i = draw(st.integers(0, a.size - 1))
        b.flat[i] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
        data[key] = b
    elif op == "shuffle_time" and "time" in data and np.ndim(data["time"]) >= 1:
        data["time"] = np.asarray(data["time"])[::-1].copy()
    elif op == "dup_time" and "time" in data and np.asarray(data["time"]).dtype.kind == "f":
        t = np.array(data["time"], dtype=float)
        if t.size >= 2:
            t[-1] = t[-2]
        data["time"] = t
    elif op == "quat" and np.asarray(data.get("base_quaternion", "")).dtype.kind == "f":
        data["base_quaternion"] = np.asarray(data["base_quaternion"]) * draw(
            st.one_of(st.floats(0, 3), st.just(np.nan))
        )
    elif op == "rename" and a.dtype.kind == "U" and a.size:
        b = a.copy()
        b.flat[draw(st.integers(0, a.size - 1))] = draw(st.text(max_size=5))
        data[key] = b
    elif op == "empty":
        data[key] = np.zeros((0,) + a.shape[1:], dtype=a.dtype)
    elif op == "scalar":
        data[key] = np.array(draw(st.sampled_from([0.0, "x", True])))
    elif op == "huge":
        data[key] = np.zeros((LOG_TEMPLATE_T, 64))


@st.composite
def corrupted_logs(draw: Any, template: dict[str, Any]) -> tuple[dict[str, Any], list[int]]:
    data = {k: np.array(v, copy=True) for k, v in template.items()}
    for _ in range(draw(st.integers(1, 3))):
        _corrupt(data, draw)
    byte_ops = draw(st.lists(st.integers(0, 10_000), max_size=2))
    return data, byte_ops


@functools.cache
def _template() -> dict[str, Any]:
    return make_log(load_robot("talos"), T=LOG_TEMPLATE_T)


@settings(
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(data=st.data(), use_robot=st.booleans(), truncate=st.booleans())
def test_fuzz_reader(robot: RobotModel, data: Any, use_robot: bool, truncate: bool) -> None:
    corrupted, byte_ops = data.draw(corrupted_logs(_template()))
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "log.npz"
        with open(p, "wb") as f:
            np.savez(f, **corrupted)
        if byte_ops:
            raw = bytearray(p.read_bytes())
            for pos in byte_ops:
                if truncate:
                    raw = raw[: pos % max(len(raw), 1)]
                elif raw:
                    raw[pos % len(raw)] ^= 0xFF
            p.write_bytes(bytes(raw))
        try:
            out = read_log(p, robot if use_robot else None)
        except ContactResidualsError as exc:
            assert "\n" not in str(exc)
            return
    # Accepted: it must really be valid.
    assert len(out) >= 2 and np.all(np.diff(out.time) > 0)
    for key in ("q", "dq", "tau_motor"):
        arr = getattr(out, key)
        assert arr.shape == (len(out), out.n) and np.all(np.isfinite(arr))
    assert out.ft_force.shape == (len(out), out.k, 3)
    assert np.all(np.abs(np.linalg.norm(out.base_quaternion, axis=1) - 1) <= 1e-3)
    if use_robot:
        assert out.joint_names == robot.joint_names


def test_atomic_output_creates_folder_and_leaves_nothing_on_failure(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from contact_residuals.io.files import atomic_output

    dest = tmp_path / "new" / "dir" / "out.json"
    with atomic_output(dest) as tmp:
        tmp.write_text("{}\n")
    assert dest.read_text() == "{}\n"
    with pytest.raises(RuntimeError), atomic_output(dest) as tmp:
        tmp.write_text("half")
        raise RuntimeError("boom")
    assert dest.read_text() == "{}\n"  # untouched
    assert sorted(p.name for p in dest.parent.iterdir()) == ["out.json"]  # no temporary left
