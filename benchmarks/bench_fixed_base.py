"""Fixed-base arms (eq. 7 on a fixed base): the observer update next to Pinocchio (same run),
``estimate`` on a 50 s simulated UR10 at 100 Hz, and localization per pushed link.

Usage: python benchmarks/bench_fixed_base.py [--quick]

1. Interleaved rounds (median µs, median per-round ratio to ``pin.crba`` +
   ``pin.nonLinearEffects`` on the same arm and state): the O(n) kernel
   (:func:`~contact_residuals.dynamics.momentum.fixed_base_momentum_kernel`), the first-order
   observer update and the O(n²) classical one (n Newton-Euler calls), Panda and UR10.
2. ``estimate_log`` (first-order and Kalman, ``--localize``) on a 50 s UR10 log at 100 Hz
   (slow joint-space motion, three pushes on the forearm and the wrist), goal ≤ 2 s.
3. Localization of random reachable pushes (uniform link, uniform surface point, force within
   30° of the inward normal) from the exact residual ``r = J_pᵀ f`` (noise-free) and with the
   noise of a 30 N push's standard-noise Kalman residual, per link: median error, share
   within 3 cm, by the number of joints moving the link.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from contact_residuals.contacts.localizer import contact_localizer
from contact_residuals.contacts.sampling import sample_surface_contacts
from contact_residuals.dynamics.model import load_robot
from contact_residuals.dynamics.momentum import WORK_COLUMNS, fixed_base_momentum_kernel
from contact_residuals.dynamics.state import RobotState
from contact_residuals.experiments.timing import interleaved_times
from contact_residuals.io.log import log_from_dict
from contact_residuals.observers.classical import ClassicalResidualObserver
from contact_residuals.observers.residual import ResidualObserver
from contact_residuals.pipeline.estimation import estimate_log
from contact_residuals.sim.scenario import parse_scenario
from contact_residuals.sim.simulator import simulate

QUICK = "--quick" in sys.argv
IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])
UR_POSTURE = {"shoulder_lift_joint": -1.2, "elbow_joint": 1.4, "wrist_1_joint": -1.0,
              "wrist_2_joint": -1.4, "wrist_3_joint": 0.3}  # fmt: skip


def update_timing(name: str) -> None:
    import pinocchio as pin

    robot = load_robot(name)
    rng = np.random.default_rng(0)
    n = robot.n
    state = RobotState(rng.uniform(-1, 1, n), rng.normal(size=n), IDENTITY, np.zeros(3),
                       np.zeros(3))  # fmt: skip
    pm = robot.pinocchio_model
    pd = pm.createData()
    q, v = robot.pinocchio_configuration(state)
    work, out = np.zeros((n + 1, WORK_COLUMNS)), np.zeros(3 * n + 18)
    no, nb = np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
    args = (robot.tree_int, robot.tree_float, state.q, state.dq, np.zeros(3), np.zeros(3),
            IDENTITY, nb, np.zeros((0, 36)), no, no, work, out)  # fmt: skip
    obs = ResidualObserver(robot, 1e-3, 50.0)
    obs_c = ClassicalResidualObserver(robot, 1e-3, 50.0)
    tau = np.zeros(n)
    clock = [0.0, 0.0]

    def update() -> None:
        clock[0] += 1e-3
        obs.update(state, tau, None, t=clock[0])

    def update_c() -> None:
        clock[1] += 1e-3
        obs_c.update(state, tau, None, t=clock[1])

    def crba_nle() -> None:
        pin.crba(pm, pd, q)
        pin.nonLinearEffects(pm, pd, q, v)

    fns = {
        "pin.crba + pin.nonLinearEffects": crba_nle,
        "fixed_base_momentum_kernel (M q̇, Cᵀq̇ − g)": lambda: fixed_base_momentum_kernel(*args),
        "ResidualObserver.update (fixed base, eq. 7)": update,
        "ClassicalResidualObserver.update (O(n²))": update_c,
    }
    times = interleaved_times(fns, rounds=7 if QUICK else 15)
    ref = times["pin.crba + pin.nonLinearEffects"]
    print(f"\n{robot.name}, n = {n}, fixed base (median µs, × crba + nle per round)")
    for key, t in times.items():
        print(f"  {key:48s} {np.median(t) * 1e6:8.2f} µs {np.median(t / ref):6.2f} ×")


def ur10_log(duration: float, dt: float) -> tuple[object, dict]:
    robot = load_robot("ur10")
    pushes = [("forearm_link", [0.0, 0.05, 0.25], [20.0, 10.0, -15.0], 10.0),
              ("wrist_2_link", [0.0, 0.0, 0.06], [-12.0, 15.0, 5.0], 25.0),
              ("forearm_link", [0.0, 0.05, 0.35], [0.0, 25.0, 10.0], 40.0)]  # fmt: skip
    forces = [
        {
            "link": lk,
            "point": p,
            "profile": "poly",
            "peak": f,
            "t0": t,
            "t1": t + 0.5,
            "t2": t + 1.5,
        }  # fmt: skip
        for lk, p, f, t in pushes
    ]
    sc = parse_scenario({
        "robot": "ur10", "duration": duration, "dt": dt, "posture": UR_POSTURE,
        "controller": {"frequency": 2.0}, "sim": {"substeps": 10},
        "noise": {"profile": "standard"}, "forces": forces,
        "motions": [{"joint": "shoulder_pan_joint", "amplitude": 0.6, "frequency": 0.05},
                    {"joint": "elbow_joint", "amplitude": -0.3, "frequency": 0.08}],
    })  # fmt: skip
    return robot, simulate(sc)


def estimate_timing() -> None:
    duration = 10.0 if QUICK else 50.0
    robot, raw = ur10_log(duration, 0.01)
    log = log_from_dict(raw, robot)
    print(f"\nestimate on a {duration:.0f} s UR10 log at 100 Hz ({len(log)} samples), goal ≤ 2 s")
    for observer in ("first-order", "kalman"):
        estimate_log(robot, log, observer=observer, noise="standard", localize=True)  # compile
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            est = estimate_log(robot, log, observer=observer, noise="standard", localize=True)
            times.append(time.perf_counter() - t0)
        det = est["contact_detected"]
        tr = log.truth["truth_tau_int"]
        on = np.linalg.norm(tr, axis=1) > 1.0
        inside = f"{det[on].mean():.1%}" if on.any() else "-"
        print(f"  {observer:12s} median {np.median(times):.2f} s; detected {inside} of the push "
              f"samples (|Jᵀf| > 1 N·m), flagged outside {det[~on].mean():.1%}")  # fmt: skip


def localization_table(name: str, per_link: int) -> None:
    robot = load_robot(name)
    loc = contact_localizer(robot)
    q = robot.reference_posture()
    if name.startswith("ur"):
        for j, val in UR_POSTURE.items():
            q[robot.joint_index(j)] = val
    posed = loc.pose_arrays(q, IDENTITY, None)
    rng = np.random.default_rng(1)
    sigma = 0.05 * np.ones(robot.n)  # N·m: a standard-noise Kalman residual, 30 ms average
    noise = np.concatenate([sigma, np.ones(6)])
    print(f"\n{name}: localization of random pushes (15-50 N) per link, median mm / within 3 cm")
    print(f"  {'link':22s} joints  noise-free        σ = 0.05 N·m")
    for b in np.flatnonzero(loc.body_ok):
        cs = sample_surface_contacts(loc, posed, rng, per_link, force_range=(15.0, 50.0),
                                     bodies=[int(b)])  # fmt: skip
        rows = []
        for sig in (None, sigma):
            errs = []
            for c in cs:
                w = np.concatenate([np.cross(c.point_base, c.force_base), c.force_base])
                r = robot.ancestors[c.body] * (posed.joint_axes.T @ w)  # J_pᵀ f, fixed base
                if sig is not None:
                    r = r + rng.normal(0.0, 1.0, robot.n) * sig
                res = loc.localize_posed(posed, r, np.zeros(6), noise if sig is not None else None)
                errs.append(
                    np.linalg.norm(res.point_base - c.point_base) if res.localized else np.inf
                )
            e = np.array(errs)
            rows.append(f"{1000 * np.median(e):7.1f} {np.mean(e < 0.03):6.0%}")
        print(f"  {cs[0].link:22s} {int(robot.ancestors[b].sum()):4d}   {rows[0]}    {rows[1]}")


if __name__ == "__main__":
    for arm in ("panda", "ur10"):
        update_timing(arm)
    estimate_timing()
    for arm in ("panda", "ur10"):
        localization_table(arm, 20 if QUICK else 100)
