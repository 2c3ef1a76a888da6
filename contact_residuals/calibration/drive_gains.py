"""Drive gains (motor current → joint torque) identified from the drive's own controller.

An arm that logs motor currents (a UR's RTDE ``actual_current``) gives torques only through
per-joint drive gains, τ = k ⊙ i, and a published gain can be off by 10-20 % (the UR10e
data set's are: its loaded − unloaded currents give its 2.805 kg payload as 2.47 kg). The
gains scale every torque alike, inertial parameters included, so contact-free logs alone
cannot tell a wrong gain from a wrong mass. The controller can: a logger that also records
what the controller commanded (``target_current`` and ``target_moment``: the current it
sent and the rigid-body torque it sent it for, log keys ``drive_target_current`` /
``drive_target_torque``) holds the controller's own current-to-torque constant. Per joint,

    τ_target = k i_target − (b q̇ + c tanh(q̇ / v_s) + d)                         (1)

the controller's friction compensation (b, c, d, per log) as nuisance, solved by least
squares over every sample of every log. The gain is *determined* on a joint whose commanded
torque dominates its friction compensation; elsewhere (a pan joint with no gravity load,
a wrist that carries almost nothing) (1) fits any k. The test is the spread of k over
10 s chunks of the logs (1.4826 × the median absolute deviation, relative): a joint whose
spread exceeds ``max_spread`` keeps the gain the logs were read with.

No robot model enters: the gains are a property of the drive, tested in
``tests/test_drive_gains.py`` on synthetic controller logs with known gains and friction.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_residuals.errors import ContactResidualsError

__all__ = ["ControllerRecord", "DriveGainFit", "identify_drive_gains"]

Array = NDArray[np.float64]

#: chunk length for the spread test, s
CHUNK = 10.0
#: a chunk needs this many samples to enter the spread
MIN_CHUNK_SAMPLES = 200
#: at least this many chunks per joint for a gain to count as determined
MIN_CHUNKS = 4


@dataclass(frozen=True)
class ControllerRecord:
    """What one log holds of the drive's controller; T samples, n joints.

    Attributes:
        time: (T,) s.
        dq: (T, n) joint velocities, rad/s.
        target_current: (T, n) the current the controller commanded, A.
        target_torque: (T, n) the torque it commanded that current for, N·m.
    """

    time: Array
    dq: Array
    target_current: Array
    target_torque: Array


@dataclass(frozen=True)
class DriveGainFit:
    """Result of :func:`identify_drive_gains`; (n,) arrays in the logs' joint order.

    Attributes:
        joint_names: the joints.
        fitted: k of eq. (1) over all samples, N·m/A (NaN where no sample).
        spread: relative spread of k over the chunks (NaN with fewer than MIN_CHUNKS).
        chunks: number of chunks per joint.
        read_gains: the gains the logs were read with (their mapping's tau scale), N·m/A.
        determined: spread ≤ max_spread: the fitted gain is used.
        gains: the gains to use: ``fitted`` where determined, else ``read_gains``.
        max_spread: the threshold used.
    """

    joint_names: tuple[str, ...]
    fitted: Array
    spread: Array
    chunks: NDArray[np.int64]
    read_gains: Array
    determined: NDArray[np.bool_]
    gains: Array
    max_spread: float

    @property
    def factor(self) -> Array:
        """(n,) torque factor for the logs: gains / read_gains."""
        return self.gains / self.read_gains

    def to_dict(self) -> dict[str, Any]:
        """JSON-able summary (the calibration report)."""
        return {
            "joints": list(self.joint_names),
            "gains": self.gains.tolist(),
            "read_gains": self.read_gains.tolist(),
            "fitted": [None if not np.isfinite(x) else float(x) for x in self.fitted],
            "spread": [None if not np.isfinite(x) else float(x) for x in self.spread],
            "determined": self.determined.tolist(),
            "max_spread": self.max_spread,
        }


def _solve(A: Array, y: Array) -> float:
    """k of eq. (1): the first coefficient of the least-squares fit (columns scaled)."""
    norms = np.linalg.norm(A, axis=0)
    norms[norms == 0] = 1.0
    x = np.linalg.lstsq(A / norms, y, rcond=None)[0]
    return float(x[0] / norms[0])


def identify_drive_gains(
    joint_names: Sequence[str],
    logs: Sequence[ControllerRecord],
    read_gains: ArrayLike,
    max_spread: float = 0.02,
    velocity_scale: float = 0.01,
    chunk: float = CHUNK,
) -> DriveGainFit:
    """Identify per-joint drive gains from the controller's commanded current and torque.

    Args:
        joint_names: the n joints, the column order of every array.
        logs: per log, the controller's commanded current and torque
            (``pipeline.drive.controller_records`` makes them from logs with
            ``drive_target_current`` / ``drive_target_torque``).
        read_gains: (n,) the gains the logs' ``tau_motor`` was read with, N·m/A.
        max_spread: a joint's gain is determined when its relative chunk spread is at most
            this.
        velocity_scale: v_s of the friction nuisance in eq. (1), rad/s.
        chunk: chunk length of the spread test, s.

    Returns:
        The fit (:class:`DriveGainFit`).

    Raises:
        ContactResidualsError: no logs, arrays of the wrong shape, bad settings.
    """
    if not logs:
        raise ContactResidualsError("drive gains: no logs")
    names = tuple(joint_names)
    n = len(names)
    g_read = np.broadcast_to(np.asarray(read_gains, dtype=float), (n,)).copy()
    if not (max_spread > 0 and velocity_scale > 0 and chunk > 0):
        raise ContactResidualsError("drive gains: max_spread, velocity_scale, chunk must be > 0")
    rows: list[tuple[Array, Array, Array, NDArray[np.int64]]] = []
    next_chunk = 0
    for i, lg in enumerate(logs):
        T = lg.time.shape[0]
        cur, tor = lg.target_current, lg.target_torque
        if T < 2 or any(np.shape(a) != (T, n) for a in (lg.dq, cur, tor)):
            raise ContactResidualsError(f"drive gains: log {i} needs (T, {n}) arrays, T >= 2")
        t = lg.time - lg.time[0]
        ids = np.floor(t / chunk).astype(np.int64) + next_chunk
        next_chunk = int(ids.max()) + 1
        rows.append((np.asarray(cur, float), np.asarray(tor, float), lg.dq, ids))
    cur_all = np.concatenate([r[0] for r in rows])
    tor_all = np.concatenate([r[1] for r in rows])
    dq_all = np.concatenate([r[2] for r in rows])
    ids_all = np.concatenate([r[3] for r in rows])
    # the friction compensation per log (the controller may adapt it between runs, e.g.
    # to temperature): its columns are masked by the log
    log_of = np.concatenate([np.full(len(r[3]), i) for i, r in enumerate(rows)])
    mask = (log_of[:, None] == np.arange(len(rows))[None, :]).astype(float)
    fitted = np.full(n, np.nan)
    spread = np.full(n, np.nan)
    counts = np.zeros(n, dtype=np.int64)
    for j in range(n):
        v = dq_all[:, j : j + 1]
        A = np.column_stack([cur_all[:, j], v * mask, np.tanh(v / velocity_scale) * mask, mask])
        y = tor_all[:, j]
        if np.ptp(cur_all[:, j]) == 0:
            continue
        fitted[j] = _solve(A, y)
        ks = []
        for c in np.unique(ids_all):
            m = ids_all == c
            if m.sum() < MIN_CHUNK_SAMPLES or np.ptp(cur_all[m, j]) == 0:
                continue
            Ac = np.column_stack(
                [cur_all[m, j], dq_all[m, j], np.tanh(dq_all[m, j] / velocity_scale),
                 np.ones(int(m.sum()))]
            )  # fmt: skip
            ks.append(_solve(Ac, y[m]))
        counts[j] = len(ks)
        if len(ks) >= MIN_CHUNKS:
            k = np.asarray(ks)
            med = float(np.median(k))
            spread[j] = 1.4826 * float(np.median(np.abs(k - med))) / abs(med)
    determined = np.isfinite(spread) & (spread <= max_spread) & (fitted > 0)
    gains = np.where(determined, fitted, g_read)
    return DriveGainFit(
        tuple(names), fitted, spread, counts, g_read, determined, gains, float(max_spread)
    )
