"""Robots without foot F/T (issue 22): ground reactions, stance, pushes, cost.

Simulates logs (standard noise, base state given) with pushes at random surface points of the
trunk, arms and legs, removes every ``ft_*`` key, runs ``estimate --localize`` and compares
with MuJoCo's truth: the sole wrenches (``ft_force``/``ft_moment`` before removal, or the
simulator's ``truth_foot_*`` keys) and the pushes (``truth_contact_*``). haptiquad's method
(unweighted pseudo-inverse of every foot and a 6-D base wrench, no stance) is evaluated on
the same residuals.

Usage: python benchmarks/bench_feet.py [robot] [logs] [pushes-per-log] [seed]
"""

from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np

import contact_residuals as cr
from contact_residuals.contacts.foot_localization import _feet_columns
from contact_residuals.contacts.foot_reactions import FootReactionSolver
from contact_residuals.contacts.known_contacts import known_contacts
from contact_residuals.contacts.localizer import contact_localizer
from contact_residuals.io.log import log_from_dict
from contact_residuals.pipeline.estimation import estimate_log
from contact_residuals.sim.scenario import parse_scenario
from contact_residuals.sim.simulator import simulate

ROBOT = sys.argv[1] if len(sys.argv) > 1 else "g1"
LOGS = int(sys.argv[2]) if len(sys.argv) > 2 else 2
PUSHES = int(sys.argv[3]) if len(sys.argv) > 3 else 12
SEED = int(sys.argv[4]) if len(sys.argv) > 4 else 0
PUSH_S, GAP_S, START_S = 0.4, 0.8, 1.0
FT_KEYS = ("ft_frames", "ft_force", "ft_moment")

#: Links pushed per robot (trunk, arms, legs).
PUSHED = {
    "g1": ["torso_link", "pelvis", "left_elbow_link", "right_elbow_link",
           "left_shoulder_yaw_link", "right_shoulder_yaw_link", "left_hip_pitch_link",
           "right_knee_link", "left_hip_yaw_link"],
}  # fmt: skip
MOTIONS = {
    "g1": [
        (f"{s}_{j}_joint", a)
        for s in ("left", "right")
        for j, a in (("hip_pitch", -0.12), ("knee", 0.24), ("ankle_pitch", -0.12))
    ],
}


def scenario(robot: cr.RobotModel, rng: np.random.Generator, weight: float) -> Any:
    cloud = contact_localizer(robot).surface_cloud
    forces = []
    for i in range(PUSHES):
        link = str(rng.choice(PUSHED[robot.name]))
        fr = robot.frame(link)
        s0, s1 = int(cloud.start[fr.body]), int(cloud.start[fr.body + 1])
        j = int(rng.integers(s0, s1))
        p = (cloud.points[j] - fr.body_p_frame) @ fr.body_R_frame
        nrm = cloud.normals[j] @ fr.body_R_frame
        d = -nrm + 0.4 * rng.normal(size=3)
        d /= np.linalg.norm(d)
        if d @ nrm > -0.5:
            d = -nrm
        mag = float(rng.uniform(0.05, 0.12)) * weight
        t0 = START_S + i * (PUSH_S + GAP_S)
        # the force is held in the world; the log's truth gives it sample by sample
        forces.append({"link": link, "point": p.tolist(), "profile": "step",
                       "value": (mag * d).tolist(), "t0": t0, "stop": t0 + PUSH_S})  # fmt: skip
    motions = [
        {"joint": j, "amplitude": a, "frequency": 0.3, "start": 0.3} for j, a in MOTIONS[robot.name]
    ]
    duration = START_S + PUSHES * (PUSH_S + GAP_S) + 0.5
    return parse_scenario(
        {"robot": robot.name, "duration": duration, "dt": 0.001, "seed": int(rng.integers(1e6)),
         "noise": {"profile": "standard"}, "motions": motions, "forces": forces},
        name=f"feet-{robot.name}",
    )  # fmt: skip


