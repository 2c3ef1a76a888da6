"""Calibration benchmark (issue 13): a perturbed "true" Talos in MuJoCo, the nominal URDF given
to the estimator, calibration on a 60 s contact-free log, figures on separate test logs.

True robot: every link mass × (1 ± 10 %), CoMs moved by 1 cm, principal inertias ± 10 %,
joint friction 0.5 N·m·s/rad + 0.3 N·m Coulomb, F/T offsets U(±3 N) / U(±0.2 N·m) per
component. Logs: standing, squatting, lateral sway, arm/torso/head waving
(:func:`contact_residuals.sim.motion.whole_body_motion`).

Prints (and writes ``OUT/results.json``):

* calibration time (60 s at 1 kHz, standard noise);
* the contact-free residual floor (first-order residuals, K = 50 s⁻¹) on a noise-free test
  log of the true robot: r_int RMS over all joints and |r_ext| force RMS, for the nominal
  URDF, the true inertias only, the true robot (inertias, friction, offsets) and the
  calibrated directory;
* false detections over 60 s of contact-free motion (standard noise), nominal vs calibrated;
* single-contact localization within 3 cm on the true robot (standing, random pushes
  10-50 N, standard noise), nominal vs calibrated;
* identified vs true parameters.

Usage: ``python benchmarks/bench_calibration.py [--out out/bench_calibration] [--pushes 60]``
"""

from __future__ import annotations

import os

# One BLAS thread: on a shared, oversubscribed machine OpenBLAS's threads make a 406×406
# eigh take seconds instead of milliseconds (set the variable to override).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

import contact_residuals as cr
from contact_residuals.calibration import calibrate, write_calibration
from contact_residuals.calibration.consistency import inertia_from_params, robot_parameters
from contact_residuals.calibration.identification import body_links
from contact_residuals.contacts.detection import contact_intervals
from contact_residuals.contacts.localizer import ContactLocalizer
from contact_residuals.contacts.log_localization import localize_log
from contact_residuals.contacts.sampling import sample_surface_contacts
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.io.log import log_from_dict, read_log, write_log
from contact_residuals.pipeline.estimation import estimate_log, run_on_log
from contact_residuals.sim import ForceProfile, ForceSpec, Simulator
from contact_residuals.sim.model_error import true_robot_model
from contact_residuals.sim.motion import whole_body_motion
from contact_residuals.sim.scenario import parse_scenario

MODEL_ERROR = {
    "seed": 1,
    "mass": 0.1,
    "com": 0.01,
    "inertia": 0.1,
    "viscous": 0.5,
    "coulomb": 0.3,
    "ft_force_offset": 3.0,
    "ft_moment_offset": 0.2,
}


def simulate_motion(
    path: Path, duration: float, motion_seed: int, noise: str, still: float = 1.0
) -> dict[str, Any]:
    if path.exists():
        return dict(np.load(path, allow_pickle=False))
    doc = {
        "robot": "talos",
        "duration": duration,
        "seed": motion_seed,
        "noise": {"profile": noise},
        "model_error": MODEL_ERROR,
    }
    sim = Simulator(parse_scenario(doc, name=path.stem))
    sim.hook = whole_body_motion(sim.robot, sim.q_standing, seed=motion_seed, still=still)
    log = sim.run()
    write_log(path, log)
    return log


def floor(robot: RobotModel, log: Any, skip: float = 0.5) -> tuple[float, float]:
    """r_int RMS over all joints and |r_ext force| RMS of the first-order residuals."""
    obs = cr.ResidualObserver(
        robot, log.dt, 50.0, 50.0, ft_frames=log.ft_frames, torque_hold="previous"
    )
    R = run_on_log(obs, log)
    sel = log.time >= log.time[0] + skip
    n = robot.n
    ri = R[sel, :n]
    fe = R[sel, n + 3 :]
    return float(np.sqrt(np.mean(ri**2))), float(np.sqrt(np.mean(np.sum(fe**2, axis=1))))


