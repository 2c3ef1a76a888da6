"""False rises on contact-free logs with the estimated base: the cached 60 s standing logs of
benchmark-noise and the *-imu-standing / *-imu-squat scenarios (several seeds)."""
import glob, pickle, sys, numpy as np
import contact_residuals.pipeline.estimation as E
from contact_residuals.dynamics.model import load_robot
from contact_residuals.experiments import noise_benchmark as nb
from contact_residuals.contacts.detection import DetectorConfig
from contact_residuals.observers.kalman import observer_noise_std, run_kalman_observer
from contact_residuals.sim import load_scenario, simulate
from contact_residuals.io.log import log_from_dict

robots = {n: load_robot(n) for n in ("talos", "g1")}
margins = (0.0, E.LAG_MARGIN)


def rises(rob, log, label):
    out = []
    for vname, (lg, cov, noise) in nb._variants(rob, log).items():
        kal = nb._kalman(rob, lg, noise)
        Rk, _ = run_kalman_observer(kal, *nb._args(lg))
        sigma = observer_noise_std(kal, kal.noise, DetectorConfig().smoothing)
        for m in margins if cov is not None else (0.0,):
            E.LAG_MARGIN = m
            settle = E.BASE_STATE_SETTLE_S if cov is not None else 0.0
            flags, det = E.detect(rob, lg, Rk, sigma, cov, settle)
            r = nb._rises(flags)
            if m:
                ratio = det.normalized(np.zeros_like(Rk[200:]) + det.bias)  # 0 everywhere
                on_k = np.sqrt(det.on**2 + (det.config.n_sigma * det.transient[: Rk.shape[0] - 200]) ** 2)
                q = np.percentile(on_k[:, -6:] / det.on[-6:], [50, 99], axis=0)
                out.append("on_k/on r_ext median " + str(np.round(q[0], 2).tolist()) + " p99 " + str(np.round(q[1], 2).tolist()))
            out.append(f"{vname}{'' if cov is None else f' margin {m:g}'}: {r.size} rises"
                       + (f" at {np.round(lg.time[r], 3).tolist()}" if r.size else ""))
    print(label, "|", "; ".join(out), flush=True)


for path in sorted(glob.glob("/tmp/bench11/noise/*_quiet_60.pkl")) if "--no-cached" not in sys.argv else []:
    rob = robots[path.split("/")[-1].split("_")[0]]
    rises(rob, nb._noisy(pickle.load(open(path, "rb")), np.random.default_rng(0)), path)
dur = float(sys.argv[1]) if len(sys.argv) > 1 and sys.argv[1][0] != '-' else 6.0
for seed in (0, 1, 2):
    for r in ("talos", "g1"):
        for s in ("imu-standing", "imu-squat"):
            sc = load_scenario(f"{r}-{s}").with_(duration=dur, seed=seed)
            lg = log_from_dict(simulate(sc, robot=robots[r]), robots[r])
            res = []
            for m in margins:
                E.LAG_MARGIN = m
                out = E.estimate_log(robots[r], lg, localize=True, noise="standard",
                                     classical=False, base_state="imu")
                f = out["contact_detected"]
                rr = nb._rises(f)
                res.append(f"margin {m:g}: {rr.size} rises" + (f" at {np.round(lg.time[rr], 3).tolist()}" if rr.size else ""))
            print(f"{r}-{s} seed {seed} {dur:g} s |", "; ".join(res), flush=True)
