"""The demo report (``contact-residuals demo``, ``make demo``): the paper's Figs. 3, 4, 7, 8.

:func:`run_demo` simulates the bundled ``shoulder-sine`` scenario (paper §II-C: a sinusoidal
force on the right shoulder of a standing humanoid), runs the three residuals on the log
(K_int = K_ext = 50 s⁻¹) and writes into one folder:

* ``fig3_classical.png`` — classical residual (eq. 7 on the virtual-joint model 8) vs truth;
* ``fig4_internal.png`` — internal residual (eq. 11) vs truth;
* ``fig7_external.png`` — external residual (eq. 16) vs the total unknown wrench in F0;
* ``fig8_force.png`` — single-contact force by eq. 19 vs the applied force;
* ``snapshot.png`` — the robot at the peak force, applied and estimated forces as arrows;
* ``metrics.json`` and ``index.html`` (all figures and the metrics, relative image paths).

Every comparison is against the ground truth passed through the residuals' own first-order
filter ṙ = K (truth − r) (:mod:`contact_residuals.observers.reference_filter`), computed
here without the observers.

Section protocol (for extensions such as Fig. 9 localization or Figs. 5-6 admittance): the
report is a list of *sections*, functions ``section(ctx: ReportContext) -> dict`` returning::

    {"figures": [(filename, caption), ...],   # PNGs the section wrote into ctx.out_dir
     "pages": [(filename, caption), ...],     # optional: HTML pages there, embedded
     "metrics": {...},                        # JSON-serializable, stored under the name
     "title": "...", "text": "..."}           # optional, shown in index.html

The built-in sections are :data:`BUILTIN_SECTIONS`. After them, every module named in
:data:`OPTIONAL_SECTIONS` that defines ``report_section(ctx)`` is called the same way (a
missing module or function is skipped silently); its figures go into ``index.html`` and its
metrics into ``metrics.json["sections"][name]``. An optional section that raises becomes a
warning and ``{"error": ...}`` metrics; the environment variable
``CONTACT_RESIDUALS_REPORT_SECTIONS`` (comma-separated names, empty for none) restricts which
optional sections run (e.g. a fast CI demo).
"""

from __future__ import annotations

import contextlib
import html
import importlib
import json
import math
import os
import sys
import time as _time
import warnings
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.errors import ContactResidualsError
from contact_residuals.experiments.report_context import (
    DEMO_GAIN,
    DEMO_ROBOTS,
    DEMO_SCENARIO,
    MIN_FORCE_TIME,
    REFERENCE_MASS,
    DemoRobot,
    ReportContext,
    Section,
    json_safe,
    percent_text,
    quaternions_to_rotations,
    write_report_text,
)
from contact_residuals.experiments.report_sections import (
    section_classical,
    section_external,
    section_force,
    section_internal,
    section_snapshot,
)
from contact_residuals.observers.reference_filter import reference_hold_of

if TYPE_CHECKING:
    from contact_residuals.dynamics.model import RobotModel
    from contact_residuals.io.log import RobotLog
    from contact_residuals.sim.scenario import Scenario

Array = NDArray[np.float64]

__all__ = ["BUILTIN_SECTIONS", "OPTIONAL_SECTIONS", "demo_scenario", "run_demo"]


#: The demo's own sections, in report order: (name, function).
BUILTIN_SECTIONS: tuple[tuple[str, Section], ...] = (
    ("classical", section_classical),
    ("internal", section_internal),
    ("external", section_external),
    ("force", section_force),
    ("snapshot", section_snapshot),
)

#: Sections run after all others (they initialize EGL, after which forking is unsafe).
RUN_LAST = frozenset({"snapshot"})

#: Optional sections: (name, module); ``module.report_section(ctx)`` is called if it exists.
OPTIONAL_SECTIONS: tuple[tuple[str, str], ...] = (
    ("localization", "contact_residuals.experiments.localization_figure"),
    ("control", "contact_residuals.experiments.admittance_report"),
    ("view", "contact_residuals.experiments.view"),
)


