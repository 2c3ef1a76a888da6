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
        entry = robot_info(name)
        if entry.base == "fixed":
            print(f"{name:8s} {entry.description}")
            continue
        feet = ", ".join(f for f in entry.feet if f) or "none"
        ft = "foot F/T" if entry.foot_ft else "no foot F/T"
        print(f"{name:8s} {entry.description}; feet ({entry.foot_kind}): {feet}; {ft}")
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


def estimate_options(args: argparse.Namespace, robot: Any) -> Any:
    """The :class:`~contact_residuals.pipeline.options.EstimateOptions` of a command line:
    every argument whose ``dest`` is a field name and whose value is not None (the gains
    parsed and, with a ``robot``, counted against it), over ``--options FILE.json``."""
    from dataclasses import fields as dc_fields

    from contact_residuals.pipeline.options import EstimateOptions

    given: dict[str, Any] = {}
    for f in dc_fields(EstimateOptions):
        value = getattr(args, f.name, None)
        if value is not None:
            given[f.name] = value
    n, name_ = (robot.n, robot.name) if robot is not None else (0, "")
    for name, option, count, what in (
        ("gain_internal", "--gain-int", n, f"one per joint of {name_}"),
        ("gain_external", "--gain-ext", 6, "one per wrench channel"),
    ):
        if name in given:
            given[name] = parse_gains(given[name], option)
            if robot is not None:
                _check_gain_count(given[name], option, count, what)
    base = EstimateOptions()
    if getattr(args, "options_file", None):
        path = Path(args.options_file)
        if not path.is_file():
            raise ContactResidualsError(f"options file not found: {path}")
        try:
            base = EstimateOptions.from_json(path.read_text())
        except ContactResidualsError as exc:
            raise ContactResidualsError(f"{path}: {exc}") from None
        if robot is not None:
            for name, option, count, what in (
                ("gain_internal", "gain_internal", n, f"one per joint of {name_}"),
                ("gain_external", "gain_external", 6, "one per wrench channel"),
            ):
                g = getattr(base, name)
                if isinstance(g, tuple) and name not in given:
                    _check_gain_count(np.array(g), f"{path}: {option}", count, what)
    return base.replace(**given) if given else base


def cmd_estimate(args: argparse.Namespace) -> int:
    from contact_residuals.dynamics.model import load_robot
    from contact_residuals.io.files import check_output_path
    from contact_residuals.pipeline.estimate_file import estimate_file

    out = check_output_path(args.out, [args.log])
    robot = load_robot(
        args.robot,
        allow_inconsistent=args.allow_inconsistent_inertia,
        fixed_base=getattr(args, "fixed_base", False),
    )
    options = estimate_options(args, robot)
    # a clear one-line error where the estimator is missing from an installation
    _require("contact_residuals.pipeline.estimation", "estimate_log", "estimation")
    done = estimate_file(
        robot, args.log, out, options, mapping=getattr(args, "map", None),
        progress=_progress(args),
    )  # fmt: skip
    print(f"wrote {out} ({done.samples} samples, {robot.n} joints)")
    if options.payload_frame is not None:
        with np.load(out, allow_pickle=False) as est:
            pl = json.loads(str(est["metadata"][()]))["payload"]
        c, cs = pl["com"], pl["com_std"]
        print(
            f"payload at {pl['frame']}: mass {pl['mass']:.3f} ± {pl['mass_std']:.3f} kg, "
            f"com ({c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}) ± ({cs[0]:.3f}, {cs[1]:.3f}, "
            f"{cs[2]:.3f}) m in {pl['frame']}; force_world "
            f"({', '.join(f'{x:.2f}' for x in pl['force_world'])}) N, moment_world "
            f"({', '.join(f'{x:.2f}' for x in pl['moment_world'])}) N m"
        )
    return 0


def cmd_batch(args: argparse.Namespace) -> int:
    from contact_residuals.dynamics.model import load_robot
    from contact_residuals.jobs.batch import run_batch

    options = estimate_options(args, None)

    def check_robot() -> None:
        # the robot and the gain counts, once, before any worker starts (a re-run with
        # nothing to do loads no robot)
        robot = load_robot(
            args.robot,
            allow_inconsistent=args.allow_inconsistent_inertia,
            fixed_base=args.fixed_base,
        )
        estimate_options(args, robot)

    scheduler = None if args.scheduler == "serial" else args.scheduler
    res = run_batch(
        args.logs, args.robot, args.out, options, mapping=args.map, scheduler=scheduler,
        workers=args.workers, force=args.force, fmt=args.format,
        allow_inconsistent=args.allow_inconsistent_inertia, progress=_progress(args),
        before_run=check_robot, fixed_base=args.fixed_base,
    )  # fmt: skip
    n, failed, skipped = len(res.rows), res.failed, res.skipped
    print(
        f"{n} log(s): {n - len(failed) - len(skipped)} estimated, {len(skipped)} up to date, "
        f"{len(failed)} failed, in {res.seconds:.1f} s; summary {res.parquet}, {res.csv}"
    )
    if failed:
        first = failed[0]
        raise ContactResidualsError(
            f"{len(failed)} of {n} logs failed (first: {first['log']}: {first['error']}); "
            f"see {res.csv}"
        )
    return 0


