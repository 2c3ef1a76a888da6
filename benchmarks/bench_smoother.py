"""Smoothed (two-sided) vs causal estimates on held-out-style pushes, and the smoother's cost.

Each case: a standing robot (MuJoCo, no IMU noise: the given base state) pushed at a random
surface point of one link (:func:`sample_surface_contacts`, its own seed), the standard
noise profile added to the log; against the *unfiltered* truth over the contact interval:
relative RMS of r_int, r_ext force and moment for the plain first-order observer at its best
gain on that log (searched per figure over ``GAINS``), the causal Kalman observer and the
smoothed one (``estimate_log(..., smooth=True)``); the force at the localized contact
(``--localize``, every 10 ms from 50 ms after the onset); onset and release errors of the
detected interval for steps. ``--timing S``: ``estimate_log`` on an S-second standing
log, causal vs smoothed (median of interleaved runs).

Usage: ``python benchmarks/bench_smoother.py [--cases all|held-out] [--timing 60]
[--cache DIR]``.
"""

from __future__ import annotations

import argparse
import pickle
import sys
import time as _time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

GAINS = (5.0, 10.0, 15.0, 20.0, 30.0, 40.0, 50.0, 70.0, 100.0, 150.0)


@dataclass(frozen=True)
class Case:
    name: str
    robot: str
    link: str
    kind: str  # step | bump (F (1 − cos 2π f t) / 2) | band (offset ± amplitude sine)
    force: float  # step value, bump peak, band centre (N)
    t0: float
    hold: float
    frequency: float = 1.0
    band: float = 0.0  # half range of a band sine (N)
    seed: int = 0
    held_out: bool = False


CASES = (
    Case("talos 12 N sine upper arm", "talos", "arm_left_3_link", "bump", 12.0, 0.8, 1.5,
         1.0, seed=1, held_out=True),
    Case("talos 22 N step torso 0.3 s", "talos", "torso_2_link", "step", 22.0, 0.3, 1.0,
         seed=2, held_out=True),
    Case("g1 6-8 N sine shoulder", "g1", "left_shoulder_roll_link", "band", 7.0, 0.6, 1.5,
         1.0, band=1.0, seed=3, held_out=True),
    Case("g1 8 N sine shoulder", "g1", "right_shoulder_pitch_link", "bump", 8.0, 0.5, 1.5,
         1.3, seed=4),
    Case("talos 12 N step forearm 1.1 s", "talos", "arm_right_4_link", "step", 12.0, 1.1, 0.8,
         seed=5),
    Case("talos 20 N sine arm 0.7 Hz", "talos", "arm_right_2_link", "bump", 20.0, 0.5, 1.5,
         0.7, seed=6),
    Case("talos 6-8 N sine torso", "talos", "torso_2_link", "band", 7.0, 0.9, 1.2, 1.6,
         band=1.0, seed=7),
    Case("g1 10 N step torso 0.4 s", "g1", "torso_link", "step", 10.0, 0.4, 1.0, seed=8),
    Case("g1 15 N step elbow 0.25 s", "g1", "left_elbow_link", "step", 15.0, 0.25, 0.7,
         seed=9),
    Case("g1 12 N sine elbow 1.5 Hz", "g1", "right_elbow_link", "bump", 12.0, 0.7, 1.2, 1.5,
         seed=10),
    # drawn once the smoother was final, never tuned on ("fresh")
    Case("talos 18 N step wrist 0.7 s", "talos", "arm_left_5_link", "step", 18.0, 0.7, 0.9,
         seed=21),
    Case("talos 15 N sine arm 0.8 Hz", "talos", "arm_right_3_link", "bump", 15.0, 0.4, 1.5,
         0.8, seed=22),
    Case("talos 25 N step base 1.3 s", "talos", "base_link", "step", 25.0, 1.3, 0.7, seed=23),
    Case("talos 20 N step thigh 0.5 s", "talos", "leg_left_3_link", "step", 20.0, 0.5, 0.8,
         seed=24),
    Case("g1 12 N step shoulder 0.35 s", "g1", "left_shoulder_pitch_link", "step", 12.0, 0.35,
         0.8, seed=25),
    Case("g1 10 N sine torso 1.2 Hz", "g1", "torso_link", "bump", 10.0, 0.6, 1.3, 1.2,
         seed=26),
    Case("g1 7-11 N sine wrist 2 Hz", "g1", "right_wrist_roll_link", "band", 9.0, 0.5, 1.0, 2.0,
         band=2.0, seed=27),
)  # fmt: skip