#: Environment variable restricting the optional sections run by the demo: a comma-separated
#: list of names (``"localization"``), empty for none; unset runs every one that exists.
SECTIONS_ENV = "CONTACT_RESIDUALS_REPORT_SECTIONS"


def _optional_sections() -> list[tuple[str, Section]]:
    """The optional sections that exist (and that :data:`SECTIONS_ENV` allows)."""
    wanted = os.environ.get(SECTIONS_ENV)
    allowed = None if wanted is None else {w.strip() for w in wanted.split(",") if w.strip()}
    found: list[tuple[str, Section]] = []
    for name, module in OPTIONAL_SECTIONS:
        if allowed is not None and name not in allowed:
            continue
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name and (module == exc.name or module.startswith(exc.name + ".")):
                continue  # the module does not exist (yet)
            raise
        fn = getattr(mod, "report_section", None)
        if callable(fn):
            found.append((name, fn))
    return found


def _prefetch_optional(
    sections: list[tuple[str, Section]], robot: Any, out_dir: Path, duration: float | None
) -> dict[str, Any]:
    """Call ``report_prefetch(robot, out_dir, duration)`` of the optional sections that have
    one (it starts background work and returns a handle that ``report_section`` finds in
    ``ctx.cache["prefetched"][name]``); failures only lose the head start."""
    handles: dict[str, Any] = {}
    for name, fn in sections:
        mod = importlib.import_module(fn.__module__)
        pre = getattr(mod, "report_prefetch", None)
        if callable(pre):
            try:
                handles[name] = pre(robot, out_dir, duration)
            except Exception as exc:
                msg = " ".join(f"{type(exc).__name__}: {exc}".split())
                warnings.warn(f"report section {name!r}: prefetch failed: {msg}", stacklevel=2)
    return handles


def _run_optional(name: str, fn: Section, ctx: ReportContext) -> Mapping[str, Any]:
    """Run an optional section; its failure becomes a warning and an error entry."""
    try:
        res = fn(ctx)
        if not isinstance(res, Mapping):
            raise TypeError(f"returned {type(res).__name__}, not a dict")
    except Exception as exc:  # an extension's bug must not cost the whole report
        msg = " ".join(f"{type(exc).__name__}: {exc}".split())
        warnings.warn(f"report section {name!r} failed: {msg}", stacklevel=2)
        return {
            "title": f"{name} (failed)",
            "text": f"This section raised {msg}",
            "figures": [],
            "metrics": {"error": msg},
        }
    return res


# ============================================================================ the demo
def _demo_setup(robot_name: str) -> tuple[str, DemoRobot]:
    key = robot_name.lower()
    if key not in DEMO_ROBOTS:
        raise ContactResidualsError(
            f"the demo has no shoulder setup for robot {robot_name!r}; "
            f"supported: {', '.join(sorted(DEMO_ROBOTS))}"
        )
    return key, DEMO_ROBOTS[key]


