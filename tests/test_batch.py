"""``batch`` on Dask: one estimate per log, bit-identical to ``estimate``'s; a summary table
listing every input; nothing redone on a re-run; a bad log is an error row; a worker
SIGKILLed mid-run (separate ``dask scheduler`` / ``dask worker`` processes) loses nothing."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import robot_named
from helpers import make_log

from contact_residuals.cli import main
from contact_residuals.io.estimate import read_estimate
from contact_residuals.io.log import write_log
from contact_residuals.jobs import batch as batch_mod
from contact_residuals.jobs import cluster
from contact_residuals.jobs.batch import run_batch
from contact_residuals.jobs.summary import COLUMNS, SummaryAccumulator, intervals_of
from contact_residuals.pipeline.estimate_file import estimate_file
from contact_residuals.pipeline.options import EstimateOptions


def _logs(folder: Path, count: int, T: int, bad: bool = True) -> list[Path]:
    robot = robot_named("talos")
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(count):
        log = make_log(robot, T=T, seed=i, truth=False)
        log["q"] = np.tile(robot.reference_posture(), (T, 1))
        paths.append(write_log(folder / f"log{i}.npz", log))
    if bad:
        nan = make_log(robot, T=T, seed=99, truth=False)
        nan["dq"][3, 2] = np.nan
        with open(folder / "nan.npz", "wb") as fh:  # written raw: write_log validates
            np.savez(fh, **nan)
        paths.append(folder / "nan.npz")
        (folder / "text.npz").write_text("not numpy\n")
        paths.append(folder / "text.npz")
    return paths


def _same(a: dict[str, Any], b: dict[str, Any]) -> None:
    assert sorted(a) == sorted(b)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def _no_partial(out: Path) -> None:
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")], "temporary files left"


def test_intervals_and_accumulator() -> None:
    assert intervals_of(np.array([0, 1, 1, 0, 1], bool)) == [(1, 3), (4, 5)]
    assert intervals_of(np.zeros(3, bool)) == []
    acc = SummaryAccumulator()
    T = 10
    est = {
        "time": np.arange(T) * 0.01,
        "r_int": np.zeros((T, 2)),
        "r_ext_force": np.tile([3.0, 4.0, 0.0], (T, 1)),
        "contact_detected": np.array([0, 1, 1, 1, 0, 0, 1, 1, 0, 0], bool),
        "contact_link": np.array(["", "a", "a", "b", "", "", "c", "c", "", ""]),
        "contact_force_world": np.where(
            np.arange(T)[:, None] == 7, [0.0, 0.0, 9.0], [0.0, 0.0, 1.0]
        ),
    }
    acc.add(est)
    row = acc.row()
    assert row["samples"] == T and row["duration_s"] == pytest.approx(0.1)
    assert row["peak_r_ext_force_N"] == pytest.approx(5.0)
    assert row["detections"] == 2 and row["contact_time_s"] == pytest.approx(0.05)
    assert row["peak_force_N"] == 9.0 and row["peak_force_link"] == "c"
    assert row["contact_intervals"].startswith("0.010-0.040 s a 1.0 N; 0.060-0.080 s c 9.0 N")


def test_batch_local_cluster(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """An in-process LocalCluster of 2 workers: estimates equal ``estimate``'s, a summary of
    every input, then re-runs that redo only what changed."""
    robot = robot_named("talos")
    paths = _logs(tmp_path / "logs", 3, 60)
    out = tmp_path / "out"
    opts = EstimateOptions(localize=True, classical=False)
    res = run_batch([tmp_path / "logs"], "talos", out, opts, workers=2)
    by_name = {r["log"]: r for r in res.rows}
    assert sorted(by_name) == ["log0", "log1", "log2", "nan", "text"]
    assert [r["log"] for r in res.failed] == ["nan", "text"]
    assert "dq contains NaN at sample 3" in by_name["nan"]["error"]
    assert "not an .npz archive" in by_name["text"]["error"]
    table = pq.read_table(out / "summary.parquet").to_pylist()
    assert [r["log"] for r in table] == [r["log"] for r in res.rows]
    assert list(table[0]) == list(COLUMNS)
    assert (out / "summary.csv").read_text().count("\n") == 6
    # bit-identical to estimate (the command), metadata included
    for p in paths[:3]:
        ref = tmp_path / f"{p.stem}.ref.npz"
        argv = ["estimate", str(p), "--robot", "talos", "--out", str(ref), "--localize",
                "--no-classical"]  # fmt: skip
        assert main(argv) == 0
        _same(read_estimate(out / f"{p.stem}.est.npz"), read_estimate(ref))
        row = by_name[p.stem]
        assert row["status"] == "ok" and row["samples"] == 60 and row["joints"] == robot.n
    _no_partial(out)

    # a re-run with nothing to do starts no cluster and rewrites no estimate
    def no_cluster(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("a cluster was started")

    monkeypatch.setattr(cluster, "open_client", no_cluster)
    stamps = {p.name: p.stat().st_mtime_ns for p in out.glob("*.est.npz")}
    again = run_batch([tmp_path / "logs"], "talos", out, opts, workers=2)
    assert [r["status"] for r in again.rows] == ["skipped"] * 3 + ["error"] * 2
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("*.est.npz")} == stamps
    monkeypatch.undo()
    # a newer input, other options, --force: redone (serially here)
    os.utime(paths[1], (time.time() + 5, time.time() + 5))
    third = run_batch([tmp_path / "logs"], "talos", out, opts, scheduler=None)
    assert [r["status"] for r in third.rows] == ["skipped", "ok", "skipped", "error", "error"]
    other = run_batch(paths[:1], "talos", out, opts.replace(gain_internal=20.0), scheduler=None)
    assert other.rows[0]["status"] == "ok"
    forced = run_batch(paths[:1], "talos", out, opts.replace(gain_internal=20.0),
                       scheduler=None, force=True)  # fmt: skip
    assert forced.rows[0]["status"] == "ok"
    meta = json.loads(str(read_estimate(out / "log0.est.npz")["metadata"][()]))
    assert meta["options"]["gain_internal"] == 20.0


def test_batch_command_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    paths = _logs(tmp_path / "logs", 1, 20)
    out = tmp_path / "out"
    argv = ["batch", str(tmp_path / "logs"), "--robot", "talos", "--out", str(out),
            "--scheduler", "serial", "--no-classical"]  # fmt: skip
    assert main(argv) == 2  # a bad log: non-zero
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: 2 of 3 logs failed")
    assert main([argv[0], str(paths[0]), *argv[2:]]) == 0
    capsys.readouterr()
    import dask

    for extra, message in (
        (["--gain-int", "1,2"], "--gain-int has 2 values, expected 1 or 32"),
        (["--scheduler", "tcp://127.0.0.1:9"], "cannot reach the Dask scheduler"),
        (["--scheduler", "tcp://127.0.0.1:9", "--workers", "2"], "--workers sets the size"),
    ):
        argv2 = ["batch", str(paths[0]), "--robot", "talos", "--out", str(tmp_path / "o2"),
                 "--force", *extra]  # fmt: skip
        with dask.config.set({"distributed.comm.timeouts.connect": "2s"}):
            assert main(argv2) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err
    same_name = tmp_path / "other"
    same_name.mkdir()
    (same_name / "log0.npz").write_bytes(paths[0].read_bytes())
    with pytest.raises(Exception, match="would both write"):
        run_batch([paths[0], same_name / "log0.npz"], "talos", out, scheduler=None)
    with pytest.raises(Exception, match="input not found"):
        run_batch([tmp_path / "missing.npz"], "talos", out, scheduler=None)


def _dask(*args: str) -> list[str]:
    exe = Path(sys.executable).parent / "dask"
    return [str(exe), *args] if exe.exists() else [sys.executable, "-m", "dask", *args]


def test_batch_scheduler_address_worker_killed(tmp_path: Path) -> None:
    """A ``dask scheduler`` and two ``dask worker`` processes on this machine; the batch
    runs through the address and one worker is SIGKILLed while it holds a task: the run
    completes, every output is valid and equals the serial estimate, none is partial."""
    from distributed import Client

    paths = _logs(tmp_path / "logs", 6, 1500, bad=False)
    opts = EstimateOptions(classical=False)
    ref_dir = tmp_path / "ref"
    for p in paths:
        estimate_file(robot_named("talos"), p, ref_dir / f"{p.stem}.est.npz", opts)
    sched_file = tmp_path / "scheduler.json"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    procs: list[subprocess.Popen[bytes]] = []

    def start(*args: str) -> subprocess.Popen[bytes]:
        p = subprocess.Popen(_dask(*args), cwd=tmp_path, env=env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL, start_new_session=True)  # fmt: skip
        procs.append(p)
        return p

    try:
        start("scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
              "--scheduler-file", str(sched_file))  # fmt: skip
        workers = [
            start(
                "worker",
                "--scheduler-file",
                str(sched_file),
                "--nthreads",
                "1",
                "--no-nanny",
                "--no-dashboard",
                "--name",
                f"w{i}",
            )  # fmt: skip
            for i in range(2)
        ]
        deadline = time.time() + 90
        while not sched_file.exists() and time.time() < deadline:
            time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=90)
            out = tmp_path / "out"
            argv = ["batch", str(tmp_path / "logs"), "--robot", "talos", "--out", str(out),
                    "--no-classical", "--scheduler", address]  # fmt: skip
            run = subprocess.Popen([sys.executable, "-m", "contact_residuals", *argv],
                                   cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, text=True)  # fmt: skip
            # kill w0 while it holds one of the batch's tasks
            busy_w0 = False
            while not busy_w0 and run.poll() is None and time.time() < deadline:
                info = client.scheduler_info()["workers"]
                busy = client.processing()
                busy_w0 = any(
                    w["name"] == "w0"
                    and any(str(k).startswith("estimate_task") for k in busy.get(addr, ()))
                    for addr, w in info.items()
                )
                time.sleep(0.05)
            assert busy_w0, "w0 never got a task"
            os.kill(workers[0].pid, signal.SIGKILL)  # --no-nanny: the worker itself
            stdout, stderr = run.communicate(timeout=240)
        assert run.returncode == 0, stderr
        assert workers[0].wait(timeout=30) == -signal.SIGKILL
        assert "6 log(s): 6 estimated" in stdout
        rows = pq.read_table(out / "summary.parquet").to_pylist()
        assert [r["status"] for r in rows] == ["ok"] * 6
        # the killed worker's task was done again by the survivor
        assert any(r["worker"].endswith(f":{workers[1].pid}") for r in rows)
        for p in paths:
            _same(read_estimate(out / f"{p.stem}.est.npz"),
                  read_estimate(ref_dir / f"{p.stem}.est.npz"))  # fmt: skip
        _no_partial(out)
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)


def test_stale_temporaries_removed(tmp_path: Path) -> None:
    """A killed attempt's temporary file (its worker died while writing) is removed."""
    paths = _logs(tmp_path / "logs", 1, 20, bad=False)
    out = tmp_path / "out"
    out.mkdir()
    stale = out / ".log0.est.npz.abc123.tmp"
    stale.write_bytes(b"partial")
    run_batch(paths, "talos", out, EstimateOptions(classical=False), scheduler=None)
    assert not stale.exists()
    _no_partial(out)
    assert batch_mod.find_inputs([tmp_path / "logs", out], out) == paths