def _simulate(case: Case, cache: str) -> tuple[dict[str, Any], str]:
    from dataclasses import replace

    from contact_residuals.contacts.localizer import ContactLocalizer
    from contact_residuals.contacts.sampling import sample_surface_contacts
    from contact_residuals.dynamics.model import load_robot
    from contact_residuals.sim import ForceProfile, ForceSpec, load_scenario, simulate

    path = Path(cache) / f"{case.name.replace(' ', '_')}.pkl" if cache else None
    if path is not None and path.exists():
        with path.open("rb") as fh:
            return dict(pickle.load(fh)), case.link
    robot = load_robot(case.robot)
    loc = ContactLocalizer(robot)
    base = load_scenario("standing")
    sc0 = base.with_(duration=0.002, robot=robot.name)
    log0 = simulate(sc0, robot=robot)
    posed = loc.pose_arrays(log0["q"][0], log0["base_quaternion"][0], log0["base_position"][0])
    geo = loc.geometry
    bodies = sorted({int(geo.geom_body[g]) for g in geo.link_geometries(case.link)})
    rng = np.random.default_rng(case.seed)
    c = sample_surface_contacts(loc, posed, rng, 1, bodies=bodies)[0]
    u = posed.world_R_base @ c.force_base
    u = u / np.linalg.norm(u)
    stop = case.t0 + case.hold
    if case.kind == "step":
        prof = ForceProfile("step", case.force * u, np.zeros(3), t0=case.t0, stop=stop)
    elif case.kind == "bump":
        f = case.force * u
        prof = ForceProfile("sine", -0.5 * f, 0.5 * f, frequency=case.frequency,
                            phase=np.pi / 2, start=case.t0, stop=stop)  # fmt: skip
    else:
        prof = ForceProfile("sine", case.band * u, case.force * u, frequency=case.frequency,
                            start=case.t0, stop=stop)  # fmt: skip
    sc = base.with_(
        duration=stop + 0.4, robot=robot.name, forces=(ForceSpec(c.link, c.point_link, prof),),
        seed=case.seed, controller=replace(base.controller, torque_limit=False),
    )  # fmt: skip
    log = simulate(sc, robot=robot)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("wb") as fh:
            pickle.dump(log, fh)
    return log, c.link


def _rel(R: np.ndarray, truth: np.ndarray, sel: np.ndarray, n: int) -> np.ndarray:
    out = np.zeros(3)
    for i, (a, b) in enumerate(((0, n), (n + 3, n + 6), (n, n + 3))):
        e = ((R[sel, a:b] - truth[sel, a:b]) ** 2).sum()
        out[i] = np.sqrt(e / (truth[sel, a:b] ** 2).sum())
    return out


