"""r_ext error (given vs estimated base) and the estimator's v0 / ω0 error around a push release."""
import pickle, sys, numpy as np
from contact_residuals.dynamics.model import load_robot
from contact_residuals.dynamics.spatial import quaternion_to_rotation
from contact_residuals.experiments import noise_benchmark as nb
from contact_residuals.contacts.detection import DetectorConfig, moving_average
from contact_residuals.observers.kalman import observer_noise_std, run_kalman_observer
from contact_residuals.pipeline.estimation import detect, BASE_STATE_SETTLE_S, base_tracker_lag

name = sys.argv[1]
parts = name.split("_"); rob = load_robot(parts[0]); t0 = float(parts[3]); hold = float(parts[4])
clean = pickle.load(open(f"/tmp/bench11/noise/{name}.pkl", "rb"))
log = nb._noisy(clean, np.random.default_rng(0))
truth = nb._truth(clean); n = rob.n
out = {}
for vname, (lg, cov, noise) in nb._variants(rob, log).items():
    kal = nb._kalman(rob, lg, noise)
    Rk, _ = run_kalman_observer(kal, *nb._args(lg))
    sigma = observer_noise_std(kal, kal.noise, DetectorConfig().smoothing)
    settle = BASE_STATE_SETTLE_S if cov is not None else 0.0
    flags, det = detect(rob, lg, Rk, sigma, cov, settle)
    out[vname] = (lg, Rk, det, flags)
    print(vname, "on M", np.round(det.on[n:n+3], 2), "F", np.round(det.on[n+3:], 2))
t = clean["time"]
lg = out["estimated"][0]
dv = lg.base_linear_velocity - clean["truth_base_linear_velocity"]
dw = lg.base_angular_velocity - clean["truth_base_angular_velocity"]
a_true = np.gradient(clean["truth_base_linear_velocity"], t, axis=0)
eg = moving_average(out["given"][1] - truth, 15)
ee = moving_average(out["estimated"][1] - truth, 15)
ddv = np.gradient(moving_average(dv, 15), t, axis=0)
m = rob.total_mass
pl = base_tracker_lag(rob, lg, 15)
nrm = np.zeros_like(ee); k0 = 200; nrm[k0:] = out["estimated"][2].normalized(out["estimated"][1][k0:])
print(" t-t0   flagE flagG | errF given      | errF est         | m d(dv)/dt       | dv mm/s         | dw mrad/s   | a_true")
for k in range(int((t0 + hold - 0.02) / 1e-3), min(len(t), int((t0 + hold + 0.3) / 1e-3)), 5):
    print(f"{t[k]-t0:.3f} {int(out['estimated'][3][k])} {int(out['given'][3][k])} | {np.array2string(eg[k, n+3:], precision=1, suppress_small=True)} | {np.array2string(ee[k, n+3:], precision=1, suppress_small=True)} | {np.array2string(pl[k, 3:], precision=1, suppress_small=True)} {np.array2string(pl[k, :3], precision=1, suppress_small=True)} {np.array2string(ee[k, n:n+3], precision=1, suppress_small=True)} max norm {nrm[k].max():.2f} | {np.array2string(dv[k]*1e3, precision=1, suppress_small=True)} | {np.array2string(dw[k]*1e3, precision=1, suppress_small=True)} | {np.array2string(a_true[k], precision=2, suppress_small=True)}")
