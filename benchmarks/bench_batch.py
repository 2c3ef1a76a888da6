"""Timings of the Dask jobs (issue 24): ``batch`` on 1 vs 2 local workers, through a scheduler
address, a worker killed, 100 logs and their re-run, and ``benchmark-localization`` serial vs
on 2 workers.

Usage:
    python benchmarks/bench_batch.py logs [--data DIR] [--logs 8] [--repeats 2]
    python benchmarks/bench_batch.py address [--data DIR] [--logs 8]
    python benchmarks/bench_batch.py many [--data DIR] [--logs 100]
    python benchmarks/bench_batch.py localization [--contacts 100] [--repeats 1]

``logs``: the talos-imu-push scenario (20 s, standard noise, IMU only: the base state is
estimated) simulated with seeds 0..7 (cached under --data), estimated with
``--noise standard --localize`` by ``estimate``'s function serially (the reference), then as
batch tasks on a LocalCluster of 1 and of 2 workers, alternately (the task phase timed after
the cluster started and warmed up; the whole ``run_batch`` too). ``address``: the same logs
through a ``dask scheduler`` with two ``dask worker`` processes, one of them SIGKILLed
mid-run. Every output is compared with the reference (bit-identical). The per-task cost
(CPU seconds per second of log) is what the README's scale-out figures use.

``many``: 100 short logs (1 s slices of the simulated logs, 10 of them bad), a batch, its
summary's row count, then the re-run (nothing to do) timed in-process and as a command.

``localization``: ``run_localization_benchmark`` serially and on a LocalCluster of 2 workers
in the same run, the figures compared (all but the timing keys).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

DATA = Path(os.environ.get("CR_BENCH_DATA", "/work/data/i24"))


def _logs(data: Path, count: int) -> list[Path]:
    from contact_residuals.io.log import write_log
    from contact_residuals.sim import load_scenario, simulate

    data.mkdir(parents=True, exist_ok=True)
    out = []
    for seed in range(count):
        p = data / f"push{seed}.npz"
        if not p.exists():
            print(f"simulating {p} ...", file=sys.stderr)
            write_log(p, simulate(load_scenario("talos-imu-push").with_(seed=seed)))
        out.append(p)
    return out


def _same(a: Path, b: Path) -> bool:
    from contact_residuals.io.estimate import read_estimate

    x, y = read_estimate(a), read_estimate(b)

    def equal(u: np.ndarray, v: np.ndarray) -> bool:  # NaN (no contact) equals NaN
        return bool(np.array_equal(u, v, equal_nan=u.dtype.kind == "f"))

    return sorted(x) == sorted(y) and all(equal(x[k], y[k]) for k in x)


def _reference(
    robot: Any, logs: list[Path], opts: Any, ref: Path
) -> tuple[list[float], list[float]]:
    """``estimate``'s function on each log, here: wall and CPU seconds per log."""
    from contact_residuals.pipeline.estimate_file import estimate_file

    walls, cpus = [], []
    for p in logs:
        t0, c0 = time.perf_counter(), time.process_time()
        estimate_file(robot, p, ref / f"{p.stem}.est.npz", opts)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return walls, cpus


def bench_logs(args: argparse.Namespace) -> dict[str, Any]:
    from contact_residuals.dynamics.model import load_robot
    from contact_residuals.jobs.batch import estimate_task, find_inputs, plan_batch, run_batch
    from contact_residuals.jobs.cluster import WarmUp, open_client, run_tasks
    from contact_residuals.pipeline.options import EstimateOptions

    logs = _logs(Path(args.data), args.logs)
    robot = load_robot("talos")
    opts = EstimateOptions(noise="standard", localize=True)
    tmp = Path(tempfile.mkdtemp(prefix="bench_batch_"))
    ref = tmp / "ref"
    serial, cpu = _reference(robot, logs, opts, ref)
    log_s = sum(20.0 for _ in logs)
    res: dict[str, Any] = {
        "logs": len(logs),
        "log_seconds": log_s,
        "options": opts.to_dict(),
        "serial_estimate_s": serial,
        "serial_total_s": sum(serial),
        "serial_cpu_s": cpu,
        "cpu_s_per_log_s": sum(cpu) / log_s,
    }
    phases: dict[int, list[float]] = {1: [], 2: []}
    # per phase: Σ task wall / phase wall (tasks running at once), Σ task CPU / phase wall
    # (cores actually got: the machine is shared)
    overlap: dict[int, list[float]] = {1: [], 2: []}
    cores: dict[int, list[float]] = {1: [], 2: []}
    identical = True
    for rep in range(args.repeats):
        for n in (1, 2):
            out = tmp / f"w{n}-{rep}"
            tasks = plan_batch(find_inputs(logs, out), out, "talos", opts)
            out.mkdir(parents=True)
            with open_client("local", n, warm=WarmUp("talos", False, opts)) as client:
                t0 = time.perf_counter()
                rows = run_tasks(estimate_task, tasks, client)
                phases[n].append(time.perf_counter() - t0)
            assert all(r["status"] == "ok" for r in rows), rows
            overlap[n].append(sum(r["wall_s"] for r in rows) / phases[n][-1])
            cores[n].append(sum(r.get("cpu_s", 0.0) for r in rows) / phases[n][-1])
            identical &= all(_same(out / f"{p.stem}.est.npz", ref / f"{p.stem}.est.npz")
                             for p in logs)  # fmt: skip
            print(
                f"repeat {rep}: {n} worker(s) {phases[n][-1]:.1f} s, tasks at once "
                f"{overlap[n][-1]:.2f}, cores used {cores[n][-1]:.2f}",
                file=sys.stderr,
            )
    res["task_phase_s"] = {str(k): v for k, v in phases.items()}
    res["tasks_at_once"] = {str(k): v for k, v in overlap.items()}
    res["cores_used"] = {str(k): v for k, v in cores.items()}
    res["speedup_2_over_1_per_repeat"] = [a / b for a, b in zip(phases[1], phases[2], strict=True)]
    res["identical_to_estimate"] = identical
    # the whole command path (cluster start and warm-up included)
    t0 = time.perf_counter()
    whole = run_batch(logs, "talos", tmp / "whole", opts, workers=2)
    res["run_batch_2_workers_total_s"] = time.perf_counter() - t0
    res["run_batch_ok"] = sum(r["status"] == "ok" for r in whole.rows)
    return res


