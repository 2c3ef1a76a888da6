"""A log file in, an estimate file out: what ``estimate`` does for one input and each task of
``batch`` does for its log (the same function, so that their outputs are bit-identical).

An npz log or a CSV file is read in memory; a bag (with its topic mapping) streams chunk by
chunk in memory of one chunk when the options allow it
(:attr:`~contact_residuals.pipeline.options.EstimateOptions.streamable`), else it is read
whole. The output (``.npz``, or ``.mcap`` as an MCAP bag) is written atomically: a failure
leaves no partial file.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.dynamics.model import RobotModel
from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.log import RobotLog
from contact_residuals.pipeline.options import EstimateOptions

__all__ = ["EstimatedFile", "estimate_file", "read_source"]

PathLike = str | Path
#: receives each estimate dictionary written: the whole estimate, or each chunk of a stream
OnEstimate = Callable[[dict[str, NDArray[Any]], RobotLog | None], None]


@dataclass(frozen=True)
class EstimatedFile:
    """What :func:`estimate_file` wrote.

    Attributes:
        path: the output file; samples: rows of the estimate; streamed: the input was a bag
            estimated chunk by chunk.
    """

    path: Path
    samples: int
    streamed: bool


def read_source(
    path: PathLike,
    robot: RobotModel,
    mapping: PathLike | None = None,
    torques: bool = True,
    clock: str = "auto",
) -> RobotLog:
    """The log of an npz log, a CSV file (with a column mapping when it has no header) or
    (with its topic mapping) a bag, in memory (``torques=False``: an npz or CSV log may lack
    ``tau_motor``). An npz or CSV log's rows get the sample times of ``clock``
    (:func:`with_clock`); a bag's clock is its mapping's.

    Raises:
        ContactResidualsError: a bag without mapping, or any reader's error.
    """
    from contact_residuals.io.bag_mapping import is_bag

    log = _read_source(path, robot, mapping, torques)
    return log if is_bag(path) else with_clock(log, clock)


def with_clock(log: RobotLog, mode: str = "auto") -> RobotLog:
    """The log with its rows' sample times from the clock model of its stamps
    (:func:`~contact_residuals.io.clock.log_times`; metadata ``clock`` = its report when it
    changed them); the log itself when the model keeps the stamps."""
    from dataclasses import replace

    from contact_residuals.io.clock import log_times

    t, report = log_times(log.time, mode, "rows")
    if t is log.time:
        return log
    meta = {**log.metadata, "clock": report.as_dict()}
    return replace(log, time=t, extra={**log.extra, "metadata": np.array(json.dumps(meta))})


def _read_source(
    path: PathLike, robot: RobotModel, mapping: PathLike | None, torques: bool
) -> RobotLog:
    from contact_residuals.io.bag_mapping import is_bag, read_mapping
    from contact_residuals.io.bags import read_bag
    from contact_residuals.io.csv_log import is_csv, read_csv
    from contact_residuals.io.log import read_log

    if is_bag(path):
        if not mapping:
            raise ContactResidualsError(f"{path} is a bag: give its topics with --map MAP.toml")
        return read_bag(path, robot, read_mapping(mapping))
    if is_csv(path):
        from contact_residuals.io.csv_columns import (
            is_column_mapping,
            read_column_mapping,
            read_columns_csv,
        )

        if mapping and is_column_mapping(mapping):  # header-less: columns by index ([csv])
            log = read_columns_csv(path, read_column_mapping(mapping), robot, torques)
            if robot.floating:  # the log has no base state: only a fixed base explains it
                raise ContactResidualsError(
                    f"{path}: a header-less CSV has no base state; robot {robot.name!r} has a "
                    "floating base (an arm on its mount: --fixed-base)"
                )
            return log
        return read_csv(path, robot, torques)
    return read_log(path, robot, torques)


def estimate_file(
    robot: RobotModel,
    source: PathLike,
    out: PathLike,
    options: EstimateOptions,
    mapping: PathLike | None = None,
    progress: bool = False,
    on_estimate: OnEstimate | None = None,
) -> EstimatedFile:
    """Estimate one log file and write the estimate atomically (DESIGN.md "Files").

    Args:
        robot: the robot of the log.
        source: npz log, CSV file or bag (``mapping`` needed).
        out: ``.npz`` estimate, or ``.mcap`` for an MCAP bag.
        options: the estimate options.
        mapping: topic mapping (TOML) of a bag.
        progress: progress bars on stderr.
        on_estimate: called with each estimate dictionary before it is written (the whole
            estimate and its log, or each chunk of a streamed bag and None).

    Returns:
        The output path, its sample count, whether the input streamed.

    Raises:
        ContactResidualsError: bad input (one line), nothing written.
    """
    from contact_residuals.io.bag_mapping import is_bag

    dest = Path(out)
    if is_bag(source) and mapping and options.streamable:
        T = _estimate_bag_stream(robot, source, dest, options, mapping, progress, on_estimate)
        return EstimatedFile(dest, T, True)
    from contact_residuals.pipeline.estimation import estimate_log

    log = read_source(source, robot, mapping, clock=options.clock)
    result = dict(estimate_log(robot, log, options=options, progress=progress))
    if "time_origin_ns" in log.metadata or log.metadata.get("clock"):
        meta = json.loads(str(result["metadata"][()])) if "metadata" in result else {}
        if "time_origin_ns" in log.metadata:  # a bag's clock, for the exported stamps
            meta["time_origin_ns"] = log.metadata["time_origin_ns"]
        if log.metadata.get("clock"):  # the rows' or joint states' clock model (io/clock.py)
            meta["clock"] = log.metadata["clock"]
        result["metadata"] = np.array(json.dumps(meta))
    if on_estimate is not None:
        on_estimate(result, log)
    if dest.suffix == ".mcap":
        from contact_residuals.io.bag_export import export_estimate

        export_estimate(result, dest, robot.root_link)
    else:
        from contact_residuals.io.estimate import write_estimate

        write_estimate(dest, result)
    return EstimatedFile(dest, len(log), False)


def _estimate_bag_stream(
    robot: RobotModel,
    source: PathLike,
    out: Path,
    options: EstimateOptions,
    mapping_path: PathLike,
    progress: bool,
    on_estimate: OnEstimate | None,
) -> int:
    """A bag chunk by chunk (memory of one chunk), progress in messages."""
    from tqdm import tqdm

    from contact_residuals.io.bag_export import estimate_writer
    from contact_residuals.io.bag_mapping import read_mapping
    from contact_residuals.io.bags import bag_message_count, iter_bag
    from contact_residuals.pipeline.estimation import estimate_chunks

    mapping = read_mapping(mapping_path)
    bar = tqdm(total=bag_message_count(source, mapping), unit="msg", desc="bag",
               file=sys.stderr, disable=not progress, leave=False)  # fmt: skip
    T = 0
    with bar:
        chunks = iter_bag(source, robot, mapping, progress=bar.update)
        first = next(chunks)
        meta: Any = first[1].extra.get("metadata")
        if options.smooth_lag is not None:  # the estimate says it is two-sided
            info = json.loads(str(meta)) if meta is not None else {}
            info = info if isinstance(info, dict) else {}
            info.update(smoothed=True, two_sided=True, smoother="rts-fixed-lag",
                        smooth_lag_s=options.smooth_lag, observer="kalman")  # fmt: skip
            meta = json.dumps(info)

        def all_chunks() -> Iterator[tuple[int, RobotLog]]:
            yield first
            yield from chunks

        with estimate_writer(out, robot.joint_names, robot.root_link, meta) as w:
            for est in estimate_chunks(robot, all_chunks(), options):
                if on_estimate is not None:
                    on_estimate(est, None)
                w.write(est)
                T += est["time"].shape[0]
    return T