def demo_scenario(robot: RobotModel, setup: DemoRobot, duration: float | None) -> Scenario:
    """The ``shoulder-sine`` scenario moved to ``robot`` (link, force scale) and shortened.

    Args:
        robot: the robot model.
        setup: its demo entry (:data:`DEMO_ROBOTS`).
        duration: simulated time (s), or ``None`` for the scenario's 10 s.

    Raises:
        ContactResidualsError: unknown link, or a duration that leaves the force out.
    """
    from contact_residuals.sim.scenario import load_scenario

    sc = load_scenario(DEMO_SCENARIO, check_robot=False)
    if setup.link not in robot.link_names:
        raise ContactResidualsError(f"demo link {setup.link!r} is not a link of {robot.name}")
    scale = (
        setup.force_scale if setup.force_scale is not None else robot.total_mass / REFERENCE_MASS
    )
    forces = tuple(
        replace(
            f,
            link=setup.link,
            profile=replace(
                f.profile, vector=f.profile.vector * scale, offset=f.profile.offset * scale
            ),
        )
        for f in sc.forces
    )
    start = min((f.profile.start for f in sc.forces), default=0.0)
    if duration is not None:
        if not math.isfinite(duration) or duration < start + MIN_FORCE_TIME:
            raise ContactResidualsError(
                f"--duration must be at least {start + MIN_FORCE_TIME:g} s: the demo force starts "
                f"at {start:g} s (got {duration:g} s)"
            )
        sc = sc.with_(duration=float(duration))
    desc = sc.description
    if robot.name != sc.robot:
        desc = (
            f"{robot.name}: the shoulder-sine force ×{scale:.3f} on {setup.link}"
            f" ({setup.note or 'scaled by mass'})"
        )
    return sc.with_(robot=robot.name, forces=forces, description=desc)


def _standing_check(log: RobotLog) -> dict[str, Any]:
    """Did the robot stay up: base height drop, base tilt, both feet loaded."""
    bp = log.base_position
    R = quaternions_to_rotations(log.base_quaternion)
    cos_tilt = np.clip(np.einsum("ti,i->t", R[:, :, 2], R[0, :, 2]), -1.0, 1.0)
    tilt = float(np.degrees(np.max(np.arccos(cos_tilt))))
    drop = float(bp[0, 2] - np.min(bp[:, 2])) if bp is not None else 0.0
    foot = np.linalg.norm(log.ft_force, axis=2)  # (T, k)
    min_foot = float(np.min(foot)) if foot.size else 0.0
    ok = drop < 0.05 and tilt < 10.0 and min_foot > 1.0
    return {
        "ok": bool(ok),
        "base_height_drop_m": drop,
        "max_base_tilt_deg": tilt,
        "min_foot_force_N": min_foot,
    }


class _Phases:
    """A progress bar over the demo's phases (tqdm on stderr) plus their wall times."""

    def __init__(self, names: Sequence[str], enabled: bool) -> None:
        from tqdm import tqdm

        self.bar = tqdm(
            total=len(names),
            desc="demo",
            unit="phase",
            file=sys.stderr,
            disable=not enabled,
            leave=True,
            bar_format="{desc}: {n_fmt}/{total_fmt} |{bar}| {elapsed} {postfix}",
        )
        self.timings: dict[str, float] = {}

    @contextlib.contextmanager
    def phase(self, name: str) -> Iterator[None]:
        self.bar.set_postfix_str(name, refresh=True)
        t0 = _time.perf_counter()
        try:
            yield
        finally:
            self.timings[name] = _time.perf_counter() - t0
            self.bar.update(1)

    def note(self, text: str) -> None:
        self.bar.set_postfix_str(text, refresh=False)

    def close(self) -> None:
        self.bar.set_postfix_str("done", refresh=False)
        self.bar.close()


def _summary_rows(results: Mapping[str, Mapping[str, Any]]) -> list[tuple[str, str, float | None]]:
    """(key, label, relative error) of the built-in comparisons."""
    rows = [
        ("r_int", "internal residual r_int vs τ_c,real (eq. 11)", "internal"),
        ("r_ext", "external residual r_ext vs total wrench (eq. 16)", "external"),
        ("force_eq19", "single-contact force, eq. 19", "force"),
        ("r_classical_joints", "classical residual, joints, vs τ_c,real (eq. 7)", "classical"),
    ]
    out = []
    for key, label, sec in rows:
        m = results.get(sec, {}).get("metrics", {})
        out.append((key, label, m.get("relative_error")))
    return out


