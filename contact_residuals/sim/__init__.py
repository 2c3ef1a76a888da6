"""MuJoCo simulation of a standing robot with unknown external forces and independent truth.

The simulator imports the same URDF as the estimator, but its dynamics and ground truth come
from MuJoCo only (dependency rule: ``sim`` uses :mod:`contact_residuals.dynamics.model` for
names and frames, never the rest of ``dynamics`` or ``observers``).

Typical use::

    from contact_residuals.sim import load_scenario, simulate
    log = simulate(load_scenario("shoulder-sine"))
    np.savez("log.npz", **log)

See :mod:`.simulator` for the sample conventions and :mod:`.scenario` for the file format.
"""

import os

# Headless default for offscreen rendering; MuJoCo reads this when it is first imported.
if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"

from contact_residuals.sim.controller import ControllerSpec, Gains, standing_posture
from contact_residuals.sim.mjmodel import GroundParams, MujocoRobot, build_mujoco_model
from contact_residuals.sim.profiles import ForceProfile
from contact_residuals.sim.render import render_snapshot
from contact_residuals.sim.scenario import (
    STANDARD_NOISE,
    ForceSpec,
    NoiseSpec,
    Scenario,
    SimOptions,
    list_scenarios,
    load_scenario,
    parse_scenario,
)
from contact_residuals.sim.simulator import Simulator, StepHook, simulate

__all__ = [
    "ControllerSpec",
    "ForceProfile",
    "ForceSpec",
    "Gains",
    "GroundParams",
    "MujocoRobot",
    "NoiseSpec",
    "STANDARD_NOISE",
    "Scenario",
    "SimOptions",
    "Simulator",
    "StepHook",
    "build_mujoco_model",
    "list_scenarios",
    "load_scenario",
    "parse_scenario",
    "render_snapshot",
    "simulate",
    "standing_posture",
]