def bench_address(args: argparse.Namespace) -> dict[str, Any]:
    from contact_residuals.dynamics.model import load_robot
    from contact_residuals.pipeline.options import EstimateOptions

    logs = _logs(Path(args.data), args.logs)
    opts = EstimateOptions(noise="standard", localize=True)
    tmp = Path(tempfile.mkdtemp(prefix="bench_address_"))
    _reference(load_robot("talos"), logs, opts, tmp / "ref")
    return _through_address(logs, opts, tmp / "ref", tmp)


def _dask(*a: str) -> list[str]:
    exe = Path(sys.executable).parent / "dask"
    return [str(exe), *a] if exe.exists() else [sys.executable, "-m", "dask", *a]


def _through_address(logs: list[Path], opts: Any, ref: Path, tmp: Path) -> dict[str, Any]:
    """A dask scheduler and two dask worker processes; w0 SIGKILLed while it holds a task."""
    from distributed import Client

    sched = tmp / "scheduler.json"
    procs = []

    def start(*a: str) -> subprocess.Popen[bytes]:
        p = subprocess.Popen(_dask(*a), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             start_new_session=True)  # fmt: skip
        procs.append(p)
        return p

    try:
        start("scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
              "--scheduler-file", str(sched))  # fmt: skip
        ws = [start("worker", "--scheduler-file", str(sched), "--nthreads", "1", "--no-nanny",
                    "--no-dashboard", "--name", f"w{i}") for i in range(2)]  # fmt: skip
        while not sched.exists():
            time.sleep(0.2)
        address = json.loads(sched.read_text())["address"]
        out = tmp / "address"
        with Client(address, timeout="60s") as client:
            client.wait_for_workers(2, timeout=120)
            t0 = time.perf_counter()
            run = subprocess.Popen(
                [sys.executable, "-m", "contact_residuals", "batch", *map(str, logs), "--robot",
                 "talos", "--out", str(out), "--noise", "standard", "--localize",
                 "--scheduler", address], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                text=True,
            )  # fmt: skip
            killed_at = None
            while killed_at is None and run.poll() is None:
                info, busy = client.scheduler_info()["workers"], client.processing()
                if any(w["name"] == "w0" and busy.get(a) for a, w in info.items()):
                    time.sleep(2.0)  # well inside the task
                    os.kill(ws[0].pid, signal.SIGKILL)
                    killed_at = time.perf_counter() - t0
                time.sleep(0.1)
            stdout, stderr = run.communicate()
            wall = time.perf_counter() - t0
        leftovers = [p.name for p in out.iterdir() if p.name.startswith(".")]
        return {
            "exit_status": run.returncode,
            "stdout": stdout.strip(),
            "killed_worker_at_s": killed_at,
            "wall_s": wall,
            "identical_to_estimate": all(
                _same(out / f"{p.stem}.est.npz", ref / f"{p.stem}.est.npz") for p in logs
            ),
            "temporary_files_left": leftovers,
        }
    finally:
        for p in reversed(procs):  # the workers first: they wait for a lost scheduler
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