def _print_summary(
    metrics: Mapping[str, Any], rows: Sequence[tuple[str, str, float | None]]
) -> None:
    w = max(len(label) for _, label, _ in rows)
    st = metrics["standing"]
    tm = metrics["timings"]
    lines = [
        f"contact-residuals demo: {metrics['robot']}, {metrics['scenario']} "
        f"({metrics['duration_s']:g} s, {metrics['samples']} samples), "
        f"K_int = K_ext = {metrics['gains']['internal']:g} 1/s",
        f"  {'comparison (vs filtered truth)':<{w}}  relative RMS error",
        *(f"  {label:<{w}}  {percent_text(v)}" for _, label, v in rows),
        f"  robot standing: {'yes' if st['ok'] else 'NO'} (base drop "
        f"{1000 * st['base_height_drop_m']:.1f} mm, tilt {st['max_base_tilt_deg']:.2f}°)",
        f"  time: simulation {tm['simulation_s']:.1f} s, estimation {tm['estimation_s']:.1f} s, "
        f"figures {tm['figures_s']:.1f} s, total {tm['total_s']:.1f} s",
    ]
    print("\n".join(lines), flush=True)


def _flatten(d: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.extend(_flatten(v, key + "."))
        else:
            out.append((key, v))
    return out


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list):
        if all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            return "[" + ", ".join(f"{x:.4g}" for x in v) + "]"
        return ", ".join(str(x) for x in v)
    return "—" if v is None else str(v)


