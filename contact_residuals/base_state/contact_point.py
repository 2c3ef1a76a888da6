"""Rolling and tilting feet: the stationary contact point and the level-sole gate (compiled).

A flat foot at rest keeps every sole point still, so the reference InEKF may anchor any
point of it (the F/T frame origin). A foot that rocks on its heel or toe edge (a pushed
robot) rotates about that edge: its F/T origin moves (ω × lever, mm/s) and its sole is not
level. Two rules, used by :mod:`~contact_residuals.base_state.filter_step`:

* **Contact point = centre of pressure.** The CoP from the F/T wrench (sole plane at
  ``−h`` along the F/T z axis; Kajita et al., *Introduction to Humanoid Robotics*, eq. 3.26
  with the sensor above the sole),

      c = (−(m_y + h f_x) / f_z, (m_x − h f_y) / f_z, −h)   (F/T frame),

  lies on the contact edge of a rolling foot (the only still points) and anywhere inside
  the sole of a flat one. The foot's kinematics row is moved from the F/T origin to c
  (0_p_c = 0_p_F + 0_R_F c, 0_v_c = 0_v_F + ω_F × 0_R_F c), and an anchored foot's state
  d_k follows c through the foot: d_k ← d_k + R I_R_F (c_t − c_{t−1}), the exact relation
  for a rigid foot, so that the innovation of a flat foot is the reference one whatever the
  CoP does, and that of a rolling foot is the edge's.
* **Rolling gate.** The sole-normal measurement ("sole normal = world up") and the foot's
  angular-rate fusion assume a flat foot. A foot whose world tilt rate (horizontal part of
  R (ω̃ − b_g) + R I_R_0 (ω_F − ω_I), encoders + gyro, low-passed over ``tau``, exactly
  discretized: 1 − e^(−dt/τ) at any dt) exceeds ``rate`` rad/s (or 3 σ of its own noise,
  if more) is rolling; it is left out
  of both until ``hold`` s after its last excess.

State per foot (``ROLL_STATE`` floats, after the filter state): c_{t−1} (3) | c_t (3) |
low-passed tilt rate (2) | hold (remaining s) | stance age (s). A foot is taken as flat for
its first ``settle`` s of stance (the log's start: the filter initializes from level
stance feet with an unknown gyro bias). Parameters: ``ROLL_PARAMETERS`` floats
after the filter parameters (``R_*`` indices).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from contact_residuals.dynamics import kernels as K

__all__ = [
    "ROLL_STATE",
    "ROLL_PARAMETERS",
    "R_COP",
    "R_SOLE",
    "R_CMAX",
    "R_RATE",
    "R_TAU",
    "R_HOLD",
    "R_WN_V",
    "R_WN_ROLL",
    "R_SETTLE",
    "R_RATE_NOISE",
    "contact_points",
    "follow_contact_points",
    "rolling_update",
    "countdown",
]

ROLL_STATE = 10
ROLL_PARAMETERS = 10
#: parameter indices: use the CoP (1/0) | sole plane depth h below the F/T origin (m) |
#: CoP clamp radius (m) | tilt-rate threshold (rad/s) | its low-pass time constant (s) |
#: hold after the last excess (s) | natural frequency (rad/s, 0: off) of the output
#: tracker on v0 (separate from ω0's: the base of a rocking robot accelerates fast, and v0,
#: unlike the raw gyro, carries little white noise) | factor on the ω0 tracker's natural
#: frequency while a stance foot rolls | seconds after the start of a stance in which the foot
#: is taken as flat (the filter starts from level stance feet, its gyro bias unknown)
#: | per-sample white noise (rad/s) of a foot's world tilt rate (gyro and encoders)
R_COP, R_SOLE, R_CMAX, R_RATE, R_TAU, R_HOLD, R_WN_V, R_WN_ROLL, R_SETTLE, R_RATE_NOISE = range(10)


@njit(inline="always", cache=True)
def countdown(remaining, dt):  # type: ignore[no-untyped-def]
    """A hold's remaining time (s) after a step of ``dt`` s, 0 once it is (within 1 ns) over:
    holds count time, not samples, so that they last as long at any rate and across gaps."""
    r = remaining - dt
    return r if r > 1e-9 else 0.0


@njit(cache=True, fastmath=K.FASTMATH)
def contact_points(kin, ftf, ftm, k, rp, rs):  # type: ignore[no-untyped-def]
    """Move each foot's kinematics row (F/T origin) to its contact point c_t.

    Args:
        kin: (1 + k, 18) rows of :func:`~.kinematics.frame_kinematics` (0: IMU, 1 + j:
            foot j's F/T frame: 0_R_F | 0_p_F | ω_F | v_F, F0); rows 1..k updated in place.
        ftf, ftm: (k, 3) F/T force and moment (the floor on the foot), sensor frames.
        k: number of feet; rp: (ROLL_PARAMETERS,) parameters.
        rs: (k * ROLL_STATE,) rolling state; c_t written to its slots 3:6.
    """
    h = rp[R_SOLE]
    cmax = rp[R_CMAX]
    for j in range(k):
        c0, c1, c2 = 0.0, 0.0, -h
        fz = ftf[j, 2]
        if rp[R_COP] > 0.5 and fz > 0.0:
            c0 = -(ftm[j, 1] + h * ftf[j, 0]) / fz
            c1 = (ftm[j, 0] - h * ftf[j, 1]) / fz
            r = np.sqrt(c0 * c0 + c1 * c1)
            if r > cmax:
                c0 *= cmax / r
                c1 *= cmax / r
        o = ROLL_STATE * j
        rs[o + 3], rs[o + 4], rs[o + 5] = c0, c1, c2
        row = kin[1 + j]
        d0, d1, d2 = K.rot(row[0:9], c0, c1, c2)
        e0, e1, e2 = K.cross(row[12], row[13], row[14], d0, d1, d2)
        row[9] += d0
        row[10] += d1
        row[11] += d2
        row[15] += e0
        row[16] += e1
        row[17] += e2


@njit(cache=True, fastmath=K.FASTMATH)
def follow_contact_points(xs, kin, k, anchored, rs):  # type: ignore[no-untyped-def]
    """d_k ← d_k + R I_R_F (c_t − c_{t−1}) for the anchored feet, then c_{t−1} ← c_t.

    Args:
        xs: filter state (R world_R_I at 0:9, d_k at 15 + 3k); kin: the rows of
            :func:`contact_points`; anchored: offset in xs of the K anchor flags.
        rs: (k * ROLL_STATE,) rolling state.
    """
    RI = kin[0, 0:9]
    R = xs[0:9]
    for j in range(k):
        o = ROLL_STATE * j
        if xs[anchored + j] > 0.5:
            d0, d1, d2 = rs[o + 3] - rs[o], rs[o + 4] - rs[o + 1], rs[o + 5] - rs[o + 2]
            if d0 != 0.0 or d1 != 0.0 or d2 != 0.0:
                a0, a1, a2 = K.rot(kin[1 + j, 0:9], d0, d1, d2)  # F0
                b0, b1, b2 = K.rot_t(RI, a0, a1, a2)  # I
                w0, w1, w2 = K.rot(R, b0, b1, b2)  # world
                x = 15 + 3 * j
                xs[x] += w0
                xs[x + 1] += w1
                xs[x + 2] += w2
        rs[o], rs[o + 1], rs[o + 2] = rs[o + 3], rs[o + 4], rs[o + 5]


@njit(cache=True, fastmath=K.FASTMATH)
def rolling_update(xs, kin, gyro, k, dt, rp, rs, stance):  # type: ignore[no-untyped-def]
    """Low-passed world tilt rate of each foot and its rolling hold counter.

    Args:
        xs: filter state (R at 0:9, b_g at 15 + 3k, the K stance flags at ``stance``);
            kin: (1 + k, 18) kinematics rows.
        gyro: (3,) IMU frame (rad/s); k: number of feet; dt: sample period (s).
        rp: (ROLL_PARAMETERS,) parameters; rs: (k * ROLL_STATE,) rolling state (updated).
    """
    R = xs[0:9]
    RI = kin[0, 0:9]
    xb = 15 + 3 * k
    g0, g1, g2 = gyro[0] - xs[xb], gyro[1] - xs[xb + 1], gyro[2] - xs[xb + 2]
    al = 1.0 - np.exp(-dt / rp[R_TAU])  # exact first-order low-pass for any dt
    # the threshold, or 3 σ of the low-passed rate's own noise if above (a real robot's gyro
    # and quantized encoders: iCub's feet read 0.01 rad/s standing still at 100 Hz)
    lim = max(rp[R_RATE] * rp[R_RATE], 9.0 * rp[R_RATE_NOISE] ** 2 * al / (2.0 - al))
    for j in range(k):
        o = ROLL_STATE * j
        f = kin[1 + j]
        r0, r1, r2 = K.rot_t(RI, f[12] - kin[0, 12], f[13] - kin[0, 13], f[14] - kin[0, 14])
        w0, w1, _ = K.rot(R, g0 + r0, g1 + r1, g2 + r2)
        rs[o + 6] += al * (w0 - rs[o + 6])
        rs[o + 7] += al * (w1 - rs[o + 7])
        rs[o + 9] = rs[o + 9] + dt if xs[stance + j] > 0.5 else 0.0
        if rs[o + 9] > rp[R_SETTLE] and rs[o + 6] * rs[o + 6] + rs[o + 7] * rs[o + 7] > lim:
            rs[o + 8] = rp[R_HOLD]
        elif rs[o + 8] > 0.0:
            rs[o + 8] = countdown(rs[o + 8], dt)
