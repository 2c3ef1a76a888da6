"""Scripted contact-free whole-body motions (a :data:`~.simulator.StepHook`) for calibration
logs: standing, squatting, lateral sway and arm/torso/head waving, both feet on the floor.

Talos joint names are used where they exist (``leg_*_3/4/5`` hip, knee and ankle pitch for
the squat, ``leg_*_2/6`` hip and ankle roll for the sway, ``arm_*``, ``torso_*``, ``head_*``
for the waving); other robots wave every joint whose name contains arm/shoulder/elbow/wrist.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["whole_body_motion"]

Array = NDArray[np.float64]


def whole_body_motion(
    robot: Any,
    q_standing: Array,
    seed: int = 0,
    squat: float = 0.2,
    sway: float = 0.04,
    wave: float = 0.4,
    ramp: float = 2.0,
    still: float = 0.0,
) -> Callable[[Any, dict[str, Array]], Array]:
    """A step hook moving the PD set-point around ``q_standing``.

    Args:
        robot: the robot model (joint names).
        q_standing: the standing posture (n,).
        seed: seed of the wave frequencies and phases.
        squat: hip/knee/ankle squat depth δ (hip −δ, knee +2δ, ankle −δ), rad.
        sway: lateral sway amplitude (hip roll and ankle roll), rad.
        wave: arm joint amplitude, rad (torso 0.15×, head 0.5×).
        ramp: s over which the motion fades in (the log starts at rest).
        still: s of quiet standing before the ramp.
    """
    rng = np.random.default_rng(seed)
    names = list(robot.joint_names)
    n = len(names)
    amp = np.zeros((n, 3))
    freq = np.zeros((n, 3))
    phase = np.zeros((n, 3))
    for j, name in enumerate(names):
        a = 0.0
        if "arm" in name or any(k in name for k in ("shoulder", "elbow", "wrist")):
            a = wave
        elif name.startswith("torso"):
            a = 0.15 * wave
        elif name.startswith("head"):
            a = 0.5 * wave
        if a:
            amp[j] = a * rng.uniform(0.3, 1.0, 3) / 2.0
            freq[j] = rng.uniform(0.1, 0.7, 3)
            phase[j] = rng.uniform(0, 2 * np.pi, 3)
    squat_j = {}
    for side in ("left", "right"):
        for idx, sgn in ((3, -1.0), (4, 2.0), (5, -1.0)):
            nm = f"leg_{side}_{idx}_joint"
            if nm in names:
                squat_j[names.index(nm)] = sgn
    sway_j = {}
    for side in ("left", "right"):
        for idx, sgn in ((2, 1.0), (6, -1.0)):
            nm = f"leg_{side}_{idx}_joint"
            if nm in names:
                sway_j[names.index(nm)] = sgn
    f_squat = rng.uniform(0.2, 0.35)
    f_sway = rng.uniform(0.1, 0.2)
    q0 = np.asarray(q_standing, dtype=float).copy()

    def hook(sim: Any, sample: dict[str, Array]) -> Array:
        t = float(sample["time"]) - still
        if t <= 0:
            return q0
        env = 1.0 if t >= ramp else 0.5 * (1 - np.cos(np.pi * t / ramp))
        qd = q0 + env * np.sum(amp * np.sin(2 * np.pi * freq * t + phase), axis=1)
        d = env * squat * 0.5 * (1 - np.cos(2 * np.pi * f_squat * t))
        for j, s in squat_j.items():
            qd[j] += s * d
        e = env * sway * np.sin(2 * np.pi * f_sway * t)
        for j, s in sway_j.items():
            qd[j] += s * e
        return qd

    return hook
