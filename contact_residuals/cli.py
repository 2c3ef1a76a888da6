"""The ``contact-residuals`` command line (DESIGN.md "Command line").

Subcommands: ``demo``, ``simulate``, ``estimate``, ``batch``, ``base-state``, ``calibrate``,
``import``, ``export``, ``view``, ``inspect``, ``benchmark``, ``benchmark-localization``,
``benchmark-noise``,
``list-robots``. Every error a user can cause ends with ``error: <one line>`` on stderr and exit
status 2, never a traceback and never a partly written output file (outputs are written
atomically, after validation). Unexpected failures print one ``internal error:`` line (exit
status 1); ``--debug`` shows the traceback.
"""

from __future__ import annotations

import argparse
import math
import sys
import traceback
import warnings
from collections.abc import Sequence
from typing import Any, NoReturn

from contact_residuals.commands import (
    cmd_base_state,
    cmd_batch,
    cmd_benchmark,
    cmd_benchmark_localization,
    cmd_benchmark_noise,
    cmd_calibrate,
    cmd_demo,
    cmd_estimate,
    cmd_export,
    cmd_import,
    cmd_inspect,
    cmd_list_robots,
    cmd_simulate,
    cmd_view,
)
from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.clock import CLOCK_MODES

__all__ = ["main", "build_parser"]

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
def one_line(text: object) -> str:
    return " ".join(str(text).split())


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def _finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def _nonnegative_float(text: str) -> float:
    value = _finite_float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}")
    return value


def _nonnegative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return value


def _positive_int(text: str) -> int:
    value = _nonnegative_int(text)
    if value == 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


_CLOCK_HELP = (
    "sample times of an npz or CSV log's rows: the clock model of its stamps (auto: a "
    "regular clock when they scatter around a fixed rate or arrive late in bursts), the "
    "model always (regular), or the stamps as they are (stamps); a bag: its mapping's"
)


def _add_estimate_options(p: argparse.ArgumentParser) -> None:
    """The estimate options (``estimate``, ``batch``): one argument per field of
    :class:`~contact_residuals.pipeline.options.EstimateOptions`, its ``dest`` the field's
    name and its default None (= the field's default; see ``commands.estimate_options``),
    over the options of ``--options FILE.json`` (``EstimateOptions.to_json``)."""
    p.add_argument(
        "--options",
        dest="options_file",
        metavar="OPTIONS.json",
        default=None,
        help="estimate options as JSON (the metadata's 'options'); the flags below override",
    )
    p.add_argument(
        "--gain-int",
        dest="gain_internal",
        metavar="K",
        default=None,
        help="internal residual gain, 1/s: one value or one per joint (comma-separated)",
    )
    p.add_argument(
        "--gain-ext",
        dest="gain_external",
        metavar="K",
        default=None,
        help="external residual gain, 1/s: one value or 6 (comma-separated)",
    )
    p.add_argument(
        "--no-classical",
        dest="classical",
        action="store_false",
        default=None,
        help="skip the (slower) classical residual",
    )
    p.add_argument("--localize", action="store_true", default=None, help="localize single contacts")
    p.add_argument(
        "--observer",
        choices=("first-order", "kalman", "kalman-steady"),
        default=None,
        help="residual observer: kalman = three-state Kalman filter with GLR jump estimation,"
        " kalman-steady = the steady two-state one (default: kalman with --noise,"
        " else first-order)",
    )
    p.add_argument(
        "--noise",
        metavar="standard|FILE.toml",
        default=None,
        help="sensor noise model; selects the Kalman observer with gains from it",
    )
    p.add_argument(
        "--calibration",
        choices=("noise", "window"),
        default=None,
        help="detection thresholds from the propagated noise (default) or the first second",
    )
    p.add_argument(
        "--base-state",
        choices=("auto", "given", "imu"),
        default=None,
        help="base state: the log's (given), estimated from the IMU, encoders and feet (imu), "
        "or estimated when the log has none (auto, default)",
    )
    p.add_argument(
        "--smooth",
        action="store_true",
        default=None,
        help="offline two-sided estimate: the Kalman observer's states smoothed over the whole"
        " log (RTS; the causal residuals kept as r_*_causal)",
    )
    p.add_argument(
        "--payload-frame",
        default=None,
        metavar="FRAME",
        help="fit the constant payload held at this URDF frame (e.g. tool0): mass, centre of"
        " mass, wrench, printed and in the metadata (fixed-base robot)",
    )
    p.add_argument(
        "--smooth-lag",
        type=_positive_float,
        default=None,
        metavar="S",
        help="smooth with a fixed lag of S seconds instead (a bag then streams, memory bounded)",
    )
    p.add_argument(
        "--clock", choices=CLOCK_MODES, default=None, help=_CLOCK_HELP
    )  # fmt: skip