def test_batch_of_a_bag_streams_like_estimate(tmp_path: Path) -> None:
    """A bag with its mapping goes the way of ``estimate BAG``: chunk by chunk (first-order,
    no localization), the same estimate; the summary has its figures."""
    from bag_helpers import write_bag

    from contact_residuals.sim import load_scenario, simulate

    robot = robot_named("talos")
    log = simulate(load_scenario("shoulder-sine").with_(duration=0.3), robot=robot)
    m = write_bag(tmp_path / "run", log, extra_joint=None)
    lines = ["[topics]", *(f'{k} = "{v}"' for k, v in m["topics"].items())]
    lines += ["[imu]", f'frame = "{m["imu"]["frame"]}"']
    for ft in m["ft"]:
        lines += ["[[ft]]", f'topic = "{ft["topic"]}"', f'frame = "{ft["frame"]}"']
    mapping = tmp_path / "map.toml"
    mapping.write_text("\n".join(lines) + "\n")
    opts = EstimateOptions()
    assert opts.streamable
    out = tmp_path / "out"
    res = run_batch([tmp_path / "run"], "talos", out, opts, mapping=str(mapping),
                    scheduler=None)  # fmt: skip
    (row,) = res.rows
    assert row["status"] == "ok", row
    assert row["samples"] == 300 and row["peak_r_ext_force_N"] > 0
    ref = tmp_path / "ref.npz"
    argv = ["estimate", str(tmp_path / "run"), "--map", str(mapping), "--robot", "talos",
            "--out", str(ref)]  # fmt: skip
    assert main(argv) == 0
    _same(read_estimate(out / "run.est.npz"), read_estimate(ref))


def test_options_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``--options FILE.json`` (the serialised options), the flags over it."""
    (log,) = _logs(tmp_path / "logs", 1, 20, bad=False)
    f = tmp_path / "opts.json"
    f.write_text(EstimateOptions(classical=False, gain_internal=20.0).to_json())
    out = tmp_path / "est.npz"
    argv = ["estimate", str(log), "--robot", "talos", "--out", str(out), "--options", str(f)]
    assert main([*argv, "--gain-ext", "30"]) == 0
    meta = json.loads(str(read_estimate(out)["metadata"][()]))
    want = EstimateOptions(classical=False, gain_internal=20.0, gain_external=30.0)
    assert EstimateOptions.from_dict(meta["options"]) == want
    assert "r_classical" not in read_estimate(out)
    capsys.readouterr()
    f.write_text('{"gain": 1}')
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown estimate option 'gain'" in err[0]
    f.write_text(EstimateOptions(gain_internal=(1.0, 2.0)).to_json())
    assert main(argv) == 2
    assert "gain_internal has 2 values, expected 1 or 32" in capsys.readouterr().err
