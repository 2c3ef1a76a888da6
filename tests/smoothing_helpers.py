"""Pushes at surface points of standing robots, noise-free with truth (smoothing tests)."""

from __future__ import annotations

from dataclasses import replace
from functools import cache
from typing import Any

import numpy as np
from conftest import robot_named


@cache
def push(robot_name: str, link: str, kind: str, force: float, t0: float, hold: float, seed: int):  # type: ignore[no-untyped-def]
    """A standing robot pushed at a random surface point of ``link`` (noise-free log with
    truth, the contact's link)."""
    from contact_residuals.contacts.localizer import ContactLocalizer
    from contact_residuals.contacts.sampling import sample_surface_contacts
    from contact_residuals.sim import ForceProfile, ForceSpec, load_scenario, simulate

    robot = robot_named(robot_name)
    loc = ContactLocalizer(robot)
    base = load_scenario("standing")
    log0 = simulate(base.with_(duration=0.002, robot=robot.name), robot=robot)
    posed = loc.pose_arrays(log0["q"][0], log0["base_quaternion"][0], log0["base_position"][0])
    bodies = sorted({int(loc.geometry.geom_body[g]) for g in loc.geometry.link_geometries(link)})
    c = sample_surface_contacts(loc, posed, np.random.default_rng(seed), 1, bodies=bodies)[0]
    u = posed.world_R_base @ c.force_base
    f = force * u / np.linalg.norm(u)
    if kind == "step":
        prof = ForceProfile("step", f, np.zeros(3), t0=t0, stop=t0 + hold)
    else:  # F (1 − cos 2π t) / 2
        prof = ForceProfile("sine", -0.5 * f, 0.5 * f, frequency=1.0, phase=np.pi / 2,
                            start=t0, stop=t0 + hold)  # fmt: skip
    sc = base.with_(
        duration=t0 + hold + 0.3, robot=robot.name, seed=seed,
        forces=(ForceSpec(c.link, c.point_link, prof),),
        controller=replace(base.controller, torque_limit=False),
    )  # fmt: skip
    return simulate(sc, robot=robot), c.link


def noisy(log: dict[str, Any], seed: int) -> dict[str, Any]:
    from contact_residuals.sim import STANDARD_NOISE

    rng = np.random.default_rng(seed)
    out = dict(log)
    for key, sigma in STANDARD_NOISE.items():
        out[key] = log[key] + rng.normal(0.0, sigma, size=np.shape(log[key]))
    return out