def _add_scheduler_options(p: argparse.ArgumentParser, default: str) -> None:
    """Where the tasks of a job run (``batch``, ``benchmark-*``): see ``jobs.cluster``."""
    p.add_argument(
        "--scheduler",
        default=default,
        metavar="serial|local|ADDRESS",
        help="run the tasks here one by one (serial), on a local Dask cluster (local) or on "
        f"the Dask scheduler at ADDRESS, e.g. tcp://127.0.0.1:8786 (default: {default})",
    )
    p.add_argument(
        "--workers",
        type=_positive_int,
        default=None,
        metavar="N",
        help="worker processes of the local cluster (default: one per core)",
    )


# ---------------------------------------------------------------------------- parser
_ALLOW_HELP = (
    "keep inertias that violate the triangle inequality or have no mass beyond the negligible "
    "ones (those are projected onto the nearest consistent inertia by default), with a warning"
)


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
        description="Residual-based contact estimation for floating- and fixed-base robots.",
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
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser(
        "simulate", parents=[common], help="simulate a scenario and write a robot log"
    )
    p.add_argument("scenario", metavar="SCENARIO.toml", help="scenario file or bundled name")
    p.add_argument("--out", required=True, metavar="LOG.npz", help="output log")
    p.add_argument(
        "--duration", type=_positive_float, default=None, help="override the duration, s"
    )
    p.add_argument("--seed", type=_nonnegative_int, default=None, help="override the seed")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("estimate", parents=[common], help="estimate contacts from a robot log")
    p.add_argument("log", metavar="LOG.npz|BAG|CSV", help="robot log, ROS bag or CSV file")
    p.add_argument(
        "--map",
        metavar="MAP.toml",
        default=None,
        help="topic mapping of a bag, or column mapping of a header-less CSV",
    )
    p.add_argument(
        "--robot",
        required=True,
        metavar="NAME|URDF|CAL_DIR",
        help="bundled robot name, URDF path or calibrated robot directory",
    )
    p.add_argument("--out", required=True, metavar="EST.npz|EST.mcap", help="output estimate")
    _add_estimate_options(p)
    p.add_argument("--allow-inconsistent-inertia", action="store_true", help=_ALLOW_HELP)
    p.add_argument("--fixed-base", action="store_true", help=_FIXED_HELP)
    p.set_defaults(func=cmd_estimate)

    p = sub.add_parser(
        "batch",
        parents=[common],
        help="estimate many logs on a Dask cluster (one task per log) and write a summary table",
    )
    p.add_argument(
        "logs", nargs="+", metavar="LOG|BAG|CSV|DIR", help="robot logs, bags, CSV files, folders"
    )
    p.add_argument("--map", metavar="MAP.toml", default=None, help="topic mapping of the bags")
    p.add_argument(
        "--robot",
        required=True,
        metavar="NAME|URDF|CAL_DIR",
        help="bundled robot name, URDF path or calibrated robot directory",
    )
    p.add_argument(
        "--out", required=True, metavar="OUT_DIR", help="output folder: <name>.est.npz, summary"
    )
    p.add_argument(
        "--format", choices=("npz", "mcap"), default="npz", help="estimate files (default npz)"
    )
    _add_estimate_options(p)
    p.add_argument("--allow-inconsistent-inertia", action="store_true", help=_ALLOW_HELP)
    p.add_argument("--fixed-base", action="store_true", help=_FIXED_HELP)
    _add_scheduler_options(p, default="local")
    p.add_argument("--force", action="store_true", help="redo the logs already estimated")
    p.set_defaults(func=cmd_batch)

    p = sub.add_parser(
        "base-state",
        parents=[common],
        help="estimate the base state alone (IMU, encoders, feet; no torques needed)",
    )
    p.add_argument("log", metavar="LOG.npz|BAG|CSV", help="robot log, ROS bag or CSV file")
    p.add_argument("--map", metavar="MAP.toml", default=None, help="topic mapping of a bag")
    p.add_argument("--robot", required=True, metavar="NAME|URDF|CAL_DIR", help="the robot")
    p.add_argument("--out", required=True, metavar="BASE.npz", help="output base state")
    p.add_argument("--clock", choices=CLOCK_MODES, default="auto", help=_CLOCK_HELP)
    p.add_argument(
        "--initial-yaw", type=_finite_float, default=None, metavar="RAD",
        help="yaw of the base at the first sample (unobservable; default 0)",
    )  # fmt: skip
    p.add_argument(
        "--initial-position", type=_finite_float, nargs=3, default=None,
        metavar=("X", "Y", "Z"),
        help="base position at the first sample, world (default: the stance feet centred on "
        "the origin, the lowest sole at z = 0)",
    )  # fmt: skip
    p.add_argument(
        "--velocity-bandwidth", type=_nonnegative_float, default=None, metavar="HZ",
        help="the output tracker on ω0, v0 (0: none; default the estimator's)",
    )  # fmt: skip
    p.add_argument("--allow-inconsistent-inertia", action="store_true", help=_ALLOW_HELP)
    p.set_defaults(func=cmd_base_state)

    p = sub.add_parser("inspect", parents=[common], help="report and validate a robot model")
    p.add_argument("--robot", required=True, metavar="NAME|URDF|CAL_DIR", help="robot to inspect")
    p.add_argument("--allow-inconsistent-inertia", action="store_true", help=_ALLOW_HELP)
    p.add_argument("--fixed-base", action="store_true", help=_FIXED_HELP)
    p.set_defaults(func=cmd_inspect)

    p = sub.add_parser(
        "import", parents=[common], help="convert a ROS bag or a header-less CSV into a robot log"
    )
    p.add_argument(
        "bag", metavar="BAG|CSV", help=".mcap/.db3 file, rosbag2 directory or header-less CSV"
    )
    p.add_argument("--robot", required=True, metavar="NAME|URDF", help="robot name or URDF")
    p.add_argument(
        "--map", required=True, metavar="MAP.toml", help="topic mapping, or CSV column mapping"
    )
    p.add_argument("--out", required=True, metavar="LOG.npz|LOG.csv", help="output log")
    p.set_defaults(func=cmd_import)

    p = sub.add_parser("export", parents=[common], help="write an estimate as an MCAP bag")
    p.add_argument("estimate", metavar="EST.npz", help="estimate file")
    p.add_argument("--robot", required=True, metavar="NAME|URDF", help="robot name or URDF")
    p.add_argument("--out", required=True, metavar="EST.mcap", help="output bag")
    p.add_argument("--world-frame", default="world", help="frame of the contact topics")
    p.add_argument("--fixed-base", action="store_true", help=_FIXED_HELP)
    p.set_defaults(func=cmd_export)

    p = sub.add_parser(
        "view", parents=[common], help="write an offline interactive 3-D view (HTML) of an estimate"
    )
    p.add_argument("log", metavar="LOG.npz", help="robot log")
    p.add_argument("--estimate", required=True, metavar="EST.npz", help="its estimate")
    p.add_argument(
        "--robot", required=True, metavar="NAME|URDF", help="bundled robot name or URDF path"
    )
    p.add_argument("--out", required=True, metavar="VIEW.html", help="output page")
    p.add_argument("--fixed-base", action="store_true", help=_FIXED_HELP)
    p.add_argument(
        "--rate", type=_positive_float, default=50.0, help="frames per second of log time (50)"
    )
    p.add_argument(
        "--max-faces",
        type=_nonnegative_int,
        default=12000,
        help="triangle budget of the robot's meshes, 0 for no decimation (12000)",
    )
    p.add_argument(
        "--residuals",
        choices=("estimate", "causal"),
        default="estimate",
        help="residuals shown: the estimate's (smoothed with estimate --smooth) or its causal"
        " ones (what a controller sees)",
    )
    p.set_defaults(func=cmd_view)

    p = sub.add_parser(
        "calibrate",
        parents=[common],
        help="identify inertial parameters, friction and F/T offsets from contact-free logs",
    )
    p.add_argument(
        "logs", nargs="+", metavar="LOG.npz|BAG|CSV", help="contact-free robot logs (any format)"
    )
    p.add_argument(
        "--map",
        metavar="MAP.toml",
        default=None,
        help="topic mapping of the bags, or column mapping of header-less CSV files",
    )
    p.add_argument("--robot", required=True, metavar="NAME|URDF", help="nominal robot (the prior)")
    p.add_argument(
        "--fixed-base",
        action="store_true",
        help="the URDF's root link is fixed to the world (an arm on its mount)",
    )

    p.add_argument("--out", required=True, metavar="CAL_DIR", help="calibrated robot directory")
    p.add_argument(
        "--window", type=_positive_float, default=0.1, help="integration window, s (0.1)"
    )
    p.add_argument(
        "--velocity-scale",
        type=_positive_float,
        default=0.01,
        help="Coulomb friction smoothing tanh(dq / s), rad/s (0.01)",
    )
    p.add_argument("--clock", choices=CLOCK_MODES, default="auto", help=_CLOCK_HELP)
    p.add_argument(
        "--drive-gains",
        choices=("auto", "mapping"),
        default="auto",
        help="current -> torque gains: identified from the controller's target current and "
        "torque where the logs hold them and they are determined (auto), or the mapping's",
    )
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("benchmark", parents=[common], help="time the algorithms")
    p.add_argument("--robot", default="talos", help="bundled robot name (default: talos)")
    p.set_defaults(func=cmd_benchmark)

    p = sub.add_parser(
        "benchmark-localization",
        parents=[common],
        help="Monte-Carlo benchmark of contact detection and localization (MuJoCo)",
    )
    p.add_argument("--robot", default="talos", help="bundled robot name (default: talos)")
    p.add_argument("--contacts", type=_nonnegative_int, default=1000, help="single contacts")
    p.add_argument("--pairs", type=_nonnegative_int, default=200, help="pairs of contacts")
    p.add_argument("--seed", type=_nonnegative_int, default=0, help="random seed")
    p.add_argument(
        "--base-state",
        choices=("given", "imu"),
        default="given",
        help="base state of the residuals: the simulator's (default) or estimated from the "
        "simulated IMU, encoders and feet (standard-noise figures only)",
    )
    p.add_argument(
        "--force-range", type=float, nargs=2, default=None, metavar=("LOW", "HIGH"),
        help="push magnitudes, N (default: 8-20 on g1 and icub, 5-20 %% of the weight on robots "
        "without foot F/T, else 10-50)",
    )  # fmt: skip
    p.add_argument(
        "--chunk", type=_positive_int, default=10, help="pushes per simulation run (default 10)"
    )
    p.add_argument(
        "--max-falls", type=_nonnegative_int, default=None,
        help="fallen runs tolerated before giving up (default: 10 + 5 %% of the pushes)",
    )  # fmt: skip
    p.add_argument("--json", default="", metavar="FILE", help="also write the results here")
    _add_scheduler_options(p, default="serial")
    p.set_defaults(func=cmd_benchmark_localization)

    p = sub.add_parser(
        "benchmark-noise",
        parents=[common],
        help="plain first-order observer at its best gain vs the best option, standard noise",
    )
    p.add_argument("--seeds", type=_positive_int, default=3, help="seeds per robot")
    p.add_argument(
        "--seed-offset", type=_nonnegative_int, default=0, help="first seed (held-out: 3)"
    )
    p.add_argument("--quick", action="store_true", help="a short run (tests)")
    p.add_argument("--cache", default="", metavar="DIR", help="cache the simulated logs here")
    p.add_argument("--json", default="", metavar="FILE", help="also write the results here")
    _add_scheduler_options(p, default="serial")
    p.set_defaults(func=cmd_benchmark_noise)

    p = sub.add_parser("list-robots", parents=[common], help="list the bundled robots")
    p.set_defaults(func=cmd_list_robots)
    return parser


# ---------------------------------------------------------------------------- main
_FIXED_HELP = (
    "the URDF's root link is mounted (fixed to the world): a fixed-base arm; automatic for a "
    'URDF fixed to world, the bundled arms and [robot] base = "fixed"'
)


def _error(message: str) -> None:
    print(f"error: {one_line(message)}", file=sys.stderr)


def _show_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: Any = None,
    line: str | None = None,
) -> None:
    print(f"warning: {one_line(message)}", file=sys.stderr)


def _os_error_text(exc: OSError) -> str:
    if exc.strerror and exc.filename:
        return f"{exc.strerror}: {exc.filename}"
    return one_line(exc) or type(exc).__name__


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
        msg = one_line(exc)
        print(
            f"internal error: {type(exc).__name__}{': ' + msg if msg else ''} "
            f"(rerun with --debug for the traceback)",
            file=sys.stderr,
        )
        return EXIT_INTERNAL_ERROR
    finally:
        warnings.showwarning = saved_showwarning