def cmd_base_state(args: argparse.Namespace) -> int:
    """``base-state LOG``: the base state alone, from the IMU, encoders and feet (no torques
    needed), written as ``time``, the DESIGN.md ``base_*`` keys, ``ft_frames``, ``stance``
    (T, k: the feet whose kinematics were fused) and ``metadata``."""
    from contact_residuals.base_state.estimator import estimate_base_state
    from contact_residuals.dynamics.model import load_robot
    from contact_residuals.io.files import check_output_path, write_npz
    from contact_residuals.pipeline.estimate_file import read_source
    from contact_residuals.pipeline.estimated_base import base_state_feet

    out = check_output_path(args.out, [args.log])
    robot = load_robot(args.robot, allow_inconsistent=args.allow_inconsistent_inertia)
    log = read_source(
        args.log, robot, getattr(args, "map", None), torques=False,
        clock=getattr(args, "clock", "auto"),
    )  # fmt: skip
    if (
        log.imu_frame is None
        or log.imu_angular_velocity is None
        or log.imu_linear_acceleration is None
    ):
        raise ContactResidualsError(f"{args.log} has no IMU keys: cannot estimate the base state")
    frames, force, moment, options = base_state_feet(robot, log)
    if not frames:
        raise ContactResidualsError(
            f"{args.log} has no foot F/T sensors (ft_frames) and robot {robot.name!r} names no "
            "feet whose loads its joint torques would give"
        )
    quat = None
    if args.initial_yaw is not None:
        quat = np.array([0.0, 0.0, math.sin(args.initial_yaw / 2), math.cos(args.initial_yaw / 2)])
    if args.velocity_bandwidth is not None:
        options["velocity_bandwidth"] = args.velocity_bandwidth
    est = estimate_base_state(
        robot, log.time, log.q, log.dq, log.imu_frame, log.imu_angular_velocity,
        log.imu_linear_acceleration, frames, force, initial_quaternion=quat,
        initial_position=args.initial_position, ft_moment=moment, **options,
    )  # fmt: skip
    meta = {
        "robot": robot.name,
        "imu_frame": log.imu_frame,
        "initial_yaw": args.initial_yaw,
        "initial_position": args.initial_position,
        "base_state_tracker_hz": options.get("velocity_bandwidth", "default"),
        # the feet's loads: the F/T sensors', or their legs' joint torques (no foot F/T)
        "feet_loads": "ft" if log.k else "joint_torques",
        "clock": log.metadata.get("clock"),  # the rows' sample times (io.clock)
    }
    write_npz(
        out,
        {
            "time": log.time,
            **{k: v for k, v in est.items() if k != "stance"},
            "ft_frames": np.array(frames, dtype=str),
            "stance": est["stance"],
            "metadata": np.array(json.dumps(meta)),
        },
    )
    print(f"wrote {out} ({len(log)} samples, base state of {robot.name})")
    return 0


