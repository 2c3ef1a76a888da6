"""Leg and IMU kinematics for the base state estimator (compiled, allocation free).

Poses and base-relative velocities of the bodies on the chains from the root (F0) to a
set of frames (the IMU frame and the feet), by the forward recursion of RBDA §4.1 on the
project's packed tree (``RobotModel.tree_int`` / ``tree_float``, see ``_kernels``).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

from contact_residuals.dynamics import kernels as K
from contact_residuals.dynamics.model import RobotModel

__all__ = ["chain_bodies", "frame_kinematics", "KIN_COLUMNS"]

#: Work columns per body: E (9) | r (3) | 0_R_i (9) | 0_p_i (3) | ω_i (3) | v_i (3).
KIN_COLUMNS = 30
_E, _R, _RR, _P, _W, _V = 0, 9, 12, 21, 24, 27


def chain_bodies(robot: RobotModel, bodies: list[int]) -> NDArray[np.int64]:
    """Sorted body indices on the paths root → each of ``bodies`` (root excluded).

    The tree is topologically ordered (λ(i) < i), so the sorted list is a valid
    recursion order.
    """
    need: set[int] = set()
    for b in bodies:
        while b > 0:
            need.add(int(b))
            b = int(robot.parent[b])
    return np.array(sorted(need), dtype=np.int64)


@njit(cache=True, fastmath=K.FASTMATH)
def frame_kinematics(ti, tf, chain, fbody, fR, fp, q, dq, work, out):  # type: ignore[no-untyped-def]
    """Pose and base-relative velocity of m frames in F0 (RBDA §4.1 forward pass).

    Args:
        ti, tf: packed tree; chain: bodies to visit (sorted, see :func:`chain_bodies`).
        fbody: (m,) body of each frame; fR (m, 9) body_R_frame row-major; fp (m, 3)
            body_p_frame.
        q, dq: joint positions and velocities (n,).
        work: (nb, KIN_COLUMNS) scratch.
        out: (m, 18) per frame: 0_R_F (9, row-major) | 0_p_F (3) | ω_F (3) | v_F (3), the
            last two the angular velocity of the frame and the velocity of its origin
            relative to F0 (base held still), in F0.
    """
    for c in range(KIN_COLUMNS):
        work[0, c] = 0.0
    work[0, _RR] = 1.0
    work[0, _RR + 4] = 1.0
    work[0, _RR + 8] = 1.0
    for idx in range(chain.shape[0]):
        i = chain[idx]
        lam = ti[i, 0]
        K.jcalc(ti, tf, i, q[i - 1], work[i, _E : _E + 9], work[i, _R : _R + 3])
        E = work[i, _E : _E + 9]
        r = work[i, _R : _R + 3]
        Rl = work[lam, _RR : _RR + 9]
        Ri = work[i, _RR : _RR + 9]
        # 0_R_i = 0_R_λ E_iᵀ ; 0_p_i = 0_p_λ + 0_R_λ r_i
        for a in range(3):
            for b in range(3):
                Ri[3 * a + b] = (
                    Rl[3 * a] * E[3 * b]
                    + Rl[3 * a + 1] * E[3 * b + 1]
                    + Rl[3 * a + 2] * E[3 * b + 2]
                )
        d0, d1, d2 = K.rot(Rl, r[0], r[1], r[2])
        work[i, _P] = work[lam, _P] + d0
        work[i, _P + 1] = work[lam, _P + 1] + d1
        work[i, _P + 2] = work[lam, _P + 2] + d2
        wl0, wl1, wl2 = work[lam, _W], work[lam, _W + 1], work[lam, _W + 2]
        c0, c1, c2 = K.cross(wl0, wl1, wl2, d0, d1, d2)
        qd = dq[i - 1]
        sa0, sa1, sa2 = K.rot(Ri, tf[i, 0] * qd, tf[i, 1] * qd, tf[i, 2] * qd)
        sl0, sl1, sl2 = K.rot(Ri, tf[i, 3] * qd, tf[i, 4] * qd, tf[i, 5] * qd)
        work[i, _W] = wl0 + sa0
        work[i, _W + 1] = wl1 + sa1
        work[i, _W + 2] = wl2 + sa2
        work[i, _V] = work[lam, _V] + c0 + sl0
        work[i, _V + 1] = work[lam, _V + 1] + c1 + sl1
        work[i, _V + 2] = work[lam, _V + 2] + c2 + sl2
    for f in range(fbody.shape[0]):
        b = fbody[f]
        Rb = work[b, _RR : _RR + 9]
        for a in range(3):
            for c in range(3):
                out[f, 3 * a + c] = (
                    Rb[3 * a] * fR[f, c]
                    + Rb[3 * a + 1] * fR[f, 3 + c]
                    + Rb[3 * a + 2] * fR[f, 6 + c]
                )
        o0, o1, o2 = K.rot(Rb, fp[f, 0], fp[f, 1], fp[f, 2])
        out[f, 9] = work[b, _P] + o0
        out[f, 10] = work[b, _P + 1] + o1
        out[f, 11] = work[b, _P + 2] + o2
        w0, w1, w2 = work[b, _W], work[b, _W + 1], work[b, _W + 2]
        c0, c1, c2 = K.cross(w0, w1, w2, o0, o1, o2)
        out[f, 12] = w0
        out[f, 13] = w1
        out[f, 14] = w2
        out[f, 15] = work[b, _V] + c0
        out[f, 16] = work[b, _V + 1] + c1
        out[f, 17] = work[b, _V + 2] + c2