def _edges(flags: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    f = np.concatenate([[False], flags, [False]]).astype(np.int8)
    return np.flatnonzero(np.diff(f) == 1), np.flatnonzero(np.diff(f) == -1)


def run_case(case: Case, cache: str = "") -> dict[str, Any]:
    from contact_residuals.dynamics.model import load_robot
    from contact_residuals.io.log import log_from_dict
    from contact_residuals.jobs.localization_benchmark import with_standard_noise
    from contact_residuals.observers.batch import run_observers
    from contact_residuals.observers.residual import ResidualObserver
    from contact_residuals.pipeline.estimation import estimate_log

    robot = load_robot(case.robot)
    clean, link = _simulate(case, cache)
    noisy = with_standard_noise(clean, np.random.default_rng(100 + case.seed))
    lg = log_from_dict(noisy, robot)
    n = robot.n
    truth = np.hstack(
        [clean["truth_tau_int"], clean["truth_ext_moment_base"], clean["truth_ext_force_base"]]
    )
    t = lg.time
    sel = (t >= case.t0 - 1e-9) & (t < case.t0 + case.hold)
    fo = []
    for K in GAINS:
        obs = ResidualObserver(robot, lg.dt, K, K, ft_frames=list(lg.ft_frames),
                               torque_hold="previous")  # fmt: skip
        R = run_observers(obs, lg.time, lg.q, lg.dq, lg.base_quaternion,
                          lg.base_angular_velocity, lg.base_linear_velocity, lg.tau_motor,
                          lg.ft_force, lg.ft_moment)  # fmt: skip
        fo.append(_rel(R, truth, sel, n))
    fo_best = np.min(np.array(fo), axis=0)
    est = estimate_log(robot, lg, noise="standard", classical=False, localize=True, smooth=True)
    Rs = np.hstack([est["r_int"], est["r_ext_moment"], est["r_ext_force"]])
    Rc = np.hstack([est["r_int_causal"], est["r_ext_moment_causal"], est["r_ext_force_causal"]])
    es, ec = _rel(Rs, truth, sel, n), _rel(Rc, truth, sel, n)
    k_on, k_off = int(round(case.t0 / lg.dt)), int(round((case.t0 + case.hold) / lg.dt))
    samples = np.arange(k_on + 50, k_off, 10)
    f_true = clean["truth_contact_forces_world"][samples, 0]
    f_est = np.nan_to_num(est["contact_force_world"][samples], nan=0.0)
    loc_force = float(np.sqrt(((f_est - f_true) ** 2).sum() / (f_true**2).sum()))
    right = float(np.mean(est["contact_link"][samples] == link))
    starts, ends = _edges(est["contact_detected"])
    onset = release = np.nan
    if starts.size:
        i = int(np.argmin(np.abs(starts - k_on)))
        onset, release = (starts[i] - k_on) * lg.dt, (ends[i] - k_off) * lg.dt
    return {
        "case": case.name, "held_out": case.held_out, "fo_best": fo_best, "causal": ec,
        "smoothed": es, "loc_force": loc_force, "right_link": right, "intervals": starts.size,
        "onset_ms": 1e3 * onset, "release_ms": 1e3 * release, "kind": case.kind,
    }  # fmt: skip


def _tiled(log: dict[str, Any], seconds: float) -> dict[str, Any]:
    """A standing log repeated to ``seconds`` (time continued at the same rate; the state
    jumps back at each join, which the filter sees as a contact of a few samples: the
    timing covers the segmentation's extra passes too)."""
    T0 = log["time"].shape[0]
    reps = int(np.ceil(seconds / (T0 * 1e-3)))
    out = dict(log)
    for key, v in log.items():
        if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == T0 and key != "time":
            out[key] = np.concatenate([v] * reps)[: int(round(seconds * 1e3))]
    T = out["q"].shape[0]
    out["time"] = np.arange(T) * 1e-3
    for key in [k for k in out if k.startswith("truth_")]:
        del out[key]
    return out


def time_smoothing(
    seconds: float, robot_name: str = "talos", rounds: int = 1, cache: str = ""
) -> dict[str, float]:
    """Wall time of ``estimate_log`` (noise standard, no classical, no localization) causal
    and smoothed on a standing log of ``seconds`` (a simulated 20 s standard-noise log,
    tiled), interleaved ``rounds`` times (medians)."""
    from dataclasses import replace

    from contact_residuals.dynamics.model import load_robot
    from contact_residuals.io.log import log_from_dict
    from contact_residuals.jobs.localization_benchmark import with_standard_noise
    from contact_residuals.pipeline.estimation import estimate_log
    from contact_residuals.sim import load_scenario, simulate

    robot = load_robot(robot_name)
    path = Path(cache) / f"standing20_{robot_name}.pkl" if cache else None
    if path is not None and path.exists():
        with path.open("rb") as fh:
            log = pickle.load(fh)
    else:
        base = load_scenario("standing")
        sc = base.with_(duration=min(20.0, seconds), robot=robot.name,
                        controller=replace(base.controller, torque_limit=False))  # fmt: skip
        log = with_standard_noise(simulate(sc, robot=robot), np.random.default_rng(0))
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            with path.open("wb") as fh:
                pickle.dump(log, fh)
    lg = log_from_dict(_tiled(log, seconds), robot)
    kw: dict[str, Any] = dict(noise="standard", classical=False)
    estimate_log(robot, log_from_dict(_tiled(log, 2.0), robot), smooth=True, **kw)  # compile
    tc, ts = [], []
    for _ in range(rounds):
        a = _time.perf_counter()
        estimate_log(robot, lg, **kw)
        b = _time.perf_counter()
        estimate_log(robot, lg, smooth=True, **kw)
        c = _time.perf_counter()
        tc.append(b - a)
        ts.append(c - b)
    return {"seconds": seconds, "samples": len(lg), "causal_s": float(np.median(tc)),
            "smoothed_s": float(np.median(ts)),
            "ratio": float(np.median(np.array(ts) / np.array(tc)))}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--cases", choices=("all", "held-out", "fresh", "none"), default="all")
    p.add_argument("--timing", type=float, default=0.0, help="timing log length, s (0: none)")
    p.add_argument("--cache", default="")
    args = p.parse_args(argv)
    fresh = CASES[CASES.index(next(c for c in CASES if c.seed == 21)) :]
    cases = {"all": list(CASES), "held-out": [c for c in CASES if c.held_out],
             "fresh": list(fresh), "none": []}[args.cases]  # fmt: skip
    print("relative RMS vs unfiltered truth over the contact (standard noise, given base "
          "state); FO = first-order at its best gain on the log; ratios smoothed / causal, "
          "smoothed / FO")  # fmt: skip
    print(f"{'case':32} {'metric':7} {'FO best':>8} {'causal':>8} {'smoothed':>9} "
          f"{'/causal':>8} {'/FO':>6}")  # fmt: skip
    for case in cases:
        r = run_case(case, args.cache)
        for i, m in enumerate(("r_int", "force", "moment")):
            print(f"{r['case']:32} {m:7} {100 * r['fo_best'][i]:7.1f}% {100 * r['causal'][i]:7.1f}%"
                  f" {100 * r['smoothed'][i]:8.1f}% {r['smoothed'][i] / r['causal'][i]:8.2f}"
                  f" {r['smoothed'][i] / r['fo_best'][i]:6.2f}")  # fmt: skip
        edge = (f", onset {r['onset_ms']:+.0f} ms, release {r['release_ms']:+.0f} ms"
                if r["kind"] == "step" else "")  # fmt: skip
        print(f"{r['case']:32} localized force {100 * r['loc_force']:.1f} %, right link "
              f"{100 * r['right_link']:.0f} %, intervals {r['intervals']}{edge}")  # fmt: skip
        sys.stdout.flush()
    if args.timing > 0:
        tm = time_smoothing(args.timing, cache=args.cache)
        print(f"estimate_log on a {tm['seconds']:g} s Talos log ({tm['samples']} samples): "
              f"causal {tm['causal_s']:.2f} s, smoothed {tm['smoothed_s']:.2f} s "
              f"({tm['ratio']:.2f} ×)")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
