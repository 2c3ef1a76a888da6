"""Header-less CSV logs through a column mapping (io/csv_columns.py), on an excerpt of the
real UR10e recording (tests/data/ur10e/README.md) and on synthetic files."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from fixed_helpers import ur10

from contact_residuals.cli import main
from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.csv_columns import (
    is_column_mapping,
    parse_column_mapping,
    read_column_mapping,
    read_columns_csv,
)
from contact_residuals.io.log import read_log

DATA = Path(__file__).parent / "data" / "ur10e"
MAP = Path(__file__).parents[1] / "contact_residuals" / "maps" / "ur10e.toml"
GAINS = np.array([10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232])


def _ur10e_names() -> list[str]:
    return ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
            "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]  # fmt: skip


def test_real_excerpt_head_corrupt_rows_dropped_with_warning() -> None:
    """The logger's first rows hold uninitialised memory (1e100 and more, a time that jumps
    back): they are dropped with one warning naming their lines, the rest read exactly."""
    m = read_column_mapping(MAP)
    path = DATA / "ur-20_02_19_15harm50secLoad-head.csv"
    with pytest.warns(UserWarning, match=r"dropped .*line 2, 3") as rec:
        log = read_columns_csv(path, m)
    text = str(rec[0].message)
    assert "corrupt" in text and "not after the previous" in text
    raw = [ln.split(",") for ln in path.read_text().splitlines()]
    kept = [r for r in raw if all(abs(float(x)) < 1e8 for x in r[:19])]
    meta = json.loads(log.extra["metadata"][()]) if "metadata" in log.extra else log.metadata
    assert len(log) == 250 - len(meta["dropped_rows"])
    last = np.array(kept[-1][:19], dtype=float)
    np.testing.assert_array_equal(log.time[-1], last[0])
    np.testing.assert_array_equal(log.q[-1], last[1:7])
    np.testing.assert_array_equal(log.dq[-1], last[7:13])
    np.testing.assert_allclose(log.tau_motor[-1], GAINS * last[13:19], rtol=1e-15)
    assert np.all(np.diff(log.time) > 0)
    assert log.joint_names == tuple(_ur10e_names())
    np.testing.assert_array_equal(log.base_quaternion, np.tile([0, 0, 0, 1.0], (len(log), 1)))


def test_real_excerpt_tail_truncated_last_row() -> None:
    m = read_column_mapping(MAP)
    path = DATA / "ur-20_02_19_15harm50secLoad-tail.csv"
    n_lines = len(path.read_text().splitlines())
    with pytest.warns(
        UserWarning, match=rf"1 with fewer than 31 values \(truncated\) \(line {n_lines}\)"
    ):
        log = read_columns_csv(path, m)
    assert len(log) == n_lines - 1


def test_nan_row_and_non_number_dropped(tmp_path: Path) -> None:
    robot = ur10()
    names = list(robot.joint_names)
    mapping = parse_column_mapping(
        {
            "csv": {"header": True},
            "joints": {"names": names[::-1]},  # reordered into the robot's order on reading
            "time": {"column": 0, "scale": 1e-3},
            "q": {"columns": list(range(1, 7)), "scale": np.pi / 180},
            "dq": {"columns": 7},
            "tau": {"columns": 13, "scale": list(np.arange(1.0, 7.0)), "units": "A"},
        }
    )
    rows = ["t,stuff"]
    for k in range(6):
        vals = [10.0 * k] + [float(j + k) for j in range(18)]
        if k == 2:
            vals[5] = float("nan")
        rows.append(",".join(str(v) for v in vals))
    rows.insert(4, "40,x," + ",".join(["1"] * 17))
    p = tmp_path / "log.csv"
    p.write_text("\n".join(rows) + "\n")
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        log = read_columns_csv(p, mapping, robot)
    msg = " ".join(str(w.message) for w in rec)
    assert "NaN or Inf (line 4)" in msg and "not a number (line 5)" in msg
    assert len(log) == 5
    np.testing.assert_allclose(log.time, [0.0, 0.01, 0.03, 0.04, 0.05])
    # robot order = the mapping's reversed: q of the robot's first joint is column 6, in degrees
    np.testing.assert_allclose(log.q[0, 0], 5.0 * np.pi / 180)
    np.testing.assert_allclose(log.tau_motor[0, 0], 6.0 * 17.0)


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"csv": {}, "time": {"column": 0}, "q": {"columns": 1}, "dq": {"columns": 7}}, "names"),
        (
            {"csv": {}, "joints": {"names": ["a"]}, "q": {"columns": 1}, "dq": {"columns": 2}},
            "time",
        ),
        (
            {
                "csv": {},
                "joints": {"names": ["a"]},
                "time": {"column": 0},
                "q": {"columns": 1},
                "dq": {"columns": 1},
            },
            "mapped twice",
        ),  # fmt: skip
        (
            {
                "csv": {},
                "joints": {"names": ["a", "b"]},
                "time": {"column": 0},
                "q": {"columns": 1},
                "dq": {"columns": 3, "scale": [1.0]},
            },
            "2 joints",
        ),  # fmt: skip
        (
            {
                "csv": {},
                "joints": {"names": ["a"]},
                "time": {"column": -1},
                "q": {"columns": 1},
                "dq": {"columns": 2},
            },
            "column index",
        ),  # fmt: skip
        ({"csv": {}, "bogus": {}}, "unknown table"),
    ],
)
def test_bad_mappings(data: dict, match: str) -> None:  # type: ignore[type-arg]
    with pytest.raises(ContactResidualsError, match=match):
        parse_column_mapping(data)


def test_cli_import_and_estimate_header_less_csv(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """import converts the excerpt to an npz log as it is; a bag mapping is not a column
    mapping; a file too narrow for the mapping is a one-line error."""
    assert is_column_mapping(MAP)
    urdf = tmp_path / "ur.urdf"
    from fixed_helpers import ur10_urdf

    text = ur10_urdf().read_text()
    urdf.write_text(text)
    out = tmp_path / "log.npz"
    src = DATA / "ur-20_02_19_15harm50secLoad-tail.csv"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert (
            main(["import", str(src), "--robot", str(urdf), "--map", str(MAP), "--out", str(out)])
            == 0
        )
    log = read_log(out)
    assert len(log) == 149 and log.joint_names == tuple(_ur10e_names())
    narrow = tmp_path / "narrow.csv"
    narrow.write_text("0,1,2\n0.01,1,2\n")
    code = main(
        [
            "import",
            str(narrow),
            "--robot",
            str(urdf),
            "--map",
            str(MAP),
            "--out",
            str(tmp_path / "x.npz"),
        ]
    )
    assert code == 2 and "mapping uses 19 columns" in capsys.readouterr().err
    assert not (tmp_path / "x.npz").exists()


def test_header_less_csv_needs_a_fixed_base(tmp_path: Path) -> None:
    """A header-less CSV logs no base state: a floating robot is refused in one line."""
    import re

    from fixed_helpers import ur10_urdf

    from contact_residuals.dynamics.model import load_robot
    from contact_residuals.pipeline.estimate_file import read_source

    text = re.sub(r'<link name="world"/>\s*<joint name="world_joint".*?</joint>', "",
                  ur10_urdf().read_text(), flags=re.S)  # fmt: skip
    urdf = tmp_path / "floating_arm.urdf"
    urdf.write_text(text)
    src = DATA / "ur-20_02_19_15harm50secLoad-tail.csv"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(ContactResidualsError, match="fixed-base"):
            read_source(src, load_robot(str(urdf)), MAP)
        log = read_source(src, load_robot(str(urdf), fixed_base=True), MAP)
    assert log.metadata["base"] == "fixed"