def cmd_inspect(args: argparse.Namespace) -> int:
    from contact_residuals.dynamics.inspection import model_report
    from contact_residuals.dynamics.model import load_robot

    robot = load_robot(
        args.robot, allow_inconsistent=args.allow_inconsistent_inertia, fixed_base=args.fixed_base
    )
    print(model_report(robot))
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
    if is_csv(args.bag):  # a header-less CSV through its column mapping
        from contact_residuals.io.csv_columns import read_column_mapping, read_columns_csv

        segments = [read_columns_csv(args.bag, read_column_mapping(args.map), robot)]
    else:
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
    robot = load_robot(args.robot, fixed_base=args.fixed_base)
    est = read_estimate(args.estimate, robot)
    export_estimate(est, out, robot.root_link, world_frame=args.world_frame)
    print(f"wrote {out} ({est['time'].shape[0]} samples)")
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    from contact_residuals.dynamics.model import load_robot

    view_files = _require("contact_residuals.experiments.view", "view_files", "the 3-D view")
    robot = load_robot(args.robot, fixed_base=True) if args.fixed_base else args.robot
    summary = view_files(
        args.log,
        args.estimate,
        robot,
        args.out,
        rate=args.rate,
        max_faces=args.max_faces or None,
        residuals=getattr(args, "residuals", "estimate"),
    )
    print(summary.text())
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    from contact_residuals.dynamics.model import load_robot
    from contact_residuals.pipeline.drive import fit_drive_gains, log_read_gains, rescaled_torques
    from contact_residuals.pipeline.estimate_file import read_source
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
    robot = load_robot(args.robot, fixed_base=getattr(args, "fixed_base", False))
    # every format estimate reads (npz, CSV, header-less CSV or bag with --map); a log
    # without base state (IMU only) gets the estimated one, as estimate does
    mapping = getattr(args, "map", None)
    clock = getattr(args, "clock", "auto")
    logs = [
        with_base_state(robot, read_source(lg, robot, mapping, clock=clock), "auto")[0]
        for lg in args.logs
    ]
    # drive gains from the controller's commanded current and torque, where the logs hold
    # them; the torques are then read with them (calibration.drive_gains)
    gain_fit = fit_drive_gains(logs) if getattr(args, "drive_gains", "auto") == "auto" else None
    if gain_fit is not None:
        logs = [rescaled_torques(lg, gain_fit.gains) for lg in logs]
    holds = [torque_hold_of(lg) for lg in logs]
    res = calibrate(
        robot, logs, torque_hold=holds, window=args.window, velocity_scale=args.velocity_scale
    )
    gains = [log_read_gains(lg) for lg in logs]
    g0 = gains[0]
    if g0 is not None and all(g is not None and np.array_equal(g, g0) for g in gains):
        res.extra["drive_gains"] = g0  # the gains the torques were read with
    if gain_fit is not None:
        res.extra["drive_gain_fit"] = gain_fit
    write(res, out, [str(lg) for lg in args.logs])
    n, nb0 = robot.n, 6 if robot.floating else 0
    jb = float(np.sqrt(np.mean(res.floor_before[nb0:] ** 2))) if n else 0.0
    ja = float(np.sqrt(np.mean(res.floor_after[nb0:] ** 2))) if n else 0.0
    print(
        f"calibrated {robot.name} on {len(logs)} log(s), {res.samples} samples: "
        f"{res.rank} of {len(res.parameter_names)} parameter combinations identifiable"
    )
    base = (
        f"; base force {np.linalg.norm(res.floor_before[3:6]):.4g} -> "
        f"{np.linalg.norm(res.floor_after[3:6]):.4g} N"
        if nb0
        else ""
    )
    print(f"residual floor (window mean, RMS over joints) {jb:.4g} -> {ja:.4g} N m{base}")
    if gain_fit is not None:
        what = ", ".join(
            f"{j} {g:.4g}" + ("" if d else " (kept)")
            for j, g, d in zip(robot.joint_names, gain_fit.gains, gain_fit.determined, strict=True)
        )
        print(f"drive gains (N m/A) from the controller's target current and torque: {what}")
    for i, j in enumerate(robot.joint_names):
        drive = ""
        if res.armature is not None and res.torque_bias is not None:
            drive = (
                f", rotor inertia {res.armature[i]:.4g} kg m2, bias {res.torque_bias[i]:.3g} N m"
            )
        print(
            f"  {j}: viscous {res.viscous[i]:.4g} N m s/rad, coulomb {res.coulomb[i]:.4g} N m"
            f"{drive}; floor {res.floor_before[nb0 + i]:.3g} -> {res.floor_after[nb0 + i]:.3g} N m"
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


def _scheduler(args: argparse.Namespace) -> dict[str, Any]:
    """``--scheduler serial|local|ADDRESS`` and ``--workers`` of a job command."""
    scheduler = None if args.scheduler == "serial" else args.scheduler
    if scheduler is None and args.workers is not None:
        raise ContactResidualsError("--workers needs --scheduler local")
    return {"scheduler": scheduler, "workers": args.workers}


def cmd_benchmark_localization(args: argparse.Namespace) -> int:
    from contact_residuals.dynamics.robot_files import robot_info

    robot_info(args.robot)
    out = None
    if args.json:
        from contact_residuals.io.files import check_output_path

        out = check_output_path(args.json)
    run = _require(
        "contact_residuals.jobs.localization_benchmark",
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
            base_state=args.base_state, chunk=args.chunk, max_falls=args.max_falls,
            force_range=args.force_range, **_scheduler(args),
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
    module = "contact_residuals.jobs.noise_benchmark"
    run = _require(module, "run_noise_benchmark", "the benchmark")
    table = _require(module, "format_table", "the benchmark")
    res = run(
        seeds=args.seeds, quick=args.quick, progress=_progress(args),
        seed_offset=args.seed_offset, cache=args.cache, **_scheduler(args),
    )  # fmt: skip
    print(table(res))
    if out is not None:
        from contact_residuals.io.files import atomic_output

        with atomic_output(out) as tmp:
            tmp.write_text(json.dumps(res, indent=2, default=float) + "\n")
    return 0