def bench_many(args: argparse.Namespace) -> dict[str, Any]:
    from contact_residuals.dynamics.model import load_robot
    from contact_residuals.io.log import read_log, write_log
    from contact_residuals.jobs.batch import run_batch
    from contact_residuals.pipeline.options import EstimateOptions

    robot = load_robot("talos")
    sources = [read_log(p, robot).to_dict() for p in _logs(Path(args.data), 8)]
    tmp = Path(tempfile.mkdtemp(prefix="bench_many_"))
    folder = tmp / "logs"
    folder.mkdir()
    bad = 0
    for i in range(args.logs):
        src = sources[i % len(sources)]
        k = 1000 * (i // len(sources) % 19)
        part = {key: (v[k : k + 1000] if isinstance(v, np.ndarray) and v.ndim and
                      v.shape[0] == src["time"].shape[0] else v)
                for key, v in src.items()}  # fmt: skip
        part["time"] = part["time"] - part["time"][0]
        if i % 10 == 9:  # a bad one: NaN, or not a log at all
            bad += 1
            if i % 20 == 9:
                part["q"] = part["q"].copy()
                part["q"][10, 0] = np.nan
                with open(folder / f"log{i:03d}.npz", "wb") as fh:
                    np.savez(fh, **{k2: v for k2, v in part.items() if v is not None})
            else:
                (folder / f"log{i:03d}.npz").write_text("truncated\n")
            continue
        write_log(folder / f"log{i:03d}.npz", {k2: v for k2, v in part.items() if v is not None})
    out = tmp / "out"
    opts = EstimateOptions(classical=False)
    t0 = time.perf_counter()
    first = run_batch([folder], "talos", out, opts, workers=2)
    t_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    again = run_batch([folder], "talos", out, opts, workers=2)
    t_again = time.perf_counter() - t0
    t0 = time.perf_counter()
    cmd = subprocess.run(
        [sys.executable, "-m", "contact_residuals", "batch", str(folder), "--robot", "talos",
         "--out", str(out), "--no-classical"], capture_output=True, text=True,
    )  # fmt: skip
    t_cmd = time.perf_counter() - t0
    import pyarrow.parquet as pq

    rows = pq.read_table(out / "summary.parquet").to_pylist()
    return {
        "logs": args.logs,
        "bad_logs": bad,
        "first_run_s": t_first,
        "first_run_failed": len(first.failed),
        "summary_rows": len(rows),
        "summary_errors": sum(r["status"] == "error" for r in rows),
        "rerun_in_process_s": t_again,
        "rerun_estimated": sum(r["status"] == "ok" for r in again.rows),
        "rerun_command_s": t_cmd,
        "rerun_command_exit_status": cmd.returncode,
        "rerun_command_stdout": cmd.stdout.strip(),
    }


def bench_localization(args: argparse.Namespace) -> dict[str, Any]:
    from contact_residuals.jobs.localization_benchmark import run_localization_benchmark

    timing_keys = {"localize_log_time_per_push_ms", "median_query_ms"}

    def figures(res: dict[str, Any]) -> dict[str, Any]:
        return {k: ({kk: vv for kk, vv in v.items() if kk not in timing_keys}
                    if isinstance(v, dict) else v) for k, v in res.items()}  # fmt: skip

    out: dict[str, Any] = {"contacts": args.contacts, "pairs": args.pairs, "repeats": []}
    for _ in range(args.repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        serial = run_localization_benchmark("talos", args.contacts, args.pairs, timing=False)
        t_serial, c_serial = time.perf_counter() - t0, time.process_time() - c0
        t0 = time.perf_counter()
        dist = run_localization_benchmark(
            "talos", args.contacts, args.pairs, timing=False, scheduler="local", workers=2
        )
        t_dist = time.perf_counter() - t0
        out["repeats"].append({
            "serial_s": t_serial, "two_workers_s": t_dist, "speedup": t_serial / t_dist,
            "same_figures": json.dumps(figures(serial), sort_keys=True, default=float)
            == json.dumps(figures(dist), sort_keys=True, default=float),
            "serial_s_per_push": t_serial / max(args.contacts + args.pairs, 1),
            "serial_cpu_s_per_push": c_serial / max(args.contacts + args.pairs, 1),
        })  # fmt: skip
        print(json.dumps(out["repeats"][-1]), file=sys.stderr)
    out["noise_free_within_2cm"] = serial.get("noise_free", {}).get("within_2cm")
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    p = sub.add_parser("logs")
    p.add_argument("--data", default=str(DATA))
    p.add_argument("--logs", type=int, default=8)
    p.add_argument("--repeats", type=int, default=2)
    p = sub.add_parser("address")
    p.add_argument("--data", default=str(DATA))
    p.add_argument("--logs", type=int, default=8)
    p = sub.add_parser("many")
    p.add_argument("--data", default=str(DATA))
    p.add_argument("--logs", type=int, default=100)
    p = sub.add_parser("localization")
    p.add_argument("--contacts", type=int, default=100)
    p.add_argument("--pairs", type=int, default=0)
    p.add_argument("--repeats", type=int, default=1)
    args = ap.parse_args()
    fn = {"logs": bench_logs, "address": bench_address, "many": bench_many,
          "localization": bench_localization}[args.what]  # fmt: skip
    print(json.dumps(fn(args), indent=2, default=float))
    return 0


if __name__ == "__main__":
    os.environ.setdefault("MUJOCO_GL", "egl")
    sys.exit(main())
