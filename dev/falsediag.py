"""False rises after a push release with the estimated base: which channels, why."""
import glob, pickle, sys, numpy as np
from contact_residuals.dynamics.model import load_robot
from contact_residuals.experiments import noise_benchmark as nb
from contact_residuals.contacts.detection import DetectorConfig, moving_average
from contact_residuals.observers.kalman import observer_noise_std, run_kalman_observer
from contact_residuals.pipeline.estimation import detect, BASE_STATE_SETTLE_S

robots = {n: load_robot(n) for n in ("talos", "g1")}
pat = sys.argv[1] if len(sys.argv) > 1 else "/tmp/bench11/noise/*_[0-5]?_*_1.pkl"
verbose = "-v" in sys.argv
import os
import contact_residuals.pipeline.estimation as E
if "LAG_MARGIN" in os.environ:
    E.LAG_MARGIN = float(os.environ["LAG_MARGIN"])
if "LAG_LOWPASS" in os.environ:
    E.LAG_LOWPASS = float(os.environ["LAG_LOWPASS"])
if "LAG_WINDOW" in os.environ:
    E.LAG_WINDOW_S = float(os.environ["LAG_WINDOW"])
tails = {"given": [], "estimated": []}
tot = {"given": [0, []], "estimated": [0, []]}
for path in sorted(glob.glob(pat)):
    name = path.split("/")[-1][:-4]
    parts = name.split("_"); rob = robots[parts[0]]; kind = parts[2]; t0 = float(parts[3]); hold = float(parts[4])
    if hold != 1: continue
    clean = pickle.load(open(path, "rb"))
    if nb.fell(clean) is not None:
        print(name, "FELL"); continue
    log = nb._noisy(clean, np.random.default_rng(0))
    truth = nb._truth(clean)
    res = {}
    for vname, (lg, cov, noise) in nb._variants(rob, log).items():
        kal = nb._kalman(rob, lg, noise)
        Rk, _ = run_kalman_observer(kal, *nb._args(lg))
        sigma = observer_noise_std(kal, kal.noise, DetectorConfig().smoothing)
        settle = BASE_STATE_SETTLE_S if cov is not None else 0.0
        flags, det = detect(rob, lg, Rk, sigma, cov, settle)
        t = lg.time
        r = nb._rises(flags)
        bad = [i for i in r if t[i] < t0 - 1e-9 or t[i] > t0 + hold]
        sel = (t >= t0 - 1e-9) & (t < t0 + hold)
        on = np.flatnonzero(flags & sel)
        delay = float(t[on[0]] - t0) if on.size else np.inf
        tot[vname][0] += len(bad)
        kr = int(np.searchsorted(t, t0 + hold - 1e-9))
        off = np.flatnonzero(~flags[kr:])
        tails[vname].append(float(off[0]) * lg.dt if off.size else np.inf)
        if kind != "sine": tot[vname][1].append(delay)
        res[vname] = (Rk, det, lg)
        if bad or verbose:
            msg = f"{name} {vname} delay {delay*1e3:.0f} ms"
            if bad:
                i = bad[0]
                k0 = int(np.searchsorted(t, t[0] + settle, side="left"))
                nrm = np.zeros_like(Rk); nrm[k0:] = det.normalized(Rk[k0:])
                k = i - 2  # first sample above (min_on = 3)
                ch = np.flatnonzero(nrm[k] > 1)
                n = rob.n
                lab = [("tau%d" % c if c < n else ("M" if c < n + 3 else "F") + "xyz"[(c - n) % 3]) for c in ch]
                msg += f" FALSE at t-t0 {[round(float(t[j]) - t0, 3) for j in bad]} ch {lab} norm {np.round(nrm[k, ch], 2)}"
                e = moving_average(Rk - truth, 15)
                msg += f" err/on {np.round(e[k, ch] / det.on[ch], 2)}"
            print(msg, flush=True)
    if bad and "estimated" in res:
        pass
for v, (f, d) in tot.items():
    d = np.array(d + [0.0])
    tl = np.array(tails[v])
    print(v, "flag tail after release median %.0f ms, still on at the log end (release + 0.3 s) %d / %d" % (np.median(tl) * 1e3, int(np.sum(~np.isfinite(tl))), tl.size))
    print(v, "false", f, "delay median %.1f ms max %.1f ms, >30ms %d / %d" % (np.median(d)*1e3, d.max()*1e3, int(np.sum(d > 0.03)), d.size))
