"""``contact-residuals batch``: one estimate per log on a Dask cluster, and a summary table.

Each input (an npz log, a CSV file, a bag, or a folder of them) is one task: the same
:func:`~contact_residuals.pipeline.estimate_file.estimate_file` as ``estimate`` (so the
estimates are bit-identical to ``estimate``'s) writes ``OUT_DIR/<name>.est.npz`` (or
``.est.mcap``) atomically, then its record ``OUT_DIR/<name>.est.json`` (the task's summary
row and the fingerprint of what made it). When every task is done, ``summary.parquet`` and
``summary.csv`` list every input (:mod:`.summary`).

Nothing lost, nothing redone:

- a re-run skips a log whose estimate and record exist, whose record has the run's
  fingerprint (the options' digest, the robot, the bag mapping and noise files, the package
  version) and whose estimate is newer than its input and than those files (``force``
  redoes it);
- a bad log is an error row (one line; its record keeps it an error row, without a new
  attempt, until the log changes) and the others finish; an internal error is retried by the
  next run; a task whose worker dies is
  rescheduled by Dask on another worker; the temporary files of a killed attempt are
  removed when the run ends, so that ``OUT_DIR`` holds complete outputs only;
- :func:`run_batch` reports the failed logs; the command exits non-zero when there are any.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import socket
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from contact_residuals.errors import ContactResidualsError
from contact_residuals.pipeline.options import EstimateOptions

__all__ = [
    "BatchResult",
    "BatchTask",
    "LOG_SUFFIXES",
    "estimate_task",
    "find_inputs",
    "fingerprint",
    "plan_batch",
    "run_batch",
]

#: files a folder given as input contributes (bags: also rosbag2 folders)
LOG_SUFFIXES = (".npz", ".csv", ".mcap", ".db3", ".bag")
#: suffixes of the outputs (never inputs)
OUTPUT_SUFFIXES = (".est.npz", ".est.mcap", ".est.json")
RECORD_VERSION = 1


@dataclass(frozen=True)
class BatchTask:
    """One log's task (picklable: sent to a worker).

    Attributes:
        source: the input; name: its output stem; out: the estimate path; record: the
        record path; robot: the ``--robot`` value; allow_inconsistent: keep inconsistent
        inertias; options: the estimate options; mapping: the bag mapping (TOML) or None;
        fingerprint: see :func:`fingerprint`; fixed_base: ``--fixed-base`` (the robot's root
        link mounted).
    """

    source: str
    name: str
    out: str
    record: str
    robot: str
    allow_inconsistent: bool
    options: EstimateOptions
    mapping: str | None
    fingerprint: str
    fixed_base: bool = False


@dataclass(frozen=True)
class BatchResult:
    """The rows of every input (the summary's order) and the summary files."""

    rows: list[dict[str, Any]]
    parquet: Path
    csv: Path
    seconds: float

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for r in self.rows if r["status"] == "error"]

    @property
    def skipped(self) -> list[dict[str, Any]]:
        return [r for r in self.rows if r["status"] == "skipped"]


# ---------------------------------------------------------------------------- inputs
def _is_output(p: Path) -> bool:
    return any(p.name.endswith(s) for s in OUTPUT_SUFFIXES) or p.name.startswith("summary.")


def find_inputs(paths: Iterable[str | Path], out_dir: str | Path) -> list[Path]:
    """The logs of the command line: files as given, folders expanded to their log files
    and rosbag2 folders (not recursively; sorted; outputs of a batch excluded).

    Raises:
        ContactResidualsError: a path that does not exist, or no log at all.
    """
    from contact_residuals.io.bag_mapping import is_bag

    out = Path(out_dir).resolve()
    found: list[Path] = []
    for raw in paths:
        p = Path(raw)
        if not p.exists():
            raise ContactResidualsError(f"input not found: {p}")
        if p.is_dir() and not is_bag(p):
            for child in sorted(p.iterdir()):
                if child.resolve() == out or child.name.startswith(".") or _is_output(child):
                    continue
                if (child.is_file() and child.suffix in LOG_SUFFIXES) or (
                    child.is_dir() and is_bag(child)
                ):
                    found.append(child)
        else:
            found.append(p)
    if not found:
        raise ContactResidualsError("no log among the inputs (.npz, .csv, bags)")
    return found


def _name(p: Path) -> str:
    return p.name if p.is_dir() else p.stem


def _mtime(p: Path) -> float:
    """Latest modification of a file, or of a folder's files (a rosbag2 folder)."""
    if p.is_dir():
        times = [f.stat().st_mtime for f in p.rglob("*") if f.is_file()]
        return max([p.stat().st_mtime, *times])
    return p.stat().st_mtime


