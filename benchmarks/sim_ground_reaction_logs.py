"""Held-out simulated logs of robots without foot F/T, for the ground-reaction benchmark
(issue 22): per robot, standing, swaying, squatting and crawling in place, each quiet (no
push) and pushed, with the standard noise on q, q̇, τ and the standard IMU profile, no ``ft_*``
keys; plus a long quiet crawl (false detections over 60 s of crawling without a push).

The scenarios are the bundled ones (``ROBOT-stand-push``, ``ROBOT-sway``, ``ROBOT-squat``,
``ROBOT-crawl``; G1: ``g1-noft-standing``, ``g1-noft-squat``, ``g1-noft-shift``) with
held-out seeds (``--seed-offset``, default 100: the bundled files use seeds 0-3); the quiet
variant is the same scenario without its ``[[forces]]``. Each log keeps the ``base_*`` keys
(the given base state: true orientation, standard velocity noise) next to the IMU keys, so that
the estimate can run with the given and with the estimated base state (drop the ``base_*`` keys
for the latter). The truth: ``truth_foot_frames``, ``truth_foot_forces_world``,
``truth_foot_moments_world`` (the ground's wrench on each foot, MuJoCo's contacts), the
pushes' ``truth_*`` and the base's.

Writes ``OUT/ROBOT-KIND-{quiet,push}-sSEED.npz`` and ``OUT/index.json`` (file, robot, kind,
pushed, seed, weight in N, duration, foot frames, foot kind); existing logs are kept unless
``--force``.

Usage: python benchmarks/sim_ground_reaction_logs.py --out /work/data/i22/logs
       [--robots go2 anymal-c solo12 b1-z1 g1] [--seeds 1] [--duration 12]
       [--crawl-duration 60] [--kinds stand sway squat crawl] [--force]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

from contact_residuals.dynamics.model import load_robot
from contact_residuals.io.log import write_log
from contact_residuals.sim import Simulator, load_scenario

#: bundled scenario per robot and kind
SCENARIOS: dict[str, dict[str, str]] = {
    **{
        r: {
            "stand": f"{r}-stand-push",
            "sway": f"{r}-sway",
            "squat": f"{r}-squat",
            "crawl": f"{r}-crawl",
        }
        for r in ("go2", "anymal-c", "solo12", "b1-z1")
    },
    "g1": {"stand": "g1-noft-standing", "squat": "g1-noft-squat", "sway": "g1-noft-shift"},
}


def simulate_one(name: str, pushed: bool, seed: int, duration: float | None) -> dict[str, Any]:
    sc = load_scenario(name)
    sc = sc.with_(seed=seed)
    if duration is not None:
        sc = sc.with_(duration=duration)
    if not pushed:
        sc = sc.with_(forces=())
    sim = Simulator(sc)
    return sim.run()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--robots", nargs="+", default=list(SCENARIOS))
    ap.add_argument("--kinds", nargs="+", default=["stand", "sway", "squat", "crawl"])
    ap.add_argument("--seeds", type=int, default=1, help="held-out seeds per log")
    ap.add_argument("--seed-offset", type=int, default=100)
    ap.add_argument("--duration", type=float, default=None, help="override the duration, s")
    ap.add_argument(
        "--crawl-duration", type=float, default=60.0, help="quiet long crawl, s (0: none)"
    )
    ap.add_argument("--force", action="store_true", help="re-simulate existing logs")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    index_path = out / "index.json"
    index: list[dict[str, Any]] = json.loads(index_path.read_text()) if index_path.is_file() else []
    known = {e["file"] for e in index}
    jobs: list[tuple[str, str, str, bool, int, float | None, str]] = []
    for robot in args.robots:
        for kind in args.kinds:
            name = SCENARIOS[robot].get(kind)
            if name is None:
                continue
            for s in range(args.seeds):
                seed = args.seed_offset + s
                for pushed in (False, True):
                    tag = f"{robot}-{kind}-{'push' if pushed else 'quiet'}-s{seed}"
                    jobs.append((tag, robot, kind, pushed, seed, args.duration, name))
        if "crawl" in SCENARIOS[robot] and args.crawl_duration > 0:
            seed = args.seed_offset
            tag = f"{robot}-crawl-long-quiet-s{seed}"
            jobs.append((tag, robot, "crawl-long", False, seed, args.crawl_duration,
                         SCENARIOS[robot]["crawl"]))  # fmt: skip
    for tag, robot, kind, pushed, seed, duration, name in jobs:
        path = out / f"{tag}.npz"
        if path.is_file() and not args.force:
            print(f"{tag}: kept")
            continue
        t0 = time.perf_counter()
        log = simulate_one(name, pushed, seed, duration)
        write_log(path, log)
        rb = load_robot(robot)
        entry = {
            "file": path.name,
            "robot": robot,
            "kind": kind,
            "scenario": name,
            "pushed": pushed,
            "seed": seed,
            "weight": float(rb.mass.sum()) * 9.81,
            "duration": float(log["time"][-1] + (log["time"][1] - log["time"][0])),
            "foot_frames": [str(f) for f in log["truth_foot_frames"]],
            "foot_kind": rb.foot_kind,
            "ft_keys": any(k.startswith("ft_") for k in log),
        }
        F = log["truth_foot_forces_world"]
        entry["max_tilt_deg"] = float(
            np.degrees(
                np.arccos(
                    np.clip(1 - 2 * (log["truth_base_quaternion"][:, :2] ** 2).sum(axis=1), -1, 1)
                )
            ).max()  # fmt: skip
        )
        entry["stance_fraction"] = (F[:, :, 2] > 0).mean(axis=0).round(4).tolist()
        index = [e for e in index if e["file"] != entry["file"]] + [entry]
        known.add(entry["file"])
        index_path.write_text(json.dumps(index, indent=1))
        print(
            f"{tag}: {time.perf_counter() - t0:.1f} s, tilt {entry['max_tilt_deg']:.2f} deg, "
            f"stance {entry['stance_fraction']}",
            flush=True,
        )


if __name__ == "__main__":
    main()