def false_detections(robot: RobotModel, log: Any) -> int:
    est = estimate_log(robot, log, classical=False, localize=True, torque_hold="previous")
    return len(contact_intervals(est["contact_detected"], log.time))


def push_runs(
    nominal: RobotModel, out: Path, pushes: int, seed: int, chunk: int = 10
) -> list[tuple[dict[str, Any], list[Any], list[float]]]:
    """Standing true robot, random single pushes (the localization benchmark's protocol)."""
    loc = ContactLocalizer(nominal)
    rng = np.random.default_rng(seed)
    feet = {nominal.frame(f).body for f in nominal.feet if f}
    bodies = [int(b) for b in np.flatnonzero(loc.body_ok) if b not in feet]
    hold, gap, t_cal = 0.5, 0.4, 1.0
    runs = []
    done = 0
    idx = 0
    while done < pushes:
        cnt = min(chunk, pushes - done)
        path = out / f"push_{seed}_{idx}.npz"
        doc: dict[str, Any] = {
            "robot": "talos",
            "duration": 0.002,
            "seed": seed + idx,
            "noise": {"profile": "standard"},
            "model_error": MODEL_ERROR,
            "controller": {"torque_limit": False},
        }
        sc = parse_scenario(doc, name="push")
        sim0 = Simulator(sc)
        s0 = sim0.step()
        posed = loc.pose_arrays(s0["q"], s0["base_quaternion"], s0["base_position"])
        specs, events, onsets = [], [], []
        t = t_cal
        for _ in range(cnt):
            c = sample_surface_contacts(loc, posed, rng, 1, bodies=bodies)[0]
            f_world = posed.world_R_base @ c.force_base
            prof = ForceProfile("step", f_world, np.zeros(3), t0=t, stop=t + hold)
            specs.append(ForceSpec(c.link, c.point_link, prof))
            events.append(c)
            onsets.append(t)
            t += hold + gap
        if path.exists():
            log = dict(np.load(path, allow_pickle=False))
        else:
            sim = Simulator(sc.with_(duration=t, forces=tuple(specs)))
            log = sim.run()
            write_log(path, log)
        z = np.asarray(log["base_position"])[:, 2]
        idx += 1
        if z.min() < z[0] - 0.05:
            continue  # the robot fell: other pushes instead
        runs.append((log, events, onsets))
        done += cnt
    return runs