def _html(
    metrics: Mapping[str, Any],
    sections: Sequence[tuple[str, Mapping[str, Any]]],
    rows: Sequence[tuple[str, str, float | None]],
) -> str:
    esc = html.escape
    st = metrics["standing"]
    tm = metrics["timings"]
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>contact_residuals demo — {esc(metrics['robot'])}</title>",
        "<style>body{font-family:system-ui,sans-serif;max-width:1150px;margin:2em auto;"
        "padding:0 1em;color:#222}table{border-collapse:collapse;margin:.5em 0 1.5em}"
        "td,th{border:1px solid #ccc;padding:.25em .6em;text-align:left;font-size:.92em}"
        "th{background:#f2f2f2}td.num{text-align:right;font-variant-numeric:tabular-nums}"
        "figure{margin:1em 0 2em}img{max-width:100%;border:1px solid #ddd}"
        "figcaption{font-size:.92em;color:#444;margin-top:.3em}details{margin-bottom:1.5em}"
        "</style></head><body>",
        "<h1>Residual-based contact estimation for humanoids — demo</h1>",
        "<p>Flacco, Paolillo &amp; Kheddar (2016), <i>Residual-based contacts estimation for "
        f"humanoid robots</i>. Robot <b>{esc(metrics['robot'])}</b>, scenario "
        f"<b>{esc(metrics['scenario'])}</b> ({esc(metrics.get('description', ''))}), "
        f"{metrics['duration_s']:g} s at {1000 * metrics['dt_s']:g} ms, gains K_int = "
        f"{metrics['gains']['internal']:g} s⁻¹, K_ext = {metrics['gains']['external']:g} s⁻¹. "
        "Every comparison is against the truth passed through the residual's own first-order "
        f"filter (reference hold: {esc(metrics['reference_filter']['hold'])}).</p>",
        "<h2>Summary</h2><table><tr><th>comparison (vs filtered truth)</th>"
        "<th>relative RMS error</th></tr>",
        *(
            f"<tr><td>{esc(label)}</td><td class='num'>{esc(percent_text(v))}</td></tr>"
            for _, label, v in rows
        ),
        "</table>",
        f"<p>Robot standing: <b>{'yes' if st['ok'] else 'NO'}</b> (base height drop "
        f"{1000 * st['base_height_drop_m']:.2f} mm, max tilt {st['max_base_tilt_deg']:.2f}°, "
        f"min foot force {st['min_foot_force_N']:.0f} N). Wall time: simulation "
        f"{tm['simulation_s']:.1f} s, estimation {tm['estimation_s']:.1f} s, figures "
        f"{tm['figures_s']:.1f} s, total {tm['total_s']:.1f} s.</p>",
    ]
    for name, res in sections:
        parts.append(f"<h2>{esc(str(res.get('title') or name))}</h2>")
        if res.get("text"):
            parts.append(f"<p>{esc(str(res['text']))}</p>")
        for fname, caption in res.get("pages", []):  # HTML pages beside index.html
            parts.append(
                f'<figure><iframe src="{esc(str(fname))}" title="{esc(str(fname))}" '
                'style="width:100%;height:1100px;border:1px solid #ddd"></iframe>'
                f'<figcaption><a href="{esc(str(fname))}">{esc(str(fname))}</a> (full page): '
                f"{esc(str(caption))}</figcaption></figure>"
            )
        for fname, caption in res.get("figures", []):
            parts.append(
                f'<figure><img src="{esc(str(fname))}" alt="{esc(str(fname))}">'
                f"<figcaption>{esc(str(caption))}</figcaption></figure>"
            )
        flat = _flatten(res.get("metrics", {}))
        if flat:
            parts.append(f"<details><summary>metrics: {esc(name)}</summary><table>")
            parts.extend(
                f"<tr><td>{esc(k)}</td><td class='num'>{esc(_fmt(v))}</td></tr>" for k, v in flat
            )
            parts.append("</table></details>")
    parts.append("<h2>All metrics</h2><p><a href='metrics.json'>metrics.json</a></p>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def run_demo(
    robot: str = "talos",
    out_dir: Path | str = "out/demo",
    duration: float | None = None,
    progress: bool = True,
    *,
    optional_sections: bool = True,
) -> dict[str, Any]:
    """Simulate the shoulder-force scenario, estimate, and write the report.

    Args:
        robot: a robot of :data:`DEMO_ROBOTS` (``talos``, ``g1``, ``icub``, ``romeo``).
        out_dir: output folder (created).
        duration: simulated time (s; default the scenario's 10 s); at least 1.5 s, since the
            force starts at 1 s.
        progress: show a progress bar over the phases (stderr).
        optional_sections: also run the :data:`OPTIONAL_SECTIONS` that exist. One that
            raises is reported (a warning, ``{"error": ...}`` as its metrics) and the report
            goes on; the built-in sections' errors propagate.

    Returns:
        The metrics (the content of ``metrics.json``), with ``out_dir``.

    Raises:
        ContactResidualsError: unknown robot, bad duration, output folder not writable.
    """
    t_start = _time.perf_counter()
    robot_key, setup = _demo_setup(robot)
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ContactResidualsError(f"output {out} exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)

    optional = _optional_sections() if optional_sections else []
    sections: list[tuple[str, Section]] = [*BUILTIN_SECTIONS, *optional]
    ph = _Phases(
        ["setup", "simulation", "estimation", *(n for n, _ in sections), "write"], progress
    )
    try:
        from contact_residuals.dynamics.model import load_robot
        from contact_residuals.io.log import log_from_dict
        from contact_residuals.pipeline.estimation import estimate_log
        from contact_residuals.sim import simulate

        with ph.phase("setup"):
            model = load_robot(robot_key)
            scenario = demo_scenario(model, setup, duration)
            # optional sections may start independent background work now, before this
            # process simulates or renders (forking after an EGL context is unsafe)
            prefetched = _prefetch_optional(optional, model, out, duration)
        with ph.phase("simulation"):
            every = max(1, int(round(0.25 / scenario.dt)))

            def hook(sim: Any, sample: Mapping[str, Any]) -> None:
                if sim.k % every == 0:
                    ph.note(f"simulation t = {float(sample['time']):.2f}/{scenario.duration:g} s")
                    ph.bar.refresh()

            raw = simulate(scenario, robot=model, hook=hook if progress else None)
            log = log_from_dict(raw, model)
        with ph.phase("estimation"):
            estimate = estimate_log(
                model,
                log,
                gain_internal=DEMO_GAIN,
                gain_external=DEMO_GAIN,
                classical=True,
                progress=False,
            )
        ctx = ReportContext(
            robot=model,
            robot_name=robot_key,
            scenario=scenario,
            log=log,
            estimate=estimate,
            out_dir=out,
            progress=progress,
            duration=duration,
            setup=setup,
            reference_hold=reference_hold_of(log.metadata),
            timings=ph.timings,
        )
        ctx.cache["prefetched"] = prefetched
        results: dict[str, Mapping[str, Any]] = {}
        builtin = {n for n, _ in BUILTIN_SECTIONS}
        # Offscreen rendering (EGL) runs last: a process that has an EGL context cannot fork
        # workers safely (they hang), and optional sections may fork (control.run_both).
        order = [s for s in sections if s[0] not in RUN_LAST] + [
            s for s in sections if s[0] in RUN_LAST
        ]
        for name, fn in order:
            with ph.phase(name):
                if name in builtin:
                    res = fn(ctx)
                else:
                    res = _run_optional(name, fn, ctx)
            if not isinstance(res, Mapping):
                raise TypeError(
                    f"report section {name!r} returned {type(res).__name__}, not a dict"
                )
            results[name] = res
        results = {name: results[name] for name, _ in sections}  # report order

        with ph.phase("write"):
            t_write = _time.perf_counter()
            standing = _standing_check(log)
            if not standing["ok"]:
                warnings.warn(
                    f"{robot_key} did not stay standing (tilt {standing['max_base_tilt_deg']:.1f}°,"
                    f" base drop {standing['base_height_drop_m']:.3f} m): the figures are of a "
                    "falling robot",
                    stacklevel=2,
                )
            rows = _summary_rows(results)
            tm = ph.timings
            timings = {
                "setup_s": tm["setup"],
                "simulation_s": tm["simulation"],
                "estimation_s": tm["estimation"],
                "figures_s": sum(tm[n] for n in builtin),
                "sections_s": {n: tm[n] for n, _ in sections},
            }
            f0 = scenario.forces[0].profile if scenario.forces else None
            metrics: dict[str, Any] = {
                "robot": robot_key,
                "robot_mass_kg": model.total_mass,
                "joints": model.n,
                "scenario": DEMO_SCENARIO,
                "description": scenario.description,
                "duration_s": scenario.duration,
                "dt_s": scenario.dt,
                "samples": len(log),
                "force": {
                    "link": setup.link,
                    "amplitude_N": None if f0 is None else f0.vector,
                    "frequency_Hz": None if f0 is None else f0.frequency,
                    "start_s": None if f0 is None else f0.start,
                },
                "gains": {"internal": DEMO_GAIN, "external": DEMO_GAIN, "classical": DEMO_GAIN},
                "reference_filter": {
                    "equation": "dr/dt = K (truth - r), r(0) = 0",
                    "hold": ctx.reference_hold,
                },
                "relative_error": {key: v for key, _, v in rows},
                "standing": standing,
                "timings": timings,
                "sections": {name: res.get("metrics", {}) for name, res in results.items()},
                "figures": [f for res in results.values() for f, _ in res.get("figures", [])],
            }
            metrics["timings"]["total_s"] = _time.perf_counter() - t_start  # as of the HTML
            write_report_text(out / "index.html", _html(metrics, list(results.items()), rows))
            metrics["timings"]["write_s"] = _time.perf_counter() - t_write
            metrics["timings"]["total_s"] = _time.perf_counter() - t_start
            text = json.dumps(json_safe(metrics), indent=2, allow_nan=False)
            write_report_text(out / "metrics.json", text + "\n")
    finally:
        ph.close()
    _print_summary(metrics, rows)
    return {**json_safe(metrics), "out_dir": str(out)}
