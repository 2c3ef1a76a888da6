"""Short MuJoCo logs with a push, noise-free and with the standard noise (noise tests)."""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache
from typing import Any

import numpy as np

import contact_residuals as cr


@lru_cache(maxsize=8)
def push_log(
    robot_name: str = "talos",
    t0: float = 0.5,
    duration: float = 1.5,
    force: tuple[float, float, float] = (25.0, 0.0, 0.0),
    link: str = "arm_right_4_link",
    kind: str = "step",
) -> dict[str, Any]:
    """A standing robot pushed at a link origin from ``t0`` on (noise-free, with truth)."""
    from contact_residuals.sim import ForceProfile, ForceSpec, load_scenario, simulate

    f = np.array(force)
    if kind == "step":
        prof = ForceProfile("step", f, np.zeros(3), t0=t0)
    else:
        prof = ForceProfile("sine", f, np.zeros(3), frequency=1.0, start=t0)
    base = load_scenario("standing")
    forces = (ForceSpec(link, np.zeros(3), prof),) if np.any(f) else ()
    sc = base.with_(
        duration=duration,
        robot=robot_name,
        forces=forces,
        controller=replace(base.controller, torque_limit=False),
    )
    return simulate(sc, robot=cr.load_robot(robot_name))


def noisy(
    log: dict[str, Any], seed: int = 0, scale: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The log with the standard noise profile (per key, optionally scaled) added."""
    from contact_residuals.sim import STANDARD_NOISE

    rng = np.random.default_rng(seed)
    out = dict(log)
    for key, sigma in STANDARD_NOISE.items():
        s = sigma * (np.asarray(scale[key]) if scale and key in scale else 1.0)
        out[key] = log[key] + rng.normal(0.0, 1.0, size=np.shape(log[key])) * s
    return out


def observer_args(log: dict[str, Any]) -> tuple[Any, ...]:
    keys = ("time", "q", "dq", "base_quaternion", "base_angular_velocity")
    keys2 = ("base_linear_velocity", "tau_motor", "ft_force", "ft_moment")
    return tuple(log[k] for k in (*keys, *keys2))


def truth_residuals(log: dict[str, Any]) -> np.ndarray:
    return np.hstack(
        [log["truth_tau_int"], log["truth_ext_moment_base"], log["truth_ext_force_base"]]
    )