def localization_rate(robot: RobotModel, runs: list[Any], nominal: RobotModel) -> dict[str, float]:
    loc = ContactLocalizer(robot)
    loc_true = ContactLocalizer(nominal)
    errs, links = [], []
    for log, events, onsets in runs:
        lg = log_from_dict(log, robot)
        obs = cr.ResidualObserver(
            robot, lg.dt, 50.0, 50.0, ft_frames=lg.ft_frames, torque_hold="previous"
        )
        R = cr.run_observers(
            obs,
            lg.time,
            lg.q,
            lg.dq,
            lg.base_quaternion,
            lg.base_angular_velocity,
            lg.base_linear_velocity,
            lg.tau_motor,
            lg.ft_force,
            lg.ft_moment,
        )
        dt = lg.dt
        ends = [int(round((t0 + 0.5) / dt)) - 1 for t0 in onsets]
        est = localize_log(
            robot, log, R[:, : robot.n], R[:, robot.n :], window=0.15, samples=ends, localizer=loc
        )
        for c, k in zip(events, ends, strict=True):
            posed = loc_true.pose_arrays(
                log["q"][k], log["base_quaternion"][k], log["base_position"][k]
            )
            fr = nominal.frame(c.link)
            pb = fr.body_R_frame @ c.point_link + fr.body_p_frame
            p_true = posed.to_world(posed.body_R[fr.body] @ pb + posed.body_p[fr.body])
            p_est = est["contact_point_world"][k]
            errs.append(
                float(np.linalg.norm(p_est - p_true)) if np.all(np.isfinite(p_est)) else np.inf
            )
            links.append(est["contact_link"][k] == c.link)
    e = np.array(errs)
    return {
        "n": int(e.size),
        "within_3cm": float(np.mean(e < 0.03)),
        "within_2cm": float(np.mean(e < 0.02)),
        "correct_link": float(np.mean(links)),
        "median_error_mm": float(np.median(e) * 1e3),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/bench_calibration")
    ap.add_argument("--pushes", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    nominal = cr.load_robot("talos")
    res: dict[str, Any] = {}

    t0 = time.time()
    cal_log = simulate_motion(out / "cal60.npz", 60.0, 0, "standard", still=0.0)
    simulate_motion(out / "test_floor.npz", 20.0, 5, "none")
    simulate_motion(out / "test_fd60.npz", 60.0, 7, "standard")
    print(f"simulated logs in {time.time() - t0:.0f} s", file=sys.stderr)
    cal = read_log(out / "cal60.npz", nominal)
    t0, c0 = time.perf_counter(), time.process_time()
    result = calibrate(nominal, [cal], torque_hold="previous")
    res["calibrate_seconds"] = time.perf_counter() - t0
    res["calibrate_cpu_seconds"] = time.process_time() - c0
    write_calibration(result, out / "cal_dir", ["cal60.npz"])
    calibrated = cr.load_robot(str(out / "cal_dir"))
    meta = json.loads(str(cal_log["metadata"][()]))
    truth = true_robot_model(nominal, meta, out)
    res["rank"] = result.rank
    res["parameters"] = len(result.parameter_names)
    res["dropped"] = [(d.start, d.stop) for d in result.dropped]

    # residual floor on the noise-free test log of the true robot
    fl = read_log(out / "test_floor.npz", nominal)
    models = {
        "nominal URDF": nominal,
        "true inertias, friction/offsets unknown": replace(truth, calibration=None),
        "true robot": truth,
        "calibrated": calibrated,
    }
    res["floor"] = {k: floor(m, fl) for k, m in models.items()}

    # false detections over 60 s of contact-free motion (standard noise)
    fdl = read_log(out / "test_fd60.npz", nominal)
    res["false_detections_60s"] = {
        k: false_detections(models[k], fdl) for k in ("nominal URDF", "calibrated", "true robot")
    }

    # localization on the true robot
    runs = push_runs(nominal, out, args.pushes, args.seed)
    res["localization"] = {
        k: localization_rate(models[k], runs, nominal) for k in ("nominal URDF", "calibrated")
    }

    # identified vs true
    pi_true = robot_parameters(truth.mass, truth.com, truth.inertia_com)
    m0, c0, _ = inertia_from_params(result.params_prior)
    m1, c1, _ = inertia_from_params(result.params)
    mt, ct, _ = inertia_from_params(pi_true)
    names = body_links(nominal)
    res["bodies"] = [
        {
            "link": names[b],
            "mass_nominal": float(m0[b]),
            "mass_true": float(mt[b]),
            "mass_identified": float(m1[b]),
            "com_err_nominal_mm": float(np.linalg.norm(c0[b] - ct[b]) * 1e3),
            "com_err_identified_mm": float(np.linalg.norm(c1[b] - ct[b]) * 1e3),
        }
        for b in range(nominal.nbodies)
    ]
    res["total_mass"] = [float(m0.sum()), float(mt.sum()), float(m1.sum())]
    # identifiable combinations: error of V_rᵀ z (prior-scaled) before/after
    ex = result.extra
    cols, sigma, lam = ex["free_columns"], ex["sigma"], ex["eigenvalues"]
    th_true = np.concatenate(
        [
            pi_true.reshape(-1),
            truth.calibration.viscous,
            truth.calibration.coulomb,
            np.concatenate(
                [
                    np.concatenate(
                        [truth.calibration.ft_offsets[f][1], truth.calibration.ft_offsets[f][0]]
                    )
                    for f in result.ft_frames
                ]
            ),
        ]
    )
    th0 = np.concatenate(
        [result.params_prior.reshape(-1), np.zeros(th_true.size - result.params_prior.size)]
    )
    th1 = ex["theta"]
    res["friction"] = {
        "viscous_true": truth.calibration.viscous.tolist(),
        "viscous_identified": result.viscous.tolist(),
        "coulomb_true": truth.calibration.coulomb.tolist(),
        "coulomb_identified": result.coulomb.tolist(),
        "joints": list(nominal.joint_names),
    }
    res["ft_offsets"] = {
        f: {
            "true_force": truth.calibration.ft_offsets[f][0].tolist(),
            "identified_force": result.ft_force_offset[s].tolist(),
            "true_moment": truth.calibration.ft_offsets[f][1].tolist(),
            "identified_moment": result.ft_moment_offset[s].tolist(),
        }
        for s, f in enumerate(result.ft_frames)
    }
    del cols, sigma, lam, th0, th1
    (out / "results.json").write_text(json.dumps(res, indent=1))

    print(
        f"calibrate: {res['calibrate_seconds']:.1f} s wall, {res['calibrate_cpu_seconds']:.1f} s "
        f"CPU for 60 s at 1 kHz; rank {res['rank']} of {res['parameters']}; "
        f"dropped {res['dropped']}"
    )
    print("\n| model | r_int RMS (N m) | abs r_ext force RMS (N) |\n|---|---|---|")
    for k, (a, b) in res["floor"].items():
        print(f"| {k} | {a:.4f} | {b:.3f} |")
    print("\nfalse detections over 60 s:", res["false_detections_60s"])
    print("localization (true robot):", json.dumps(res["localization"]))
    print("total mass nominal/true/identified:", res["total_mass"])
    b = res["bodies"]
    dm0 = np.array([x["mass_nominal"] - x["mass_true"] for x in b])
    dm1 = np.array([x["mass_identified"] - x["mass_true"] for x in b])
    dc0 = np.array([x["com_err_nominal_mm"] for x in b])
    dc1 = np.array([x["com_err_identified_mm"] for x in b])
    print(
        f"body masses: RMS error nominal {np.sqrt(np.mean(dm0**2)):.3f} kg, identified "
        f"{np.sqrt(np.mean(dm1**2)):.3f} kg; CoM error median nominal {np.median(dc0):.1f} mm, "
        f"identified {np.median(dc1):.1f} mm"
    )
    print("\n| body | mass nominal | true | identified | CoM err nominal / identified (mm) |")
    print("|---|---|---|---|---|")
    for x in b:
        print(
            f"| {x['link']} | {x['mass_nominal']:.3f} | {x['mass_true']:.3f} | "
            f"{x['mass_identified']:.3f} | {x['com_err_nominal_mm']:.1f} / "
            f"{x['com_err_identified_mm']:.1f} |"
        )
    fr = res["friction"]
    print("\n| joint | viscous true / identified | Coulomb true / identified |\n|---|---|---|")
    for j, name in enumerate(fr["joints"]):
        print(
            f"| {name} | {fr['viscous_true'][j]:.2f} / {fr['viscous_identified'][j]:.3f} | "
            f"{fr['coulomb_true'][j]:.2f} / {fr['coulomb_identified'][j]:.3f} |"
        )
    for f, v in res["ft_offsets"].items():
        print(
            f"{f}: force offset true {np.round(v['true_force'], 2).tolist()} identified "
            f"{np.round(v['identified_force'], 2).tolist()}; moment true "
            f"{np.round(v['true_moment'], 3).tolist()} identified "
            f"{np.round(v['identified_moment'], 3).tolist()}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
