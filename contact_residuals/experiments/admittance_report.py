"""The admittance section of the demo report: both residuals' runs (in worker processes,
started early by ``report_prefetch``), Figs. 5-6 and the displacement figure.
"""

from __future__ import annotations

import os
import time as _time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.control.admittance import RESIDUALS
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.experiments.admittance import (
    ADMITTANCE_SETUPS,
    SNAPSHOT_TIMES,
    TimeMap,
    joint_chains,
    run_admittance_experiment,
    setup_for_robot,
)
from contact_residuals.experiments.admittance_snapshots import render_effort_snapshots

Array = NDArray[np.float64]

__all__ = ["make_figures", "run_both", "report_duration", "report_prefetch", "report_section"]


# ---------------------------------------------------------------------------- figures


def _snapshot_figure(
    images: list[NDArray[np.uint8]],
    times: Sequence[float],
    paper_times: Sequence[float],
    title: str,
    path: Path,
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h, w = images[0].shape[:2]
    fig, axes = plt.subplots(1, len(images), figsize=(1.9 * len(images), 1.9 * h / w + 0.55))
    for ax, img, t, tp in zip(np.atleast_1d(axes), images, times, paper_times, strict=True):
        ax.imshow(img)
        label = f"t = {t:.2f} s" if abs(t - tp) < 1e-9 else f"t = {t:.2f} s ({tp:g} s)"
        ax.set_title(label, fontsize=8)
        ax.axis("off")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.93), w_pad=0.2)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _displacement_figure(
    robot: RobotModel, runs: dict[str, dict[str, Any]], path: Path, press: tuple[float, float]
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    chains = joint_chains(robot)
    names = list(chains)
    order = [r for r in RESIDUALS if r in runs]
    fig, axes = plt.subplots(
        len(order), len(names), figsize=(3.3 * len(names), 2.6 * len(order)), sharex=True
    )
    axes = np.atleast_2d(axes)
    for c, chain in enumerate(names):
        idx = np.flatnonzero(chains[chain])
        lim = max(
            float(np.abs(runs[r]["log"]["q"][:, idx] - runs[r]["q_nominal"][idx]).max())
            for r in order
        )
        lim = max(1.1 * lim, 0.03)
        for row, r in enumerate(order):
            ax = axes[row, c]
            log = runs[r]["log"]
            d = log["q"][:, idx] - runs[r]["q_nominal"][idx]
            moved = np.abs(d).max(axis=0) > 0.02
            step = max(1, len(log["time"]) // 1500)  # plenty of points for a smooth line
            for k, j in enumerate(idx):
                lab = robot.joint_names[j] if moved[k] else None
                lw = 1.0 if moved[k] else 0.6
                ax.plot(log["time"][::step], d[::step, k], lw=lw, label=lab)
            ax.axvspan(*press, color="0.92", zorder=0)
            ax.axhline(0.02, color="0.5", lw=0.5, ls=":")
            ax.axhline(-0.02, color="0.5", lw=0.5, ls=":")
            ax.set_ylim(-lim, lim)
            ax.set_title(f"{r} residual: {chain} ({int(moved.sum())} > 0.02 rad)", fontsize=9)
            if c == 0:
                ax.set_ylabel("q − q_nominal (rad)")
            if row == len(order) - 1:
                ax.set_xlabel("time (s)")
            if moved.any():
                ax.legend(fontsize=5.5, loc="best", ncol=2)
            ax.tick_params(labelsize=7)
    fig.suptitle(
        f"{robot.name}: joint displacements under the admittance of eq. 14, same K_a "
        "(grey: press; dotted: ±0.02 rad)",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def make_figures(
    robot: RobotModel, runs: dict[str, dict[str, Any]], out_dir: Path
) -> list[tuple[str, str]]:
    """Write Figs. 5-6 and the displacement figure; return (filename, caption) pairs.

    Args:
        robot: the robot.
        runs: ``{"internal": ..., "classical": ...}`` results of
            :func:`run_admittance_experiment` (snapshots are rendered here when missing).
        out_dir: where to write the PNGs.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    tm: TimeMap = next(iter(runs.values()))["time_map"]
    press = (tm.to_sim(5.0), tm.to_sim(12.0))
    when = (
        "paper timing"
        if tm.cut == 0 and tm.scale == 1
        else f"the 15 s scenario less its first {tm.cut:g} s, squeezed ×{tm.scale:.3f}; "
        "paper times in parentheses"
    )
    spec = {
        "classical": (
            "fig5_classical_admittance.png",
            "Fig. 5: admittance (eq. 14) driven by the classical residual (eq. 7 on the "
            "virtual-joint model (8)). Links are coloured grey to red in proportion to their "
            "joint's |r_j| (red arrows: the two unknown forces). The press is felt on the chest "
            f"pitch only, so only the chest yields ({when}).",
        ),
        "internal": (
            "fig6_internal_admittance.png",
            "Fig. 6: the same admittance (same K_a) driven by the internal residual (eq. 11). "
            "The press is felt on the whole body, legs included, and the robot yields with a "
            f"whole-body motion ({when}).",
        ),
    }
    figures = []
    for r in ("classical", "internal"):
        if r not in runs:
            continue
        fname, cap = spec[r]
        run = runs[r]
        times = run.get("snapshot_times") or [tm.to_sim(t) for t in SNAPSHOT_TIMES]
        imgs = run.get("snapshots") or render_effort_snapshots(
            robot, run["log"], run["history"]["residual"], run["history"]["time"], times
        )
        rmax = float(np.abs(run["history"]["residual"]).max())
        title = f"{robot.name}, {r} residual: links coloured by |r_j| / {rmax:.2f} N·m"
        _snapshot_figure(imgs, times, SNAPSHOT_TIMES, title, out_dir / fname)
        figures.append((fname, cap))
    fname = "admittance_displacements.png"
    _displacement_figure(robot, runs, out_dir / fname, press)
    figures.append(
        (
            fname,
            "Joint displacements q − q_nominal per chain with the internal (top) and the "
            "classical (bottom) residual driving the same admittance (same K_a): only the "
            "internal residual moves the legs.",
        )
    )
    return figures


# ---------------------------------------------------------------------------- report
#: Length (s) of the report's runs: the paper's 15 s less its first :data:`REPORT_CUT` s of
#: standing, squeezed to this length (two 15 s Talos runs would take ~16 s of wall time each,
#: over the section's budget).
REPORT_DURATION = 6.0
#: Standing time removed before the press in the report's runs (s): the press starts at 1 s
#: of the paper's timeline after the cut.
REPORT_CUT = 4.0
#: The demo's own scenario length (s), to which ``ctx.duration`` is relative.
DEMO_DURATION = 10.0
#: Shortest run (s): the press then lasts ~1.3 s, still slow for the 10 Hz PD.
MIN_DURATION = 2.0

_FORK_ROBOT: RobotModel | None = None


def _worker(args: tuple[str, str, float | None, float]) -> dict[str, Any]:
    name, residual, duration, cut = args
    robot = _FORK_ROBOT if _FORK_ROBOT is not None and _FORK_ROBOT.name == name else name
    return run_admittance_experiment(robot, residual, duration, cut=cut, snapshots=True)


def run_both(
    robot: RobotModel,
    duration: float | None = None,
    progress: bool = False,
    *,
    cut: float = 0.0,
    parallel: bool = True,
) -> dict[str, dict[str, Any]]:
    """Run the internal and the classical closed loops, with their snapshots.

    The two runs are independent: with ``parallel`` and more than one core they run in two
    forked processes (no progress bar then).
    """
    global _FORK_ROBOT
    jobs = [(robot.name, r, duration, cut) for r in RESIDUALS]
    from contact_residuals.sim.render import gl_context_used

    # forking a process that already holds an EGL context can hang its children
    if parallel and (os.cpu_count() or 1) > 1 and not gl_context_used():
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        try:
            mpctx = mp.get_context("fork")
        except ValueError:
            mpctx = None
        if mpctx is not None:
            _FORK_ROBOT = robot
            try:
                with ProcessPoolExecutor(max_workers=2, mp_context=mpctx) as pool:
                    results = list(pool.map(_worker, jobs))
            finally:
                _FORK_ROBOT = None
            return dict(zip(RESIDUALS, results, strict=True))
    return {
        r: run_admittance_experiment(robot, r, duration, progress, cut=cut, snapshots=True)
        for r in RESIDUALS
    }


def report_duration(demo_duration: float | None) -> float:
    """The report's run length: :data:`REPORT_DURATION`, or, when the demo is shortened to
    ``demo_duration`` (CI), shortened in proportion (at least :data:`MIN_DURATION`)."""
    if demo_duration is None:
        return REPORT_DURATION
    scaled = REPORT_DURATION * float(demo_duration) / DEMO_DURATION
    return float(min(REPORT_DURATION, max(MIN_DURATION, scaled)))


def report_prefetch(robot: RobotModel, out_dir: Path, duration: float | None) -> Any:
    """Start both closed loops of the report in worker processes, before the demo's own
    simulation (the demo calls this first; :func:`report_section` collects the results).

    Returns the pending futures, or None when the runs cannot be started in parallel (one
    core, no fork, or this process has already rendered).
    """
    from contact_residuals.sim.render import gl_context_used

    if robot.name not in ADMITTANCE_SETUPS or (os.cpu_count() or 1) < 2 or gl_context_used():
        return None
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    try:
        mpctx = mp.get_context("fork")
    except ValueError:
        return None
    global _FORK_ROBOT
    _FORK_ROBOT = robot
    pool = ProcessPoolExecutor(max_workers=2, mp_context=mpctx)
    run_duration = report_duration(duration)
    futures = {
        r: pool.submit(_worker, (robot.name, r, run_duration, REPORT_CUT)) for r in RESIDUALS
    }
    pool.shutdown(wait=False)
    return futures


def report_section(ctx: Any) -> dict[str, Any]:
    """The admittance section of the demo report (Figs. 5-6, displacements, metrics).

    Both closed loops (internal and classical residual, same K_a) run in parallel on the
    robot's press scenario, shortened to :func:`report_duration`.

    Args:
        ctx: an object with ``robot`` (RobotModel), ``out_dir`` (Path), ``progress`` (bool) and
            ``duration`` (float | None: the demo's shortened length, for CI).

    Returns:
        ``{"figures": [(filename, caption)], "metrics": {...}}``.
    """
    t0 = _time.perf_counter()
    robot: RobotModel = ctx.robot
    if robot.name not in ADMITTANCE_SETUPS:
        return {
            "figures": [],
            "metrics": {"skipped": f"no admittance set-up for {robot.name!r}"},
        }
    duration = report_duration(getattr(ctx, "duration", None))
    pending = getattr(ctx, "cache", {}).get("prefetched", {}).get("control")
    if pending is not None:  # started by report_prefetch while the demo simulated
        runs = {r: f.result() for r, f in pending.items()}
    else:
        runs = run_both(robot, duration, bool(getattr(ctx, "progress", False)), cut=REPORT_CUT)
    t_runs = _time.perf_counter() - t0
    figures = make_figures(robot, runs, Path(ctx.out_dir))
    tm: TimeMap = runs["internal"]["time_map"]
    metrics: dict[str, Any] = {r: run["metrics"] for r, run in runs.items()}
    metrics["setup"] = {
        "scenario": setup_for_robot(robot.name).scenario,
        "gain_K_a": runs["internal"]["gain"],
        "run_duration_s": duration,
        "cut_s": tm.cut,
        "time_scale": tm.scale,
    }
    metrics["wall_time_s"] = {
        **{f"{r}_simulation": round(float(run["sim_wall_time"]), 2) for r, run in runs.items()},
        **{f"{r}_with_snapshots": round(float(run["wall_time"]), 2) for r, run in runs.items()},
        "runs": round(t_runs, 2),
        "total": round(_time.perf_counter() - t0, 2),
    }
    return {
        "title": "Whole-body reaction to a push: joint admittance (Figs. 5-6, §IV)",
        "figures": figures,
        "metrics": metrics,
    }
