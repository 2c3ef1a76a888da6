"""The 3-D view on the 10 s demo scenario: time to write the page, its size, its load time
and frame rate while playing in headless Chromium (measured in the page with
requestAnimationFrame: rendered frames per second).

Usage: ``python benchmarks/bench_view.py [LOG.npz EST.npz]`` (default: simulate the bundled
``shoulder-sine`` scenario, estimate it and localize the contact at the view's frames).
"""

from __future__ import annotations

import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _inputs(tmp: Path) -> tuple[Path, Path]:
    from contact_residuals.contacts.log_localization import localize_log
    from contact_residuals.dynamics.model import load_robot
    from contact_residuals.experiments.view import VIEW_RATE, frame_samples, plot_samples
    from contact_residuals.io.estimate import write_estimate
    from contact_residuals.io.log import log_from_dict, write_log
    from contact_residuals.pipeline.estimation import estimate_log
    from contact_residuals.sim import load_scenario, simulate

    robot = load_robot("talos")
    log = log_from_dict(simulate(load_scenario("shoulder-sine"), robot=robot), robot)
    est = dict(estimate_log(robot, log, classical=False, progress=False))
    shown = np.union1d(frame_samples(log.time, VIEW_RATE), plot_samples(len(log)))
    est.update(localize_log(robot, log, est, samples=shown))
    write_log(tmp / "log.npz", log)
    write_estimate(tmp / "est.npz", est)
    return tmp / "log.npz", tmp / "est.npz"


def main() -> None:
    tmp = Path(tempfile.mkdtemp(prefix="bench_view_"))
    log, est = (Path(sys.argv[1]), Path(sys.argv[2])) if len(sys.argv) == 3 else _inputs(tmp)
    out = tmp / "view.html"
    exe = Path(sys.executable).with_name("contact-residuals")
    cmd = [str(exe), "view", str(log), "--estimate", str(est), "--robot", "talos", "--out"]
    walls, cpus = [], []
    for _ in range(3):
        t0 = time.perf_counter()
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        subprocess.run([*cmd, str(out)], check=True, stdout=subprocess.DEVNULL)
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        walls.append(time.perf_counter() - t0)
        cpus.append(r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime)
    print(
        f"view command (10 s log, new process): median {statistics.median(walls):.2f} s wall "
        f"({', '.join(f'{w:.2f}' for w in walls)}), {statistics.median(cpus):.2f} s CPU"
    )
    print(f"page size: {out.stat().st_size / 1e6:.2f} MB")

    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium")
    loads, readies = [], []
    fps: dict[str, list[float]] = {"adaptive": [], "full-resolution": []}
    resolution: list[float] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium)
        for _ in range(3):
            for mode, values in fps.items():
                ctx = browser.new_context(viewport={"width": 1280, "height": 900}, offline=True)
                page = ctx.new_page()
                t0 = time.perf_counter()
                page.goto(out.as_uri() + ("" if mode == "adaptive" else "?full-resolution"))
                page.wait_for_function("window.viewReady === true", timeout=30000)
                loads.append(time.perf_counter() - t0)
                readies.append(page.evaluate("window.viewPage.stats().readyMs") / 1000)
                page.evaluate("window.viewPage.play()")
                page.wait_for_timeout(3000)  # the adaptive resolution settles
                page.evaluate("window.viewPage.resetStats()")
                page.wait_for_timeout(5000)
                s = page.evaluate("window.viewPage.stats()")
                values.append(s["fps"])
                if mode == "adaptive":
                    resolution.append(s["resolution"])
                ctx.close()
        browser.close()
    print(
        f"page load (goto to ready, headless Chromium, offline): median "
        f"{statistics.median(loads):.2f} s (in-page ready at {statistics.median(readies):.2f} s)"
    )
    for mode, values in fps.items():
        runs = ", ".join(f"{f:.1f}" for f in values)
        print(f"playing at 1x, {mode}: median {statistics.median(values):.1f} frames/s ({runs})")
    print(f"adaptive resolution while playing: {', '.join(f'{r:g}' for r in resolution)}")
    print(f"load average: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")  # fmt: skip


if __name__ == "__main__":
    main()