def foot_truth(robot: cr.RobotModel, raw: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    if "truth_foot_forces_world" in raw:
        return raw["truth_foot_forces_world"], raw["truth_foot_moments_world"]
    loc = contact_localizer(robot)
    T = raw["q"].shape[0]
    log = log_from_dict(raw, robot)
    f, m = np.zeros((T, log.k, 3)), np.zeros((T, log.k, 3))
    for k in range(T):
        posed = loc.pose_arrays(log.q[k], log.base_quaternion[k])
        for i, frame in enumerate(log.ft_frames):
            fr = robot.frame(frame)
            R = posed.world_R_base @ posed.body_R[fr.body] @ fr.body_R_frame
            f[k, i], m[k, i] = R @ log.ft_force[k, i], R @ log.ft_moment[k, i]
    return f, m


def haptiquad_forces(robot: cr.RobotModel, log: Any, est: dict[str, Any]) -> np.ndarray:
    """Unweighted pseudo-inverse of every foot (its 3 or 6 unknowns) and a base wrench."""
    solver = FootReactionSolver(robot, known_contacts(robot, ()).estimated)
    loc = contact_localizer(robot)
    Y = np.hstack([est["r_int"], est["r_ext_moment"], est["r_ext_force"]])
    T, nf = Y.shape[0], len(solver.frames)
    out = np.zeros((T, nf, 3))
    for k in range(T):
        posed = loc.pose_arrays(log.q[k], log.base_quaternion[k])
        A = _feet_columns(solver, posed, np.ones(nf, bool))
        base = np.vstack([-posed.G, np.eye(6)])
        x = np.linalg.pinv(np.hstack([A, base])) @ Y[k]
        o = 0
        for f in range(nf):
            fo = o + (3 if solver.fm[f] == 6 else 0)
            out[k, f] = posed.world_R_base @ x[fo : fo + 3]
            o += int(solver.fm[f])
    return out


def main() -> None:
    robot = cr.load_robot(ROBOT)
    weight = float(np.sum(robot.mass)) * 9.81
    rng = np.random.default_rng(SEED)
    stats: dict[str, list[Any]] = {k: [] for k in (
        "f_err", "f_err_hq", "cop_err", "stance_ok", "td_delay", "detected30", "false",
        "free_s", "force_rel", "within3", "body_ok", "separable", "n_push")}  # fmt: skip
    t_start = time.time()
    for log_i in range(LOGS):
        raw = simulate(scenario(robot, rng, weight), robot=robot)
        f_true, m_true = foot_truth(robot, raw)
        data = {k: v for k, v in raw.items() if k not in FT_KEYS}
        log = log_from_dict(data, robot)
        est = estimate_log(robot, log, base_state="given", localize=True, noise="standard")
        t = est["time"]
        links = raw["truth_contact_links"]
        F = raw["truth_contact_forces_world"]
        active = np.linalg.norm(F, axis=2) > 0  # (T, m)
        any_push = active.any(axis=1)
        settle = np.convolve(any_push, np.ones(300), "full")[: len(t)] > 0  # + 0.3 s after
        free = ~settle & (t > 0.5)
        # ground reactions on push-free samples, stance feet (truth normal force > 1 % weight)
        st_true = f_true[..., 2] > 0.01 * weight
        ff = est["foot_forces_world"]
        hq = haptiquad_forces(robot, log, est)
        for i in range(f_true.shape[1]):
            sel = free & st_true[:, i]
            stats["f_err"].append(ff[sel, i] - f_true[sel, i])
            stats["f_err_hq"].append(hq[sel, i] - f_true[sel, i])
            heavy = sel & (f_true[:, i, 2] > 0.2 * weight)
            if robot.foot_kind == "sole" and heavy.any():
                # CoP on the sole plane from the moment about the foot origin (world, flat)
                def cop(f: np.ndarray, m: np.ndarray) -> np.ndarray:
                    return np.stack([-m[:, 1] / f[:, 2], m[:, 0] / f[:, 2]], axis=1)

                stats["cop_err"].append(
                    cop(ff[heavy, i], est["foot_moments_world"][heavy, i])
                    - cop(f_true[heavy, i], m_true[heavy, i])
                )
        # stance outside ± 20 ms of the true transitions; touch-downs within 20 ms
        for i in range(f_true.shape[1]):
            edge = np.flatnonzero(np.diff(st_true[:, i].astype(int))) + 1
            near = np.zeros(len(t), bool)
            for e in edge:
                near[max(0, e - 20) : e + 21] = True
            ok = ~near & (t > 0.5)
            stats["stance_ok"].append(est["foot_stance"][ok, i] == st_true[ok, i])
            for e in edge:
                if st_true[e, i]:
                    seen = np.flatnonzero(est["foot_stance"][e:, i])
                    stats["td_delay"].append(seen[0] if seen.size else np.inf)
        det = est["contact_detected"]
        onsets = np.flatnonzero(np.diff(det.astype(int)) == 1) + 1
        stats["false"].append(int(np.sum(free[onsets])))
        stats["free_s"].append(float(free.sum()) * 1e-3)
        loc = contact_localizer(robot)
        for j in range(len(links)):
            on = np.flatnonzero(active[:, j])
            if on.size == 0:
                continue
            k0, k1 = on[0], on[-1]
            stats["n_push"].append(1)
            stats["detected30"].append(bool(det[k0 : k0 + 31].any()))
            fr = robot.frame(str(links[j]))
            local = fr.body_R_frame @ raw["truth_contact_points_local"][j] + fr.body_p_frame
            ks = np.arange(k0 + 50, k1 + 1, 10)
            ks = ks[det[ks]]
            sep = est["contact_separable"][ks]
            stats["separable"].append(sep)
            for k in ks[sep]:
                posed = loc.pose_arrays(raw["q"][k], raw["base_quaternion"][k],
                                        raw["base_position"][k])  # fmt: skip
                p_true = posed.to_world(posed.body_R[fr.body] @ local + posed.body_p[fr.body])
                miss = np.linalg.norm(est["contact_point_world"][k] - p_true)
                stats["within3"].append(miss < 0.03)
                stats["body_ok"].append(est["contact_body"][k] == fr.body)
                stats["force_rel"].append(
                    np.linalg.norm(est["contact_force_world"][k] - F[k, j])
                    / np.linalg.norm(F[k, j])
                )
        print(f"log {log_i + 1}/{LOGS} done ({time.time() - t_start:.0f} s)", file=sys.stderr)

    def rms_pct(errs: list[np.ndarray]) -> np.ndarray:
        e = np.concatenate(errs)
        return np.sqrt(np.mean(e**2, axis=0)) / weight * 100

    sep_all = np.concatenate(stats["separable"]) if stats["separable"] else np.zeros(0)
    n_push = sum(stats["n_push"])
    print(f"robot {robot.name} ({robot.foot_kind} feet), {LOGS} logs, "
          f"{n_push} pushes (5-12 % of the weight), standard noise, base given")  # fmt: skip
    print("ground reaction RMS per stance foot, % of weight (x, y, z):",
          np.round(rms_pct(stats["f_err"]), 2), "| haptiquad:",
          np.round(rms_pct(stats["f_err_hq"]), 2))  # fmt: skip
    if stats["cop_err"]:
        c = np.concatenate(stats["cop_err"])
        print(f"CoP RMS error (foot ≥ 20 % weight): {np.sqrt(np.mean(c**2)) * 100:.2f} cm")
    print(f"stance right outside ±20 ms: {np.mean(np.concatenate(stats['stance_ok'])) * 100:.2f} %")
    if stats["td_delay"]:
        td = np.array(stats["td_delay"])
        print(f"touch-downs seen within 20 ms: {np.mean(td <= 20) * 100:.1f} % of {td.size}")
    print(f"pushes detected within 30 ms: {np.mean(stats['detected30']) * 100:.1f} %")
    print(f"false detections: {sum(stats['false'])} in {sum(stats['free_s']):.0f} s contact-free")
    print(f"samples reported separable: {np.mean(sep_all) * 100:.1f} %")
    if stats["force_rel"]:
        fr_ = np.array(stats["force_rel"])
        print(f"force at the localized contact RMS: {np.sqrt(np.mean(fr_**2)) * 100:.1f} %")
        print(f"within 3 cm: {np.mean(stats['within3']) * 100:.1f} %, correct body: "
              f"{np.mean(stats['body_ok']) * 100:.1f} %")  # fmt: skip


if __name__ == "__main__":
    main()