def _file_digest(p: Path) -> str:
    h = hashlib.sha256()
    files = sorted(f for f in p.rglob("*") if f.is_file()) if p.is_dir() else [p]
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def _option_files(robot: str, options: EstimateOptions, mapping: str | None) -> list[Path]:
    """Files whose content makes the estimates: a robot given as a path, the mapping, a
    noise file."""
    files = [Path(robot)] if Path(robot).exists() else []
    if mapping:
        files.append(Path(mapping))
    if isinstance(options.noise, str) and options.noise != "standard":
        files.append(Path(options.noise))
    return files


def fingerprint(robot: str, options: EstimateOptions, mapping: str | None, fmt: str) -> str:
    """SHA-256 of what makes an estimate besides its log: the options' digest, the robot
    (name, or the content of its URDF / calibrated folder), the mapping and noise files'
    contents, the output format and the package version."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        ver = version("contact_residuals")
    except PackageNotFoundError:  # pragma: no cover - a source tree without install
        ver = "?"
    parts = [f"record {RECORD_VERSION}", ver, options.digest(), robot, fmt]
    for f in _option_files(robot, options, mapping):
        parts.append(f"{f.name}:{_file_digest(f) if f.exists() else 'missing'}")
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


def _up_to_date(task: BatchTask, option_files: Sequence[Path]) -> dict[str, Any] | None:
    """The recorded row of a task whose outputs are complete and current, else None."""
    out, record, source = Path(task.out), Path(task.record), Path(task.source)
    try:
        data = json.loads(record.read_text())
        row = data["row"]
        # an estimate is current when newer than its inputs; a bad log's record, when the
        # record is (the log has not been replaced since it failed)
        made = out if row["status"] == "ok" else record
        t_made = made.stat().st_mtime
        newest_input = max([_mtime(source), *(_mtime(f) for f in option_files if f.exists())])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if data.get("fingerprint") != task.fingerprint or data.get("input") != str(source.resolve()):
        return None
    return row if isinstance(row, dict) and t_made >= newest_input else None


def plan_batch(
    inputs: Sequence[Path],
    out_dir: Path,
    robot: str,
    options: EstimateOptions,
    mapping: str | None = None,
    fmt: str = "npz",
    allow_inconsistent: bool = False,
    fixed_base: bool = False,
) -> list[BatchTask]:
    """One task per input (no two inputs may share an output name).

    Raises:
        ContactResidualsError: two inputs with one name, or an unknown format.
    """
    if fmt not in ("npz", "mcap"):
        raise ContactResidualsError(f"--format must be npz or mcap, got {fmt!r}")
    fp = fingerprint(robot, options, mapping, fmt)
    if fixed_base:  # the same URDF mounted is another model
        fp = hashlib.sha256((fp + "|fixed-base").encode()).hexdigest()
    seen: dict[str, Path] = {}
    tasks = []
    for src in inputs:
        name = _name(src)
        if name in seen:
            raise ContactResidualsError(
                f"inputs {seen[name]} and {src} would both write {out_dir / name}.est.{fmt}"
            )
        seen[name] = src
        tasks.append(
            BatchTask(
                source=str(src), name=name, out=str(out_dir / f"{name}.est.{fmt}"),
                record=str(out_dir / f"{name}.est.json"), robot=robot,
                allow_inconsistent=allow_inconsistent, options=options, mapping=mapping,
                fingerprint=fp, fixed_base=fixed_base,
            )
        )  # fmt: skip
    return tasks


# ---------------------------------------------------------------------------- the task
def _base_row(task: BatchTask) -> dict[str, Any]:
    return {"log": task.name, "input": task.source, "output": task.out, "error": ""}


def estimate_task(task: BatchTask) -> dict[str, Any]:
    """Estimate one log (on a worker): its summary row, ``status`` "ok" or "error" (a bad
    log never raises). The estimate, then the record, are written atomically."""
    from contact_residuals.io.files import atomic_output
    from contact_residuals.jobs.cluster import cached_robot
    from contact_residuals.jobs.summary import SummaryAccumulator
    from contact_residuals.pipeline.estimate_file import estimate_file

    t0, c0 = time.perf_counter(), time.process_time()
    row = _base_row(task)
    bad_input = False
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            robot = cached_robot(task.robot, task.allow_inconsistent, task.fixed_base)
            acc = SummaryAccumulator()
            estimate_file(robot, task.source, task.out, task.options, mapping=task.mapping,
                          on_estimate=acc.add)  # fmt: skip
            row.update(acc.row(), status="ok")
        except (ContactResidualsError, OSError) as exc:
            row.update(status="error", error=_one_line(exc))
            bad_input = True
        except Exception as exc:  # a bug on one log: reported on its row, the others go on
            row.update(status="error", error=f"internal error: {type(exc).__name__}: {exc}")
    messages = dict.fromkeys(" ".join(str(w.message).split()) for w in caught)
    row["warnings"] = "; ".join(messages)
    row["wall_s"] = time.perf_counter() - t0
    row["cpu_s"] = time.process_time() - c0
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    row["error"] = " ".join(str(row["error"]).split())
    # a bad input fails again until it changes: recorded like a result; an internal error
    # (or a dead worker) is not, and is retried by the next run
    if row["status"] == "ok" or bad_input:
        record = {
            "version": RECORD_VERSION,
            "fingerprint": task.fingerprint,
            "input": str(Path(task.source).resolve()),
            "options": task.options.to_dict(),
            "row": row,
        }
        with atomic_output(task.record) as tmp:
            tmp.write_text(json.dumps(record, indent=1, default=_json_default) + "\n")
    return row


def _json_default(v: Any) -> Any:
    return float(v) if hasattr(v, "__float__") else str(v)


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.strerror and exc.filename:
        return f"{exc.strerror}: {exc.filename}"
    return " ".join(str(exc).split()) or type(exc).__name__


def _remove_stale_temporaries(tasks: Sequence[BatchTask]) -> None:
    """The temporary files of attempts that did not finish (a killed worker's)."""
    for task in tasks:
        for path in (Path(task.out), Path(task.record)):
            for tmp in path.parent.glob(f".{path.name}.*.tmp"):
                with contextlib.suppress(OSError):
                    tmp.unlink()


# ---------------------------------------------------------------------------- the run
def run_batch(
    inputs: Sequence[str | Path],
    robot: str,
    out_dir: str | Path,
    options: EstimateOptions | None = None,
    mapping: str | None = None,
    scheduler: str | None = "local",
    workers: int | None = None,
    force: bool = False,
    fmt: str = "npz",
    allow_inconsistent: bool = False,
    progress: bool = False,
    before_run: Callable[[], None] | None = None,
    fixed_base: bool = False,
) -> BatchResult:
    """Estimate every log of ``inputs`` on a Dask cluster and write the summary table.

    Args:
        inputs: logs, bags, CSV files or folders of them (:func:`find_inputs`).
        robot: bundled name, URDF or calibrated robot folder (loaded once per worker).
        out_dir: the output folder (created).
        options: the estimate options (default ``EstimateOptions()``).
        mapping: topic mapping of the bags.
        scheduler: ``"local"`` (a LocalCluster of ``workers`` processes), a scheduler
            address, or None (in this process, serially).
        workers: worker processes of the LocalCluster (default: the machine's cores).
        force: redo the logs whose estimate is up to date.
        fmt: ``"npz"`` or ``"mcap"``.
        allow_inconsistent: keep inertias that violate the triangle inequality.
        progress: a progress bar over the logs on stderr.
        before_run: called once when some log is to be estimated, before the cluster starts
            (e.g. checks against the robot model, skipped by a run with nothing to do).
        fixed_base: mount the robot's root link (``--fixed-base``).

    Returns:
        Every input's row, in input order, and the summary files.

    Raises:
        ContactResidualsError: bad inputs or output folder, unreachable scheduler (nothing
            estimated); a bad log is not raised but reported in its row.
    """
    from contact_residuals.jobs.cluster import TaskFailure, WarmUp, open_client, run_tasks
    from contact_residuals.jobs.summary import write_summary

    t0 = time.perf_counter()
    opts = options if options is not None else EstimateOptions()
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ContactResidualsError(f"--out {out} exists and is not a directory")
    logs = find_inputs(inputs, out)
    if mapping is not None and not Path(mapping).is_file():
        raise ContactResidualsError(f"mapping file not found: {mapping}")
    tasks = plan_batch(logs, out, robot, opts, mapping, fmt, allow_inconsistent, fixed_base)
    out.mkdir(parents=True, exist_ok=True)
    option_files = _option_files(robot, opts, mapping)
    rows: list[dict[str, Any] | None] = [None] * len(tasks)
    todo: list[int] = []
    for i, task in enumerate(tasks):
        done = None if force else _up_to_date(task, option_files)
        if done is not None:  # a bad log stays an error row (the exit status says so)
            rows[i] = {**done, "status": "skipped" if done["status"] == "ok" else "error"}
        else:
            todo.append(i)
    if todo:
        if before_run is not None:
            before_run()
        _remove_stale_temporaries([tasks[i] for i in todo])
        pending = [tasks[i] for i in todo]
        if scheduler is None:
            results = run_tasks(estimate_task, pending, None, progress, "batch", "log")
        else:
            warm = WarmUp(robot, allow_inconsistent, opts)
            with open_client(scheduler, workers, warm=warm) as client:
                results = run_tasks(estimate_task, pending, client, progress, "batch", "log")
        for i, res in zip(todo, results, strict=True):
            if isinstance(res, TaskFailure):  # its workers kept dying (KilledWorker)
                res = {**_base_row(tasks[i]), "status": "error", "error": res.text}
            rows[i] = res
        _remove_stale_temporaries([tasks[i] for i in todo])
    final = [r for r in rows if r is not None]
    parquet, csv_path = write_summary(final, out)
    return BatchResult(final, parquet, csv_path, time.perf_counter() - t0)
