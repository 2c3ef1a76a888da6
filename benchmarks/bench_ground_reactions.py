"""Ground reactions of feet without F/T against MuJoCo's truth (issue 22), with the given and
with the estimated base state.

Reads the held-out logs of ``benchmarks/sim_ground_reaction_logs.py`` (``OUT/index.json``; no
``ft_*`` keys), runs ``estimate --noise standard --localize`` on each (``--base-state given``;
then the same log without its ``base_*`` keys, ``--base-state imu``) and compares:

- per stance foot (MuJoCo's normal force > 0) and axis, the RMS error of
  ``foot_forces_world`` against ``truth_foot_forces_world`` in % of the robot's weight, pooled
  per robot (after the estimator's settle time);
- stance: ``foot_stance`` against MuJoCo's contact, share right outside ± 20 ms of a
  touch-down or lift-off, and the largest delay of a touch-down, counted from MuJoCo's first
  nonzero force and from the first sample the foot carries 2 % of the weight;
- the unknown contact: false detections on the quiet logs (detected intervals), the
  detection delay of each push of ≥ 5 % of the weight on the pushed logs;
- with the estimated base state: its velocity error (F0, RMS of the norm) and tilt error.

Usage: python benchmarks/bench_ground_reactions.py LOG_DIR [--robots go2 ...] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

from contact_residuals.dynamics.model import load_robot
from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.log import BASE_KEYS, log_from_dict
from contact_residuals.pipeline.estimated_base import BASE_STATE_SETTLE_S
from contact_residuals.pipeline.estimation import estimate_log

EDGE_S = 0.02  # ± window around a truth touch-down or lift-off left out of the stance score
LOADED = 0.02  # a touch-down also counted from the first sample the foot carries 2 % of weight


def intervals(flags: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of the runs of True."""
    d = np.diff(np.concatenate([[0], flags.astype(int), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


def tilt_error_deg(q_est: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    """Angle between the estimated and the true base z axes in the world (roll/pitch), deg."""

    def z_axis(q: np.ndarray) -> np.ndarray:
        x, y, z, w = q.T
        return np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], 1)

    c = np.clip(np.sum(z_axis(q_est) * z_axis(q_true), axis=1), -1.0, 1.0)
    return np.degrees(np.arccos(c))


def evaluate(raw: dict[str, Any], est: dict[str, Any], weight: float, settle: float) -> dict:
    t = raw["time"]
    dt = float(t[1] - t[0])
    k0 = int(np.searchsorted(t, t[0] + settle))
    F_true = raw["truth_foot_forces_world"][k0:]
    F_est = est["foot_forces_world"][k0:]
    on_true = F_true[:, :, 2] > 0.0
    err = (F_est - F_true)[on_true]  # (samples × stance feet, 3)
    st_est = est["foot_stance"][k0:]
    edge = np.zeros_like(on_true)
    w = int(round(EDGE_S / dt))
    delays, loaded_delays = [], []
    Fz_true = F_true[:, :, 2]
    for f in range(on_true.shape[1]):
        for a, b in intervals(on_true[:, f]):
            edge[max(a - w, 0) : a + w + 1, f] = True
            edge[max(b - w, 0) : b + w + 1, f] = True
            if a > 0 and (b - a) * dt >= EDGE_S:  # a touch-down (not a bounce of the
                # simulated floor's spring) inside the evaluated part: when stance sees it
                seen = np.flatnonzero(st_est[a:b, f])
                delays.append((seen[0] * dt) if seen.size else np.inf)
                # the same from the first sample the foot carries LOADED of the weight (a
                # foot put down slowly grazes the floor with ~0 N first); none: not counted
                load = np.flatnonzero(Fz_true[a:b, f] >= LOADED * weight)
                if load.size:
                    seen = np.flatnonzero(st_est[a + load[0] : b, f])
                    loaded_delays.append((seen[0] * dt) if seen.size else np.inf)
    right = (st_est == on_true)[~edge]
    det = est.get("contact_detected")
    out: dict[str, Any] = {
        "err": err, "stance_right": right, "touchdown_delays": delays,
        "loaded_touchdown_delays": loaded_delays,
    }  # fmt: skip
    if "base_linear_velocity" in est:  # the estimated base state against the truth (F0)
        dv = est["base_linear_velocity"][k0:] - raw["truth_base_linear_velocity"][k0:]
        out["velocity_err"] = dv
        out["tilt_err_deg"] = tilt_error_deg(
            est["base_quaternion"][k0:], raw["truth_base_quaternion"][k0:]
        )
    if det is not None:
        det = np.asarray(det, bool)[k0:]
        forces = raw["truth_contact_forces_world"][k0:]
        pushes = np.linalg.norm(forces, axis=2) > 0.0  # (T, n_pushes)
        truth_any = pushes.any(axis=1)
        out["detected_intervals"] = len(intervals(det))
        false = [(a, b) for a, b in intervals(det) if not truth_any[a:b].any()]
        out["false_intervals"] = len(false)
        out["false_times"] = [round(float(t[k0 + a]), 3) for a, _ in false]
        push_delays = []
        for c in range(pushes.shape[1]):
            for a, b in intervals(pushes[:, c]):
                big = np.flatnonzero(np.linalg.norm(forces[a:b, c], axis=1) >= 0.05 * weight)
                if not big.size:
                    continue
                a += int(big[0])  # a ramped push counts from 5 % of the weight
                seen = np.flatnonzero(det[a:b])
                push_delays.append((seen[0] * dt) if seen.size else np.inf)
        out["push_delays"] = push_delays
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("logs", help="folder of sim_ground_reaction_logs.py")
    ap.add_argument("--robots", nargs="+", default=None)
    ap.add_argument("--base-states", nargs="+", default=["given", "imu"])
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    folder = Path(args.logs)
    index = json.loads((folder / "index.json").read_text())
    pooled: dict[tuple[str, str], dict[str, list[Any]]] = {}
    for entry in index:
        if args.robots and entry["robot"] not in args.robots:
            continue
        robot = load_robot(entry["robot"])
        raw = dict(np.load(folder / entry["file"]))
        weight = float(entry["weight"])
        for bs in args.base_states:
            data = dict(raw)
            if bs == "imu":
                for key in (*BASE_KEYS, "base_position"):
                    data.pop(key, None)
            log = log_from_dict(data, robot)
            t0 = time.perf_counter()
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    est = estimate_log(robot, log, noise="standard", localize=True, base_state=bs)
            except ContactResidualsError as exc:
                print(f"{entry['file']:34s} {bs:5s} not estimated: {exc}", flush=True)
                continue
            secs = time.perf_counter() - t0
            settle = BASE_STATE_SETTLE_S if bs == "imu" else 0.0
            ev = evaluate(raw, est, weight, settle)
            acc = pooled.setdefault((entry["robot"], bs), {})
            for key, v in ev.items():
                acc.setdefault(key, []).append(v)
            acc.setdefault("weight", []).append(weight)
            rms = np.sqrt(np.mean(ev["err"] ** 2, axis=0)) / weight * 100
            print(
                f"{entry['file']:34s} {bs:5s} {secs:5.1f} s  reaction RMS % weight "
                f"{np.round(rms, 2)}  stance {np.mean(ev['stance_right']) * 100:.2f} %  "
                f"false {ev.get('false_intervals')} at {ev.get('false_times')}  push delays ms "
                f"{np.round(np.array(ev.get('push_delays', [])) * 1e3, 0)}",
                flush=True,
            )
    summary = {}
    print("\nper robot, pooled over its logs (standing, swaying, squatting, crawling):")
    for (robot, bs), acc in pooled.items():
        weight = acc["weight"][0]
        err = np.concatenate(acc["err"])
        rms = np.sqrt(np.mean(err**2, axis=0)) / weight * 100
        right = np.concatenate(acc["stance_right"])
        td = np.concatenate([np.asarray(d, float) for d in acc["touchdown_delays"]])
        tl = np.concatenate([np.asarray(d, float) for d in acc["loaded_touchdown_delays"]])
        pd = np.concatenate([np.asarray(d, float) for d in acc.get("push_delays", [[]])])
        row = {
            "reaction_rms_pct_weight_xyz": rms.round(3).tolist(),
            "stance_right_pct": float(np.mean(right) * 100),
            "touchdowns": int(td.size),
            "touchdown_max_delay_ms": float(td.max() * 1e3) if td.size else None,
            "loaded_touchdowns": int(tl.size),
            "loaded_touchdown_max_delay_ms": float(tl.max() * 1e3) if tl.size else None,
            "false_intervals": int(sum(acc.get("false_intervals", [0]))),
            "pushes": int(pd.size),
            "push_detected_pct": float(np.isfinite(pd).mean() * 100) if pd.size else None,
            "push_max_delay_ms": float(pd[np.isfinite(pd)].max() * 1e3)
            if np.isfinite(pd).any()
            else None,
        }
        if "velocity_err" in acc:
            dv = np.concatenate(acc["velocity_err"])
            row["base_velocity_rms_mm_s"] = float(np.sqrt(np.mean(np.sum(dv**2, axis=1))) * 1e3)
            row["tilt_rms_deg"] = float(np.sqrt(np.mean(np.concatenate(acc["tilt_err_deg"]) ** 2)))
        summary[f"{robot}/{bs}"] = row
        print(f"  {robot:9s} base {bs:5s} {json.dumps(row)}")
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
