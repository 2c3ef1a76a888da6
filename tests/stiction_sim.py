"""A still UR10 held by a PD position controller, pushed by hand at tool0, with Karnopp
stick-slip friction in every joint (Pinocchio dynamics, test helper): stiction holds the arm
at an offset after a push."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pinocchio as pin

Q0 = np.array([0.3, -1.2, 1.3, -1.6, -1.5, 0.2])
KP = np.array([900.0, 900.0, 500.0, 120.0, 120.0, 120.0])
KD = np.array([80.0, 80.0, 40.0, 6.0, 6.0, 6.0])
FS = np.array([12.0, 14.0, 8.0, 2.5, 2.5, 2.5])  # static friction, N m
FC = 0.8 * FS  # kinetic (Coulomb), N m
VISC = np.array([4.0, 4.0, 2.0, 0.5, 0.5, 0.5])
V_EPS = 1e-3


def _bump(t: float, t0: float, width: float, plateau: float = 0.0) -> float:
    """A raised-cosine push of ``width`` s, held at its peak for ``plateau`` s mid-way."""
    half = 0.5 * width
    if t < t0 or t > t0 + width + plateau:
        return 0.0
    if t0 + half <= t <= t0 + half + plateau:
        return 1.0
    u = t - t0 if t < t0 + half else t - t0 - plateau
    return float(0.5 - 0.5 * np.cos(2 * np.pi * u / width))


def simulate_pushes(
    urdf: str,
    pushes: tuple[tuple[float, float, np.ndarray, float], ...],
    duration: float,
    dt: float = 2e-3,
    log_every: int = 5,
    seed: int = 0,
    noise: bool = True,
) -> SimpleNamespace:
    """pushes: (start s, width s, peak force (3,) world N, plateau s) at tool0. Returns the log at
    dt · log_every (time, q, dq, tau_motor = the drive's torque) and the truth (push force
    magnitude per logged sample)."""
    pm = pin.buildModelFromUrdf(urdf)
    data = pm.createData()
    tool = pm.getFrameId("tool0")
    n = pm.nv
    q, v = Q0.copy(), np.zeros(n)
    rng = np.random.default_rng(seed)
    rows: list[tuple[float, np.ndarray, np.ndarray, np.ndarray, float]] = []
    steps = int(round(duration / dt))
    for k in range(steps + 1):
        t = k * dt
        M = pin.crba(pm, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        h = pin.nonLinearEffects(pm, data, q, v)
        g = pin.computeGeneralizedGravity(pm, data, q)
        tau_m = g + KP * (Q0 - q) - KD * v
        f = np.zeros(3)
        for t0, width, peak, plateau in pushes:
            f = f + _bump(t, t0, width, plateau) * np.asarray(peak, dtype=float)
        pin.computeJointJacobians(pm, data, q)
        J = pin.getFrameJacobian(pm, data, tool, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
        tau_app = tau_m + J.T @ f
        stuck = np.abs(v) < V_EPS
        sign = np.sign(v)
        for _ in range(n + 1):  # Karnopp: stuck joints need |friction| <= FS
            free = ~stuck
            tau_f = np.where(free, -(FC * sign + VISC * v), 0.0)
            a = np.zeros(n)
            if free.any():
                Mff = M[np.ix_(free, free)]
                a[free] = np.linalg.solve(Mff, (tau_app - h + tau_f)[free])
            need = M @ a - tau_app + h  # friction that keeps the stuck joints still
            excess = np.where(stuck, np.abs(need) - FS, -np.inf)
            j = int(np.argmax(excess))
            if excess[j] <= 0:
                break
            stuck[j] = False
            sign[j] = -np.sign(need[j])  # it slips the way the other torques push it
        a[stuck] = 0.0
        v_new = v + dt * a
        # friction cannot reverse a velocity within a step: it stops the joint (Karnopp)
        crossed = ~stuck & (np.sign(v_new) != sign) & (sign != 0)
        v = np.where(stuck | crossed, 0.0, v_new)
        q = q + dt * v
        if k % log_every == 0:
            rows.append((t, q.copy(), v.copy(), tau_m.copy(), float(np.linalg.norm(f))))
    time = np.array([r[0] for r in rows])
    qs = np.array([r[1] for r in rows])
    dqs = np.array([r[2] for r in rows])
    taus = np.array([r[3] for r in rows])
    if noise:
        qs = qs + rng.normal(0, 1e-4, qs.shape)
        dqs = dqs + rng.normal(0, 1e-3, dqs.shape)
        taus = taus + rng.normal(0, 0.05, taus.shape)
    T = time.size
    return SimpleNamespace(
        time=time, q=qs, dq=dqs, tau_motor=taus, push=np.array([r[4] for r in rows]),
        offset=Q0 - np.array([r[1] for r in rows]),
        base_quaternion=np.tile([0.0, 0.0, 0.0, 1.0], (T, 1)),
        base_angular_velocity=np.zeros((T, 3)), base_linear_velocity=np.zeros((T, 3)),
        ft_force=np.zeros((T, 0, 3)), ft_moment=np.zeros((T, 0, 3)),
    )  # fmt: skip
