"""Dask for the jobs (DESIGN.md "Dependencies"): a client on an in-process ``LocalCluster``
or on any scheduler address, the workers' warm-up, and one map over tasks with a progress bar
that the batch and the Monte-Carlo benchmarks share.

``scheduler`` is ``"local"`` (a ``LocalCluster`` of ``workers`` single-threaded worker
processes started here: the estimators hold the GIL, so one thread per process), an address
(``tcp://host:8786``: a ``dask scheduler`` with its ``dask worker`` processes, or a SLURM /
Kubernetes cluster started by dask-jobqueue / dask-kubernetes) or None: the tasks run here,
one after the other, without Dask (the reference of "figures equal a serial run's").

Failures: a task whose worker dies (killed, out of memory) is rescheduled on another worker
by the scheduler (``distributed.scheduler.allowed-failures`` deaths per task, default 3);
an exception inside a task is retried ``retries`` times and then reported for that task
only. Memory: each worker of a ``LocalCluster`` gets ``memory_limit`` (default: the
machine's memory over the workers), over which Dask pauses and then restarts it.

Numba: the kernels are compiled with ``cache=True`` into one on-disk directory per hash of
the kernels' source set (:mod:`contact_residuals.numba_cache`: ``~/.cache/contact_residuals/
numba/contact_residuals-<hash>``, or under a user-set ``NUMBA_CACHE_DIR``). A worker imports
the same package, so it computes the same directory (a child process inherits it) and shares
the cache with every worker of a machine, and with a cluster's nodes that share the install
and the home or ``NUMBA_CACHE_DIR``; a node with other sources gets its own directory, never
stale code. :class:`WarmUp` loads the kernels, and the robot, when a worker starts, so that
no task pays for them.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import uuid
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from distributed import WorkerPlugin

from contact_residuals.errors import ContactResidualsError

__all__ = [
    "LOCAL",
    "TaskFailure",
    "WarmUp",
    "open_client",
    "run_jobs",
    "run_tasks",
    "cached_robot",
    "warm_up",
]

#: Dask settings of the in-process LocalCluster: its workers' sampling profiler (a stack walk
#: every 10 ms under the GIL), the memory monitor at 10 Hz and the event-loop ticks at 50 Hz
#: cost the workers ≈ 10 % of their CPU and the scheduler's process ≈ 4 % of a core on a
#: machine whose cores all run tasks (``benchmarks/bench_batch.py``); every figure stays.
LOCAL_CLUSTER_CONFIG: dict[str, Any] = {
    "distributed.worker.profile.enabled": False,
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.admin.tick.interval": "1s",
}

#: ``--scheduler`` value of an in-process LocalCluster
LOCAL = "local"

_ROBOTS: dict[tuple[str, bool, bool], Any] = {}


def cached_robot(spec: str, allow_inconsistent: bool = False, fixed_base: bool = False) -> Any:
    """The robot of a ``--robot`` value (``--fixed-base``), loaded once per process (worker)."""
    key = (spec, allow_inconsistent, fixed_base)
    if key not in _ROBOTS:
        from contact_residuals.dynamics.model import load_robot

        _ROBOTS[key] = load_robot(
            spec, allow_inconsistent=allow_inconsistent, fixed_base=fixed_base
        )
    return _ROBOTS[key]


def warm_up(
    robot_spec: str | None = None, allow_inconsistent: bool = False, options: Any = None
) -> float:
    """Load the robot and the numba kernels of the estimators (compiled on the first run of a
    machine, read from numba's on-disk cache after): 5-sample estimates with the
    first-order and the Kalman residuals and, with ``options``, the run's own settings on
    the given base state. Returns the seconds it took."""
    import time
    import warnings

    import numpy as np

    from contact_residuals.io.log import RobotLog
    from contact_residuals.pipeline.estimation import estimate_log

    t0 = time.perf_counter()
    robot = cached_robot(robot_spec or "talos", allow_inconsistent)
    T, n = 5, robot.n
    frames = [f for f in robot.feet if f]
    k = len(frames)
    quat = np.zeros((T, 4))
    quat[:, 3] = 1.0
    log = RobotLog(
        time=np.arange(T, dtype=np.float64) * 1e-3,
        joint_names=tuple(robot.joint_names),
        q=np.tile(robot.reference_posture(), (T, 1)),
        dq=np.zeros((T, n)),
        tau_motor=np.zeros((T, n)),
        base_quaternion=quat,
        base_angular_velocity=np.zeros((T, 3)),
        base_linear_velocity=np.zeros((T, 3)),
        ft_frames=tuple(frames),
        ft_force=np.zeros((T, k, 3)),
        ft_moment=np.zeros((T, k, 3)),
        base_position=np.zeros((T, 3)),
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a made-up log: its warnings are no one's
        for observer in ("first-order", "kalman"):
            estimate_log(robot, log, observer=observer, noise="standard", base_state="given")
        if options is not None:
            estimate_log(robot, log, options.replace(base_state="given"))
    return time.perf_counter() - t0


class WarmUp(WorkerPlugin):  # type: ignore[misc]
    """Dask worker plugin: :func:`warm_up` when a worker starts (also one that joins later,
    e.g. the replacement of a killed worker). A failure is logged, never fatal: the tasks
    then load what they need themselves."""

    name = "contact-residuals-warm-up"

    def __init__(
        self, robot_spec: str | None = None, allow_inconsistent: bool = False, options: Any = None
    ) -> None:
        self.robot_spec = robot_spec
        self.allow_inconsistent = allow_inconsistent
        self.options = options

    def setup(self, worker: Any) -> None:
        try:
            warm_up(self.robot_spec, self.allow_inconsistent, self.options)
        except Exception as exc:  # the tasks will report a real problem themselves
            logging.getLogger(__name__).warning("warm-up failed: %s", exc)


@contextlib.contextmanager
def open_client(
    scheduler: str = LOCAL,
    workers: int | None = None,
    warm: WarmUp | None = None,
    memory_limit: str | int | None = None,
) -> Iterator[Any]:
    """A ``distributed.Client`` on a new LocalCluster (``"local"``) or a scheduler address,
    closed (and the LocalCluster stopped) on exit.

    Args:
        scheduler: ``"local"`` or an address (``tcp://127.0.0.1:8786``).
        workers: worker processes of the LocalCluster (default: the machine's cores).
        warm: a worker plugin registered on every worker (current and future).
        memory_limit: per worker of the LocalCluster (default: ``"auto"``).

    Raises:
        ContactResidualsError: ``workers`` with an address, or an unreachable scheduler.
    """
    from distributed import Client, LocalCluster

    # Dask's own messages (a worker lost, a task rescheduled) are not the command's output
    for name in ("distributed", "tornado"):
        logging.getLogger(name).setLevel(logging.ERROR)
    import dask

    cluster = None
    quiet = contextlib.ExitStack()
    if scheduler == LOCAL:
        n = workers or os.cpu_count() or 1
        # the nannies hand the settings to the worker processes they start
        quiet.enter_context(dask.config.set(LOCAL_CLUSTER_CONFIG))
        cluster = LocalCluster(
            n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
            memory_limit=memory_limit if memory_limit is not None else "auto",
        )  # fmt: skip
        client = Client(cluster)
    else:
        if workers is not None:
            raise ContactResidualsError(
                "--workers sets the size of a local cluster; a scheduler at an address has "
                "the workers started for it"
            )

        try:  # Dask's connect timeout (DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT)
            client = Client(scheduler, timeout=dask.config.get("distributed.comm.timeouts.connect"))
        except (OSError, TimeoutError, ValueError) as exc:
            raise ContactResidualsError(
                f"cannot reach the Dask scheduler at {scheduler} ({exc})"
            ) from None
    try:
        if warm is not None:
            client.register_plugin(warm, name=WarmUp.name)
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
        quiet.close()


class TaskFailure:
    """What :func:`run_tasks` returns for a task that failed (its exception, one line)."""

    def __init__(self, text: str) -> None:
        self.text = text

    def __repr__(self) -> str:
        return f"TaskFailure({self.text!r})"


def _text(exc: BaseException) -> str:
    msg = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


def run_tasks(
    fn: Callable[[Any], Any],
    items: Sequence[Any],
    client: Any = None,
    progress: bool = False,
    desc: str = "tasks",
    unit: str = "task",
    retries: int = 1,
    on_done: Callable[[int], object] | None = None,
) -> list[Any]:
    """``[fn(item) for item in items]`` on a Dask client, or here when ``client`` is None.

    Args:
        fn: a module-level function (pickled by reference to the workers).
        items: its arguments, one task each.
        client: a ``distributed.Client`` (:func:`open_client`), or None to run serially.
        progress: a progress bar over the tasks on stderr.
        desc, unit: the bar's label and unit.
        retries: re-runs of a task whose function raised (a dead worker's task is
            rescheduled by the scheduler regardless).
        on_done: called with the index of each task when it is done.

    Returns:
        The results in the order of ``items``; on a client, a :class:`TaskFailure` in place
        of a task that failed for good (serially, the exception propagates).
    """
    from tqdm import tqdm

    bar = tqdm(total=len(items), desc=desc, unit=unit, file=sys.stderr, disable=not progress)
    with bar:
        if client is None:
            out = []
            for i, item in enumerate(items):
                out.append(fn(item))
                bar.update(1)
                if on_done is not None:
                    on_done(i)
            return out
        from distributed import as_completed

        run = uuid.uuid4().hex[:8]
        name = getattr(fn, "__name__", "task")
        keys = [f"{name}-{i}-{run}" for i in range(len(items))]
        futures = client.map(fn, list(items), key=keys, pure=False, retries=retries)
        index = {f.key: i for i, f in enumerate(futures)}
        results: list[Any] = [None] * len(items)
        for fut in as_completed(futures):
            i = index[fut.key]
            if fut.status == "finished":
                results[i] = fut.result()
            else:
                exc = fut.exception()
                results[i] = TaskFailure(_text(exc) if exc is not None else fut.status)
            fut.release()
            bar.update(1)
            if on_done is not None:
                on_done(i)
        return results


def run_jobs(
    fn: Callable[[Any], Any],
    items: Sequence[Any],
    scheduler: str | None = None,
    workers: int | None = None,
    robot: str | None = None,
    on_done: Callable[[int], object] | None = None,
) -> list[Any]:
    """The tasks of a benchmark: :func:`run_tasks` here (``scheduler`` None) or on a cluster
    of :func:`open_client` (workers warmed up with ``robot``); every task must succeed.

    Raises:
        RuntimeError: a task failed on the cluster (its exception, one line).
    """
    if scheduler is None:
        return run_tasks(fn, items, None, on_done=on_done)
    with open_client(scheduler, workers, warm=WarmUp(robot)) as client:
        results = run_tasks(fn, items, client, on_done=on_done)
    for res in results:
        if isinstance(res, TaskFailure):
            raise RuntimeError(f"a task of the benchmark failed: {res.text}")
    return results
