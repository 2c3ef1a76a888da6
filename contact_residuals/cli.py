"""The ``contact-residuals`` command line (DESIGN.md "Command line").

Subcommands: ``demo``, ``simulate``, ``estimate``, ``benchmark``, ``list-robots``. Every error
a user can cause ends with ``error: <one line>`` on stderr and exit status 2, never a traceback
and never a partly written output file (outputs are written atomically, after validation).
Unexpected failures print one ``internal error:`` line (exit status 1); ``--debug`` shows the
traceback.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import json
import math
import os
import sys
import traceback
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import fields, is_dataclass, replace
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
from numpy.typing import NDArray

from .errors import ContactResidualsError

__all__ = ["main", "build_parser", "parse_gains"]

PROG = "contact-residuals"
EXIT_USER_ERROR = 2
EXIT_INTERNAL_ERROR = 1


class _UsageError(ContactResidualsError):
    """A command-line usage error (reported like any other user error)."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one-line exceptions instead of usage + exit."""

    def error(self, message: str) -> NoReturn:
        raise _UsageError(f"{self.prog}: {message} (see {self.prog} --help)")


# ---------------------------------------------------------------------------- helpers
def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def _nonnegative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return value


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
def _cmd_list_robots(args: argparse.Namespace) -> int:
    from .model import list_robots, robot_info

    for name in list_robots():
        print(f"{name:8s} {robot_info(name).description}")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ContactResidualsError(f"--out {out} exists and is not a directory")
    from .model import robot_info

    if not args.robot.endswith(".urdf") and os.sep not in args.robot:
        robot_info(args.robot)  # unknown name → clear error before any work
    run_demo = _require("contact_residuals.report", "run_demo", "the demo")
    result = run_demo(
        robot=args.robot, out_dir=out, duration=args.duration, progress=_progress(args)
    )
    print(f"demo written to {result if isinstance(result, (str, Path)) else out}")
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from .io import check_output_path, write_log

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


def _cmd_estimate(args: argparse.Namespace) -> int:
    from .io import check_output_path, read_log, write_estimate
    from .model import load_robot

    out = check_output_path(args.out, [args.log])
    gain_int = parse_gains(args.gain_int, "--gain-int") if args.gain_int is not None else None
    gain_ext = parse_gains(args.gain_ext, "--gain-ext") if args.gain_ext is not None else None
    robot = load_robot(args.robot)
    log = read_log(args.log, robot)
    kwargs: dict[str, Any] = {}
    if gain_int is not None:
        _check_gain_count(gain_int, "--gain-int", robot.n, f"one per joint of {robot.name}")
        kwargs["gain_internal"] = gain_int
    if gain_ext is not None:
        _check_gain_count(gain_ext, "--gain-ext", 6, "one per wrench channel")
        kwargs["gain_external"] = gain_ext
    estimate_log = _require("contact_residuals.estimation", "estimate_log", "estimation")
    result = estimate_log(
        robot,
        log,
        classical=not args.no_classical,
        localize=args.localize,
        progress=_progress(args),
        base_state=args.base_state,
        **kwargs,
    )
    write_estimate(out, _as_mapping(result, "estimate_log"))
    print(f"wrote {out} ({len(log)} samples, {robot.n} joints)")
    return 0


def _cmd_benchmark(args: argparse.Namespace) -> int:
    from .model import robot_info

    if not args.robot.endswith(".urdf") and os.sep not in args.robot:
        robot_info(args.robot)
    run = _require("contact_residuals.benchmarking", "run", "the benchmark")
    run(args.robot)
    return 0


