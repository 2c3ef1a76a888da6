"""What each ``contact-residuals`` subcommand does (the parser and the error handling are
:mod:`contact_residuals.cli`). Every command imports the layers it needs when it runs, so
``--help`` and a bad argument stay fast; a command returns its exit status.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import json
import math
import os
import sys
from collections.abc import Callable, Mapping
from dataclasses import fields, is_dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.errors import ContactResidualsError

__all__ = ["parse_gains"]


def parse_gains(text: str, option: str) -> float | NDArray[np.float64]:
    """Parse a gain option: one positive number, or a comma-separated list of them.

    Args:
        text: e.g. ``"50"`` or ``"50,50,20"``.
        option: the option name, for messages (``"--gain-int"``).

    Returns:
        A float, or a float array for a list.

    Raises:
        ContactResidualsError: empty, non-numeric, non-finite or non-positive values.
    """
    parts = [p.strip() for p in text.split(",")]
    values: list[float] = []
    for i, p in enumerate(parts):
        where = f" (value {i + 1})" if len(parts) > 1 else ""
        try:
            v = float(p)
        except ValueError:
            raise ContactResidualsError(
                f"{option} expects a positive number or a comma-separated list of them, "
                f"got {p!r}{where}"
            ) from None
        if not math.isfinite(v) or v <= 0:
            raise ContactResidualsError(f"{option} gains must be positive, got {p}{where}")
        values.append(v)
    return values[0] if len(values) == 1 else np.array(values)


def _check_gain_count(
    gain: float | NDArray[np.float64], option: str, count: int, what: str
) -> None:
    if isinstance(gain, np.ndarray) and gain.shape[0] != count:
        raise ContactResidualsError(
            f"{option} has {gain.shape[0]} values, expected 1 or {count} ({what})"
        )


def _progress(args: argparse.Namespace) -> bool:
    """Progress bars: forced by --progress/--no-progress, else only when stderr is a TTY."""
    forced = getattr(args, "progress", None)
    if forced is not None:
        return bool(forced)
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


def _require(module: str, attr: str, what: str) -> Callable[..., Any]:
    """Lazily import ``module.attr``; a clear one-line error when it does not exist (yet)."""
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        missing = exc.name or ""
        if missing and (module == missing or module.startswith(missing + ".")):
            raise ContactResidualsError(
                f"{what} is not available in this installation (module {module} is missing)"
            ) from None
        raise ContactResidualsError(
            f"{what} needs the Python package {missing or '?'!r}, which is not installed"
        ) from None
    fn = getattr(mod, attr, None)
    if not callable(fn):
        raise ContactResidualsError(
            f"{what} is not available in this installation ({module}.{attr} is missing)"
        )
    return fn  # type: ignore[no-any-return]


def _accepts(fn: Callable[..., Any], name: str) -> bool:
    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False
    return name in params or any(p.kind is p.VAR_KEYWORD for p in params.values())


def _override(scenario: Any, name: str, value: Any) -> Any:
    """A copy of ``scenario`` with setting ``name`` replaced (dataclass, mapping or object)."""
    if is_dataclass(scenario) and not isinstance(scenario, type):
        if name in {f.name for f in fields(scenario)}:
            return replace(scenario, **{name: value})
    elif isinstance(scenario, Mapping):
        return {**scenario, name: value}
    elif hasattr(scenario, name):
        setattr(scenario, name, value)
        return scenario
    raise ContactResidualsError(f"the scenario has no {name!r} setting to override")


def _as_mapping(result: Any, what: str) -> Mapping[str, Any]:
    if isinstance(result, Mapping):
        return result
    to_dict = getattr(result, "to_dict", None)
    if callable(to_dict):
        out = to_dict()
        if isinstance(out, Mapping):
            return out
    raise TypeError(f"{what} returned {type(result).__name__}, expected a dict of arrays")


# ---------------------------------------------------------------------------- commands
def cmd_list_robots(args: argparse.Namespace) -> int:
    from contact_residuals.dynamics.robot_files import list_robots, robot_info

    for name in list_robots():
        print(f"{name:8s} {robot_info(name).description}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ContactResidualsError(f"--out {out} exists and is not a directory")
    from contact_residuals.dynamics.robot_files import robot_info

    if not args.robot.endswith(".urdf") and os.sep not in args.robot:
        robot_info(args.robot)  # unknown name → clear error before any work
    run_demo = _require("contact_residuals.experiments.report", "run_demo", "the demo")
    result = run_demo(
        robot=args.robot, out_dir=out, duration=args.duration, progress=_progress(args)
    )
    print(f"demo written to {result if isinstance(result, (str, Path)) else out}")
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    from contact_residuals.io.files import check_output_path
    from contact_residuals.io.log import write_log

    scen = str(args.scenario)
    looks_like_path = scen.endswith(".toml") or os.sep in scen
    if looks_like_path:
        p = Path(scen)
        if not p.exists():
            raise ContactResidualsError(f"scenario file not found: {p}")
        if p.is_dir():
            raise ContactResidualsError(f"scenario path {p} is a directory, not a TOML file")
    out = check_output_path(args.out, [scen] if looks_like_path else [])
    load_scenario = _require("contact_residuals.sim", "load_scenario", "simulation")
    simulate = _require("contact_residuals.sim", "simulate", "simulation")
    scenario = load_scenario(scen)
    kwargs: dict[str, Any] = {}
    for name in ("duration", "seed"):
        value = getattr(args, name)
        if value is None:
            continue
        if _accepts(simulate, name):
            kwargs[name] = value
        else:
            scenario = _override(scenario, name, value)
    log = _as_mapping(simulate(scenario, progress=_progress(args), **kwargs), "simulate")
    write_log(out, log)
    T = np.asarray(log["time"]).shape[0]
    print(f"wrote {out} ({T} samples)")
    return 0


def _read_source(args: argparse.Namespace, robot: Any) -> Any:
    """The log of ``args.log``: an npz log, a CSV file or (with --map) a bag, in memory."""
    from contact_residuals.io.bag_mapping import is_bag, read_mapping
    from contact_residuals.io.bags import read_bag
    from contact_residuals.io.csv_log import is_csv, read_csv

    if is_bag(args.log):
        if not getattr(args, "map", None):
            raise ContactResidualsError(f"{args.log} is a bag: give its topics with --map MAP.toml")
        return read_bag(args.log, robot, read_mapping(args.map))
    if is_csv(args.log):
        return read_csv(args.log, robot)
    from contact_residuals.io.log import read_log

    return read_log(args.log, robot)


def _estimate_bag_stream(args: argparse.Namespace, robot: Any, out: Path, **kwargs: Any) -> int:
    """``estimate BAG``: chunk by chunk (memory of one chunk), progress in messages."""
    from tqdm import tqdm

    from contact_residuals.io.bag_export import estimate_writer
    from contact_residuals.io.bag_mapping import read_mapping
    from contact_residuals.io.bags import bag_message_count, iter_bag
    from contact_residuals.pipeline.estimation import estimate_chunks

    mapping = read_mapping(args.map)
    bar = tqdm(total=bag_message_count(args.log, mapping), unit="msg", desc="bag",
               file=sys.stderr, disable=not _progress(args), leave=False)  # fmt: skip
    T = 0
    with bar:
        chunks = iter_bag(args.log, robot, mapping, progress=bar.update)
        first = next(chunks)
        meta: Any = first[1].extra.get("metadata")
        if kwargs.get("smooth_lag") is not None:  # the estimate says it is two-sided
            import json

            info = json.loads(str(meta)) if meta is not None else {}
            info = info if isinstance(info, dict) else {}
            info.update(smoothed=True, two_sided=True, smoother="rts-fixed-lag",
                        smooth_lag_s=kwargs["smooth_lag"], observer="kalman")  # fmt: skip
            meta = json.dumps(info)

        def all_chunks() -> Any:
            yield first
            yield from chunks

        with estimate_writer(out, robot.joint_names, robot.root_link, meta) as w:
            for est in estimate_chunks(robot, all_chunks(), classical=not args.no_classical,
                                       **kwargs):  # fmt: skip
                w.write(est)
                T += est["time"].shape[0]
    print(f"wrote {out} ({T} samples, {robot.n} joints)")
    return 0


def _smoothing_options(args: argparse.Namespace) -> dict[str, Any]:
    """``estimate_log`` / ``estimate_chunks`` keywords of --smooth and --smooth-lag."""
    out: dict[str, Any] = {}
    if getattr(args, "smooth", False):
        out["smooth"] = True
    if getattr(args, "smooth_lag", None) is not None:
        out["smooth_lag"] = float(args.smooth_lag)
    if out and args.observer not in (None, "kalman"):
        raise ContactResidualsError(
            f"--smooth and --smooth-lag need the kalman observer, not {args.observer}"
        )
    return out


def cmd_estimate(args: argparse.Namespace) -> int:
    import json

    from contact_residuals.dynamics.model import load_robot
    from contact_residuals.io.bag_mapping import is_bag
    from contact_residuals.io.estimate import write_estimate
    from contact_residuals.io.files import check_output_path

    out = check_output_path(args.out, [args.log])
    gain_int = parse_gains(args.gain_int, "--gain-int") if args.gain_int is not None else None
    gain_ext = parse_gains(args.gain_ext, "--gain-ext") if args.gain_ext is not None else None
    robot = load_robot(args.robot, allow_inconsistent=args.allow_inconsistent_inertia)
    kwargs: dict[str, Any] = {}
    if gain_int is not None:
        _check_gain_count(gain_int, "--gain-int", robot.n, f"one per joint of {robot.name}")
        kwargs["gain_internal"] = gain_int
    if gain_ext is not None:
        _check_gain_count(gain_ext, "--gain-ext", 6, "one per wrench channel")
        kwargs["gain_external"] = gain_ext
    if args.noise is not None:
        kwargs["noise"] = args.noise
    if args.observer is not None:
        kwargs["observer"] = args.observer
    if args.calibration != "noise":
        kwargs["calibration"] = args.calibration
    smooth = _smoothing_options(args)
    # a long bag streams (memory of one chunk) with the first-order residual, or with the
    # Kalman observer smoothed at a fixed lag (--smooth-lag); localization and the other
    # Kalman estimates (gains from the whole log's noise) read it in memory
    streamable = not (
        args.localize
        or ("noise" in kwargs and "smooth_lag" not in smooth)
        or (str(args.observer).startswith("kalman") and "smooth_lag" not in smooth)
        or args.base_state == "imu"
        or smooth.get("smooth", False)
    )
    if is_bag(args.log) and args.map and streamable:
        kwargs.pop("observer", None)  # kalman with --smooth-lag: estimate_chunks' own
        return _estimate_bag_stream(args, robot, out, **kwargs, **smooth)
    kwargs.update(smooth)
    log = _read_source(args, robot)
    if (str(args.observer).startswith("kalman") or smooth) and args.noise is None:
        # the Kalman gains need a noise model: the log's metadata, else estimated from the log
        from contact_residuals.observers.noise import resolve_noise

        kwargs["noise"] = resolve_noise(None, log, robot.joint_names, log.ft_frames)
    estimate_log = _require("contact_residuals.pipeline.estimation", "estimate_log", "estimation")
    result = dict(
        _as_mapping(
            estimate_log(
                robot,
                log,
                classical=not args.no_classical,
                localize=args.localize,
                progress=_progress(args),
                base_state=args.base_state,
                **kwargs,
            ),
            "estimate_log",
        )
    )
    if "time_origin_ns" in log.metadata:  # a bag's clock, for the exported stamps
        meta = json.loads(str(result["metadata"][()])) if "metadata" in result else {}
        meta["time_origin_ns"] = log.metadata["time_origin_ns"]
        result["metadata"] = np.array(json.dumps(meta))
    if out.suffix == ".mcap":
        from contact_residuals.io.bag_export import export_estimate

        export_estimate(result, out, robot.root_link)
    else:
        write_estimate(out, result)
    print(f"wrote {out} ({len(log)} samples, {robot.n} joints)")
    return 0


def cmd_inspect(args: argparse.Namespace) -> int:
    from contact_residuals.dynamics.inspection import model_report
    from contact_residuals.dynamics.model import load_robot

    print(model_report(load_robot(args.robot, allow_inconsistent=args.allow_inconsistent_inertia)))
    return 0


def cmd_import(args: argparse.Namespace) -> int:
    from contact_residuals.dynamics.model import load_robot
    from contact_residuals.io.bag_mapping import read_mapping
    from contact_residuals.io.bags import read_bag_segments
    from contact_residuals.io.csv_log import is_csv, write_csv
    from contact_residuals.io.files import check_output_path
    from contact_residuals.io.log import write_log

    out = check_output_path(args.out, [args.bag])
    robot = load_robot(args.robot)
    segments = read_bag_segments(args.bag, robot, read_mapping(args.map))
    for i, log in enumerate(segments):
        dest = out if len(segments) == 1 else out.with_name(f"{out.stem}-{i + 1}{out.suffix}")
        (write_csv if is_csv(dest) else write_log)(dest, log)
        print(f"wrote {dest} ({len(log)} samples, {robot.n} joints)")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from contact_residuals.dynamics.model import load_robot
    from contact_residuals.io.bag_export import export_estimate
    from contact_residuals.io.estimate import read_estimate
    from contact_residuals.io.files import check_output_path

    out = check_output_path(args.out, [args.estimate])
    robot = load_robot(args.robot)
    est = read_estimate(args.estimate, robot)
    export_estimate(est, out, robot.root_link, world_frame=args.world_frame)
    print(f"wrote {out} ({est['time'].shape[0]} samples)")
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    view_files = _require("contact_residuals.experiments.view", "view_files", "the 3-D view")
    summary = view_files(
        args.log,
        args.estimate,
        args.robot,
        args.out,
        rate=args.rate,
        max_faces=args.max_faces or None,
        residuals=getattr(args, "residuals", "estimate"),
    )
    print(summary.text())
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    from contact_residuals.dynamics.model import load_robot
    from contact_residuals.io.log import read_log
    from contact_residuals.pipeline.estimated_base import with_base_state
    from contact_residuals.pipeline.estimation import torque_hold_of

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ContactResidualsError(f"--out {out} exists and is not a directory")
    for lg in args.logs:
        if Path(lg).resolve() == out.resolve() or out.resolve() in Path(lg).resolve().parents:
            raise ContactResidualsError(f"--out {out} would overwrite the input {lg}")
    calibrate = _require("contact_residuals.calibration", "calibrate", "calibration")
    write = _require("contact_residuals.calibration", "write_calibration", "calibration")
    robot = load_robot(args.robot)
    # a log without base state (IMU only) gets the estimated one, as estimate does
    logs = [with_base_state(robot, read_log(lg, robot), "auto")[0] for lg in args.logs]
    holds = [torque_hold_of(lg) for lg in logs]
    res = calibrate(
        robot, logs, torque_hold=holds, window=args.window, velocity_scale=args.velocity_scale
    )
    write(res, out, [str(lg) for lg in args.logs])
    n = robot.n
    jb = float(np.sqrt(np.mean(res.floor_before[6:] ** 2))) if n else 0.0
    ja = float(np.sqrt(np.mean(res.floor_after[6:] ** 2))) if n else 0.0
    print(
        f"calibrated {robot.name} on {len(logs)} log(s), {res.samples} samples: "
        f"{res.rank} of {len(res.parameter_names)} parameter combinations identifiable"
    )
    print(
        f"residual floor (window mean, RMS over joints) {jb:.4g} -> {ja:.4g} N m; "
        f"base force {np.linalg.norm(res.floor_before[3:6]):.4g} -> "
        f"{np.linalg.norm(res.floor_after[3:6]):.4g} N"
    )
    for d in res.dropped:
        print(
            f"dropped log {d.log + 1} {d.start:.2f}-{d.stop:.2f} s (outlier, score {d.score:.1f}; "
            "an unexpected contact?)"
        )
    print(f"wrote {out}/robot.urdf and {out}/calibration.toml")
    return 0


def cmd_benchmark(args: argparse.Namespace) -> int:
    from contact_residuals.dynamics.robot_files import robot_info

    if not args.robot.endswith(".urdf") and os.sep not in args.robot:
        robot_info(args.robot)
    run = _require("contact_residuals.experiments.timing", "run", "the benchmark")
    run(args.robot)
    return 0


def cmd_benchmark_localization(args: argparse.Namespace) -> int:
    from contact_residuals.dynamics.robot_files import robot_info

    robot_info(args.robot)
    out = None
    if args.json:
        from contact_residuals.io.files import check_output_path

        out = check_output_path(args.json)
    run = _require(
        "contact_residuals.experiments.localization_benchmark",
        "run_localization_benchmark",
        "the localization benchmark",
    )
    from tqdm import tqdm

    bar = tqdm(
        total=args.contacts + args.pairs,
        unit="push",
        desc="localization benchmark",
        file=sys.stderr,
        disable=not _progress(args),
    )
    try:
        res = run(
            args.robot, args.contacts, args.pairs, args.seed, progress=bar.update,
            base_state=args.base_state,
        )  # fmt: skip
    finally:
        bar.close()
    text = json.dumps(res, indent=2, default=float)
    print(text)
    if out is not None:
        from contact_residuals.io.files import atomic_output

        with atomic_output(out) as tmp:
            tmp.write_text(text + "\n")
    return 0


def cmd_benchmark_noise(args: argparse.Namespace) -> int:
    out = None
    if args.json:
        from contact_residuals.io.files import check_output_path

        out = check_output_path(args.json)
    module = "contact_residuals.experiments.noise_benchmark"
    run = _require(module, "run_noise_benchmark", "the benchmark")
    table = _require(module, "format_table", "the benchmark")
    res = run(
        seeds=args.seeds, quick=args.quick, progress=_progress(args),
        seed_offset=args.seed_offset, cache=args.cache,
    )  # fmt: skip
    print(table(res))
    if out is not None:
        from contact_residuals.io.files import atomic_output

        with atomic_output(out) as tmp:
            tmp.write_text(json.dumps(res, indent=2, default=float) + "\n")
    return 0