def _cmd_benchmark_localization(args: argparse.Namespace) -> int:
    from .model import robot_info

    robot_info(args.robot)
    out = None
    if args.json:
        from .io import check_output_path

        out = check_output_path(args.json)
    run = _require(
        "contact_residuals.localization_benchmark",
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
        res = run(args.robot, args.contacts, args.pairs, args.seed, progress=bar.update)
    finally:
        bar.close()
    text = json.dumps(res, indent=2, default=float)
    print(text)
    if out is not None:
        from .io import atomic_output

        with atomic_output(out) as tmp:
            tmp.write_text(text + "\n")
    return 0


# ---------------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    """The argument parser (subcommands as in DESIGN.md "Command line")."""
    common = _Parser(add_help=False)
    common.add_argument(
        "--debug",
        action="store_true",
        default=argparse.SUPPRESS,
        help="show tracebacks of errors",
    )
    prog = common.add_mutually_exclusive_group()
    prog.add_argument(
        "--progress",
        dest="progress",
        action="store_true",
        default=argparse.SUPPRESS,
        help="always show progress bars (default: only when stderr is a terminal)",
    )
    prog.add_argument(
        "--no-progress",
        dest="progress",
        action="store_false",
        default=argparse.SUPPRESS,
        help="never show progress bars",
    )

    parser = _Parser(
        prog=PROG,
        description="Residual-based contact estimation for floating-base robots.",
        parents=[common],
    )
    # No set_defaults for --debug/--progress: the actions are shared with the subcommands
    # (parents=[common]) and a default would overwrite a value given before the subcommand.
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser(
        "demo", parents=[common], help="run the built-in scenario and write a report"
    )
    p.add_argument("--robot", default="talos", help="bundled robot name (default: talos)")
    p.add_argument("--out", default="out/demo", help="output folder (default: out/demo)")
    p.add_argument("--duration", type=_positive_float, default=None, help="simulated time, s")
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser(
        "simulate", parents=[common], help="simulate a scenario and write a robot log"
    )
    p.add_argument("scenario", metavar="SCENARIO.toml", help="scenario file or bundled name")
    p.add_argument("--out", required=True, metavar="LOG.npz", help="output log")
    p.add_argument(
        "--duration", type=_positive_float, default=None, help="override the duration, s"
    )
    p.add_argument("--seed", type=_nonnegative_int, default=None, help="override the seed")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("estimate", parents=[common], help="estimate contacts from a robot log")
    p.add_argument("log", metavar="LOG.npz", help="robot log")
    p.add_argument(
        "--robot", required=True, metavar="NAME|URDF", help="bundled robot name or URDF path"
    )
    p.add_argument("--out", required=True, metavar="EST.npz", help="output estimate")
    p.add_argument(
        "--gain-int",
        metavar="K",
        default=None,
        help="internal residual gain, 1/s: one value or one per joint (comma-separated)",
    )
    p.add_argument(
        "--gain-ext",
        metavar="K",
        default=None,
        help="external residual gain, 1/s: one value or 6 (comma-separated)",
    )
    p.add_argument(
        "--no-classical", action="store_true", help="skip the (slower) classical residual"
    )
    p.add_argument("--localize", action="store_true", help="localize single contacts")
    p.add_argument(
        "--base-state",
        choices=("auto", "given", "imu"),
        default="auto",
        help="base state: the log's (given), estimated from the IMU, encoders and feet (imu), "
        "or estimated when the log has none (auto, default)",
    )
    p.set_defaults(func=_cmd_estimate)

    p = sub.add_parser("benchmark", parents=[common], help="time the algorithms")
    p.add_argument("--robot", default="talos", help="bundled robot name (default: talos)")
    p.set_defaults(func=_cmd_benchmark)

    p = sub.add_parser(
        "benchmark-localization",
        parents=[common],
        help="Monte-Carlo benchmark of contact detection and localization (MuJoCo)",
    )
    p.add_argument("--robot", default="talos", help="bundled robot name (default: talos)")
    p.add_argument("--contacts", type=_nonnegative_int, default=1000, help="single contacts")
    p.add_argument("--pairs", type=_nonnegative_int, default=200, help="pairs of contacts")
    p.add_argument("--seed", type=_nonnegative_int, default=0, help="random seed")
    p.add_argument("--json", default="", metavar="FILE", help="also write the results here")
    p.set_defaults(func=_cmd_benchmark_localization)

    p = sub.add_parser("list-robots", parents=[common], help="list the bundled robots")
    p.set_defaults(func=_cmd_list_robots)
    return parser


# ---------------------------------------------------------------------------- main
def _error(message: str) -> None:
    print(f"error: {_one_line(message)}", file=sys.stderr)


def _show_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: Any = None,
    line: str | None = None,
) -> None:
    print(f"warning: {_one_line(message)}", file=sys.stderr)


def _os_error_text(exc: OSError) -> str:
    if exc.strerror and exc.filename:
        return f"{exc.strerror}: {exc.filename}"
    return _one_line(exc) or type(exc).__name__


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line.

    Args:
        argv: arguments without the program name (default: ``sys.argv[1:]``).

    Returns:
        The exit status: 0 on success, 2 for user errors (one ``error:`` line on stderr),
        1 for internal errors.
    """
    args_list = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args_list
    saved_showwarning = warnings.showwarning
    if not debug:
        warnings.showwarning = _show_warning
    try:
        try:
            args = build_parser().parse_args(args_list)
        except SystemExit as exc:  # --help
            return exc.code if isinstance(exc.code, int) else 0
        debug = bool(getattr(args, "debug", False))
        return int(args.func(args))
    except ContactResidualsError as exc:
        if debug:
            traceback.print_exc()
        _error(str(exc))
        return EXIT_USER_ERROR
    except OSError as exc:
        if debug:
            traceback.print_exc()
        _error(_os_error_text(exc))
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        _error("interrupted")
        return EXIT_USER_ERROR
    except Exception as exc:
        if debug:
            traceback.print_exc()
        msg = _one_line(exc)
        print(
            f"internal error: {type(exc).__name__}{': ' + msg if msg else ''} "
            f"(rerun with --debug for the traceback)",
            file=sys.stderr,
        )
        return EXIT_INTERNAL_ERROR
    finally:
        warnings.showwarning = saved_showwarning
