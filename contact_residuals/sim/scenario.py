"""Simulation scenarios: TOML files, strictly validated.

A scenario file::

    robot = "talos"            # bundled name or URDF path
    duration = 10.0            # s
    dt = 0.001                 # control and log period, s
    seed = 0                   # noise seed
    posture = "half_sitting"   # optional: SRDF posture name, or a table joint -> rad
    description = "..."        # optional

    [controller]               # optional, see ControllerSpec
    frequency = 10.0
    damping_ratio = 1.0
    kp = { leg_left_4_joint = 2000.0 }    # optional overrides

    [[forces]]                 # any number
    link = "arm_right_1_link"  # URDF link
    point = [0.0, 0.0, 0.0]    # in the link frame, m
    profile = "sine"           # sine | poly | step | constant
    amplitude = [0.0, 40.0, 0.0]   # or magnitude = 40.0 with direction = [0, 1, 0]
    frequency = 0.5
    phase = 0.0                # optional; offset = [..], start, stop optional

    [noise]                    # optional
    profile = "standard"       # "none" (default) or "standard" (DESIGN.md), then overrides:
    q = 1e-4

    [sim]                      # optional simulator options
    substeps = 1
    armature = 0.0             # or a table joint -> kg m²
    ground_stiffness = 2e4

    [model_error]              # optional: the simulated robot differs from its URDF
    seed = 0                   # perturbation seed
    mass = 0.1                 # link masses x (1 + U(-0.1, 0.1))
    com = 0.01                 # link CoMs moved by 1 cm, random direction
    inertia = 0.1              # principal second moments x (1 + U(-0.1, 0.1))
    viscous = 0.5              # joint friction N m s/rad (or a table joint -> value)
    coulomb = 0.3              # N m, c tanh(dq / coulomb_velocity_scale)
    coulomb_velocity_scale = 0.01
    ft_force_offset = 3.0      # F/T offsets: U(-3, 3) N per component, or frame -> [x, y, z]
    ft_moment_offset = 0.2     # N m
    [imu]                      # optional: the IMU written as imu_* keys (always simulated)
    frame = "imu_link"         # URDF frame (default: the robot's IMU, else the root link)
    profile = "standard"       # "standard" (DESIGN.md IMU profile) or "none"; default:
                               # "standard" when [noise] is standard, else "none"
    base_state = false         # write no base_* keys (a real robot measures none)
    gyro_noise = 2e-3          # overrides: gyro_noise, gyro_bias, gyro_bias_walk,
                               # accel_noise, accel_bias, accel_bias_walk

    [base_motion]              # optional: the base moved over feet that stay put (IK)
    kind = "sway"              # sway | squat | crawl (see sim.base_motion)
    amplitude = [0.03, 0.02, 0.0]   # sway: x, y (m); squat: depth (m); defaults scale
    frequency = 0.3            # Hz (sway, squat)  with the robot's footprint
    start = 1.0                # s

    [[motions]]                # any number: smooth joint set-point motions
    joint = "leg_left_4_joint"
    amplitude = 0.3            # rad: offset = amplitude (1 − cos 2π f (t − start)) / 2
    frequency = 0.25           # Hz
    start = 1.0                # s (optional, default 0); stop optional

Every user error raises :class:`~contact_residuals.errors.ContactResidualsError` with a
one-line message naming the problem.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from contact_residuals.errors import ContactResidualsError
from contact_residuals.sim.base_motion import BaseMotionSpec, parse_base_motion
from contact_residuals.sim.controller import ControllerSpec
from contact_residuals.sim.model_error import ModelError
from contact_residuals.sim.profiles import PROFILE_KINDS, ForceProfile

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "Scenario",
    "ForceSpec",
    "NoiseSpec",
    "SimOptions",
    "load_scenario",
    "parse_scenario",
    "list_scenarios",
    "STANDARD_NOISE",
    "STANDARD_IMU_NOISE",
    "ImuSpec",
    "MotionSpec",
    "DEFAULT_IMU_FRAMES",
]

#: The standard noise profile of DESIGN.md (Gaussian standard deviations per sample).
STANDARD_NOISE: dict[str, float] = {
    "q": 1e-4,
    "dq": 1e-3,
    "tau_motor": 0.05,
    "ft_force": 0.5,
    "ft_moment": 0.05,
    "base_angular_velocity": 1e-3,
    "base_linear_velocity": 1e-3,
}


#: The standard IMU profile of DESIGN.md (1 kHz): white noise per sample, bias std per log,
#: bias random walk per √s.
STANDARD_IMU_NOISE: dict[str, float] = {
    "gyro_noise": 2e-3,
    "gyro_bias": 2e-3,
    "gyro_bias_walk": 1e-4,
    "accel_noise": 0.02,
    "accel_bias": 0.05,
    "accel_bias_walk": 1e-3,
}

#: IMU frame of the bundled robots (others: the root link).
DEFAULT_IMU_FRAMES: dict[str, str] = {
    "talos": "imu_link",
    "g1": "imu_in_pelvis",
    "go2": "imu",
    "anymal-c": "imu_link",
    "b1-z1": "imu_link",
}


@dataclass(frozen=True)
class ImuSpec:
    """The simulated IMU (the scenario's ``[imu]`` table).

    Attributes:
        frame: URDF frame ("" = the robot's default, see :data:`DEFAULT_IMU_FRAMES`).
        noise: standard deviations (keys of :data:`STANDARD_IMU_NOISE`, 0 = none).
        base_state: write the ``base_*`` keys (False: only the IMU measures the base).
    """

    frame: str = ""
    noise: dict[str, float] = field(default_factory=lambda: dict.fromkeys(STANDARD_IMU_NOISE, 0.0))
    base_state: bool = True


@dataclass(frozen=True)
class MotionSpec:
    """A smooth set-point motion of one joint: ``a (1 − cos 2π f (t − start)) / 2`` on
    ``[start, stop)``, zero before (the scenario's ``[[motions]]``)."""

    joint: str
    amplitude: float
    frequency: float
    start: float = 0.0
    stop: float = math.inf

    def __call__(self, t: float) -> float:
        if t < self.start or t >= self.stop:
            return 0.0
        return (
            0.5
            * self.amplitude
            * (1.0 - math.cos(2.0 * math.pi * self.frequency * (t - self.start)))
        )


@dataclass(frozen=True)
class ForceSpec:
    """One unknown external force: a point fixed in a link, a world-frame profile.

    Attributes:
        link: URDF link name.
        point: the point in the link frame (3,), m.
        profile: the force f(t), world frame.
    """

    link: str
    point: np.ndarray
    profile: ForceProfile


@dataclass(frozen=True)
class NoiseSpec:
    """Gaussian noise standard deviations per channel (0 = noise free)."""

    q: float = 0.0
    dq: float = 0.0
    tau_motor: float = 0.0
    ft_force: float = 0.0
    ft_moment: float = 0.0
    base_angular_velocity: float = 0.0
    base_linear_velocity: float = 0.0

    def as_dict(self) -> dict[str, float]:
        return {k: float(getattr(self, k)) for k in STANDARD_NOISE}

    @classmethod
    def standard(cls) -> NoiseSpec:
        return cls(**STANDARD_NOISE)


@dataclass(frozen=True)
class SimOptions:
    """Simulator options (the scenario's ``[sim]`` table).

    Attributes:
        substeps: simulator steps per control period (the torque is held over the period).
        armature, damping, frictionloss: per joint (name -> value) or one value for all.
        ground_stiffness, ground_damping: spring-damper floor (MuJoCo negative ``solref``).
        friction: floor friction coefficient.
        integrator: ``"euler"`` (semi-implicit) or ``"implicitfast"``.
        base: ``"auto"`` (the robot's: fixed for an arm or a URDF fixed to the world),
            ``"fixed"`` (the root link welded upright at the world origin, no floor: an arm on
            its mount, :mod:`~contact_residuals.sim.fixed_base`) or ``"floating"``.
        foot_ft: write the feet's F/T sensors (``ft_*`` keys); ``None``: the robot's
            ``foot_ft``, except that simulated soles keep theirs (set ``false`` for a G1 or
            Talos log without F/T).
    """

    substeps: int = 1
    armature: dict[str, float] | float | None = None
    damping: dict[str, float] | float | None = None
    frictionloss: dict[str, float] | float | None = None
    ground_stiffness: float = 2.0e4
    ground_damping: float = 300.0
    friction: float = 1.0
    integrator: str = "euler"
    base: str = "auto"
    foot_ft: bool | None = None


@dataclass(frozen=True)
class Scenario:
    """A validated simulation scenario (see the module docstring for the file format)."""

    robot: str
    duration: float
    dt: float = 1e-3
    seed: int = 0
    posture: str | dict[str, float] | None = None
    description: str = ""
    name: str = ""
    controller: ControllerSpec = field(default_factory=ControllerSpec)
    forces: tuple[ForceSpec, ...] = ()
    noise: NoiseSpec = field(default_factory=NoiseSpec)
    sim: SimOptions = field(default_factory=SimOptions)
    source: str = ""
    model_error: ModelError = field(default_factory=ModelError)
    imu: ImuSpec = field(default_factory=ImuSpec)
    motions: tuple[MotionSpec, ...] = ()
    base_motion: BaseMotionSpec | None = None

    @property
    def n_samples(self) -> int:
        return int(round(self.duration / self.dt))

    def with_(self, **changes: Any) -> Scenario:
        """A copy with some fields changed (e.g. a shorter ``duration`` for tests)."""
        return replace(self, **changes)


# ---------------------------------------------------------------------------- validation
TOP_KEYS = {
    "robot",
    "duration",
    "dt",
    "seed",
    "posture",
    "description",
    "name",
    "controller",
    "forces",
    "noise",
    "sim",
    "imu",
    "motions",
    "model_error",
    "base_motion",
}
MODEL_ERROR_KEYS = {
    "seed",
    "mass",
    "com",
    "inertia",
    "viscous",
    "coulomb",
    "coulomb_velocity_scale",
    "ft_force_offset",
    "ft_moment_offset",
}
IMU_KEYS = {"frame", "profile", "base_state", *STANDARD_IMU_NOISE}
MOTION_KEYS = {"joint", "amplitude", "frequency", "start", "stop"}
CONTROLLER_KEYS = {
    "frequency",
    "damping_ratio",
    "kp_bound",
    "kd_bound",
    "kp",
    "kd",
    "gravity_compensation",
    "torque_limit",
}
SIM_KEYS = {
    "base",
    "substeps",
    "armature",
    "damping",
    "frictionloss",
    "ground_stiffness",
    "ground_damping",
    "friction",
    "integrator",
    "foot_ft",
}
PROFILE_KEYS = {
    "sine": {
        "amplitude",
        "magnitude",
        "direction",
        "frequency",
        "phase",
        "offset",
        "start",
        "stop",
    },
    "poly": {"peak", "magnitude", "direction", "t0", "t1", "t2"},
    "step": {"value", "magnitude", "direction", "t0", "stop"},
    "constant": {"value", "magnitude", "direction", "start", "stop"},
}


def _err(where: str, msg: str) -> ContactResidualsError:
    return ContactResidualsError(f"{where}: {msg}")


def _check_keys(table: Any, allowed: set[str], where: str) -> dict[str, Any]:
    if not isinstance(table, dict):
        raise _err(where, f"must be a table, got {type(table).__name__}")
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise _err(where, f"unknown key {unknown[0]!r} (allowed: {', '.join(sorted(allowed))})")
    return table


def _number(value: Any, where: str, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _err(where, f"must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise _err(where, f"must be finite, got {value!r}")
    if positive and v <= 0:
        raise _err(where, f"must be > 0, got {value!r}")
    if nonneg and v < 0:
        raise _err(where, f"must be >= 0, got {value!r}")
    return v


def _vector(value: Any, where: str, size: int = 3) -> np.ndarray:
    if not isinstance(value, (list, tuple)) or len(value) != size:
        got = f"length {len(value)}" if isinstance(value, (list, tuple)) else repr(value)
        raise _err(where, f"must be a list of {size} numbers, got {got}")
    return np.array([_number(v, where) for v in value], dtype=float)


def _joint_table(
    value: Any, where: str, joints: tuple[str, ...] | None, *, nonneg: bool = False
) -> dict[str, float]:
    if not isinstance(value, dict):
        raise _err(where, f"must be a table joint -> value, got {value!r}")
    out = {}
    for k, v in value.items():
        if joints is not None and k not in joints:
            raise _err(where, f"unknown joint {k!r}")
        out[k] = _number(v, f"{where}.{k}", nonneg=nonneg)
    return out


def _profile_vector(f: dict[str, Any], key: str, where: str) -> np.ndarray:
    if key in f:
        if "magnitude" in f or "direction" in f:
            raise _err(where, f"give either {key!r} or magnitude+direction, not both")
        return _vector(f[key], f"{where}.{key}")
    if "magnitude" in f and "direction" in f:
        mag = _number(f["magnitude"], f"{where}.magnitude")
        d = _vector(f["direction"], f"{where}.direction")
        n = float(np.linalg.norm(d))
        if n == 0.0:
            raise _err(where, "direction must be non-zero")
        return mag * d / n
    raise _err(where, f"missing {key!r} (or magnitude and direction)")


def _parse_profile(f: dict[str, Any], where: str, duration: float) -> ForceProfile:
    kind = f.get("profile")
    if kind not in PROFILE_KINDS:
        raise _err(where, f"profile must be one of {', '.join(PROFILE_KINDS)}, got {kind!r}")
    params = {k: v for k, v in f.items() if k not in ("link", "point", "profile")}
    _check_keys(params, PROFILE_KEYS[kind], f"{where} ({kind})")
    start = _number(params.get("start", 0.0), f"{where}.start", nonneg=True)
    stop = _number(params.get("stop", math.inf), f"{where}.stop") if "stop" in params else math.inf
    if stop <= start:
        raise _err(where, f"stop ({stop}) must be after start ({start})")
    zero = np.zeros(3)
    if kind == "sine":
        vec = _profile_vector(params, "amplitude", where)
        freq = _number(params.get("frequency"), f"{where}.frequency", positive=True)
        phase = _number(params.get("phase", 0.0), f"{where}.phase")
        offset = _vector(params["offset"], f"{where}.offset") if "offset" in params else zero
        return ForceProfile(
            "sine", vec, offset, frequency=freq, phase=phase, start=start, stop=stop
        )
    if kind == "poly":
        vec = _profile_vector(params, "peak", where)
        t0, t1, t2 = (
            _number(params.get(k), f"{where}.{k}", nonneg=True) for k in ("t0", "t1", "t2")
        )
        if not t0 < t1 < t2:
            raise _err(where, f"poly needs t0 < t1 < t2, got {t0}, {t1}, {t2}")
        return ForceProfile("poly", vec, zero, t0=t0, t1=t1, t2=t2)
    vec = _profile_vector(params, "value", where)
    if kind == "step":
        t0 = _number(params.get("t0", 0.0), f"{where}.t0", nonneg=True)
        if stop <= t0:
            raise _err(where, f"stop ({stop}) must be after t0 ({t0})")
        return ForceProfile("step", vec, zero, t0=t0, stop=stop)
    return ForceProfile("constant", vec, zero, start=start, stop=stop)


def parse_scenario(
    data: dict[str, Any], *, name: str = "", source: str = "", check_robot: bool = True
) -> Scenario:
    """Validate a scenario mapping (a parsed TOML document).

    Args:
        data: the parsed document.
        name: scenario name (default: the file stem).
        source: where it came from (for metadata).
        check_robot: load the robot to check link and joint names.

    Raises:
        ContactResidualsError: unknown key, bad value, unknown robot/link/joint.
    """
    _check_keys(data, TOP_KEYS, "scenario")
    if "robot" not in data or not isinstance(data["robot"], str) or not data["robot"]:
        raise _err("scenario", "'robot' must be a robot name or URDF path")
    if "duration" not in data:
        raise _err("scenario", "missing 'duration' (s)")
    duration = _number(data["duration"], "duration", positive=True)
    dt = _number(data.get("dt", 1e-3), "dt", positive=True)
    if dt > duration:
        raise _err("dt", f"must not exceed the duration ({duration} s), got {dt}")
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise _err("seed", f"must be a non-negative integer, got {seed!r}")
    desc = data.get("description", "")
    if not isinstance(desc, str):
        raise _err("description", "must be a string")

    robot = None
    joints: tuple[str, ...] | None = None
    if check_robot:
        from contact_residuals.dynamics.model import load_robot

        sim_table = data.get("sim", {})
        fixed = isinstance(sim_table, dict) and sim_table.get("base") == "fixed"
        robot = load_robot(data["robot"], fixed_base=fixed)
        joints = robot.joint_names

    posture = data.get("posture")
    if posture is not None and not isinstance(posture, str):
        posture = _joint_table(posture, "posture", joints)
    if isinstance(posture, str) and robot is not None:
        robot.reference_posture(posture)  # raises when unknown

    c = _check_keys(data.get("controller", {}), CONTROLLER_KEYS, "controller")
    gc = c.get("gravity_compensation", "contact")
    if gc not in ("contact", "fixed", "none"):
        raise _err(
            "controller.gravity_compensation", f"must be 'contact', 'fixed' or 'none', got {gc!r}"
        )
    tl = c.get("torque_limit", True)
    if not isinstance(tl, bool):
        raise _err("controller.torque_limit", f"must be true or false, got {tl!r}")
    controller = ControllerSpec(
        frequency=_number(c.get("frequency", 10.0), "controller.frequency", positive=True),
        damping_ratio=_number(c.get("damping_ratio", 1.0), "controller.damping_ratio", nonneg=True),
        kp_bound=_number(c.get("kp_bound", 0.5), "controller.kp_bound", positive=True),
        kd_bound=_number(c.get("kd_bound", 0.5), "controller.kd_bound", positive=True),
        kp=_joint_table(c.get("kp", {}), "controller.kp", joints, nonneg=True),
        kd=_joint_table(c.get("kd", {}), "controller.kd", joints, nonneg=True),
        gravity_compensation=gc,
        torque_limit=tl,
    )

    forces_raw = data.get("forces", [])
    if not isinstance(forces_raw, list):
        raise _err("forces", "must be an array of tables ([[forces]])")
    forces = []
    for i, f in enumerate(forces_raw):
        where = f"forces[{i}]"
        if not isinstance(f, dict):
            raise _err(where, "must be a table")
        link = f.get("link")
        if not isinstance(link, str) or not link:
            raise _err(where, "missing 'link' (URDF link name)")
        if robot is not None and link not in robot.link_names:
            raise _err(where, f"unknown link {link!r} for robot {robot.name!r}")
        point = _vector(f.get("point", [0.0, 0.0, 0.0]), f"{where}.point")
        forces.append(ForceSpec(link, point, _parse_profile(f, where, duration)))

    nz = dict(data.get("noise", {}))
    _check_keys(nz, {"profile", *STANDARD_NOISE}, "noise")
    prof = nz.pop("profile", "none")
    if prof not in ("none", "standard"):
        raise _err("noise.profile", f"must be 'none' or 'standard', got {prof!r}")
    base = dict(STANDARD_NOISE) if prof == "standard" else dict.fromkeys(STANDARD_NOISE, 0.0)
    for k, v in nz.items():
        base[k] = _number(v, f"noise.{k}", nonneg=True)
    noise = NoiseSpec(**base)

    s = _check_keys(data.get("sim", {}), SIM_KEYS, "sim")
    substeps = s.get("substeps", 1)
    if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
        raise _err("sim.substeps", f"must be a positive integer, got {substeps!r}")

    def joint_param(key: str) -> dict[str, float] | float | None:
        if key not in s:
            return None
        v = s[key]
        if isinstance(v, dict):
            return _joint_table(v, f"sim.{key}", joints, nonneg=True)
        return _number(v, f"sim.{key}", nonneg=True)

    base_kind = s.get("base", "auto")
    if base_kind not in ("auto", "fixed", "floating"):
        raise _err("sim.base", f"must be 'auto', 'fixed' or 'floating', got {base_kind!r}")
    integ = s.get("integrator", "euler")
    if integ not in ("euler", "implicitfast"):
        raise _err("sim.integrator", f"must be 'euler' or 'implicitfast', got {integ!r}")
    sim = SimOptions(
        substeps=substeps,
        armature=joint_param("armature"),
        damping=joint_param("damping"),
        frictionloss=joint_param("frictionloss"),
        ground_stiffness=_number(
            s.get("ground_stiffness", 2.0e4), "sim.ground_stiffness", positive=True
        ),
        ground_damping=_number(s.get("ground_damping", 300.0), "sim.ground_damping", nonneg=True),
        friction=_number(s.get("friction", 1.0), "sim.friction", positive=True),
        integrator=integ,
        base=base_kind,
        foot_ft=_bool_or_none(s.get("foot_ft"), "sim.foot_ft"),
    )
    model_error = _parse_model_error(data.get("model_error", {}), joints, seed)
    imu_t = dict(_check_keys(data.get("imu", {}), IMU_KEYS, "imu"))
    iprof = imu_t.pop("profile", prof)
    if iprof not in ("none", "standard"):
        raise _err("imu.profile", f"must be 'none' or 'standard', got {iprof!r}")
    frame = imu_t.pop("frame", "")
    if not isinstance(frame, str):
        raise _err("imu.frame", "must be a URDF frame name")
    if frame and robot is not None and frame not in robot.frames:
        raise _err("imu.frame", f"unknown frame {frame!r} for robot {robot.name!r}")
    keep_base = imu_t.pop("base_state", True)
    if not isinstance(keep_base, bool):
        raise _err("imu.base_state", f"must be true or false, got {keep_base!r}")
    inoise = (
        dict(STANDARD_IMU_NOISE) if iprof == "standard" else dict.fromkeys(STANDARD_IMU_NOISE, 0.0)
    )
    for k, v in imu_t.items():
        inoise[k] = _number(v, f"imu.{k}", nonneg=True)
    imu = ImuSpec(frame=frame, noise=inoise, base_state=keep_base)

    motions_raw = data.get("motions", [])
    if not isinstance(motions_raw, list):
        raise _err("motions", "must be an array of tables ([[motions]])")
    motions = []
    for i, mt in enumerate(motions_raw):
        where = f"motions[{i}]"
        mt = _check_keys(mt, MOTION_KEYS, where)
        jn = mt.get("joint")
        if not isinstance(jn, str) or (joints is not None and jn not in joints):
            raise _err(where, f"unknown joint {jn!r}")
        m_start = _number(mt.get("start", 0.0), f"{where}.start", nonneg=True)
        m_stop = _number(mt["stop"], f"{where}.stop") if "stop" in mt else math.inf
        if m_stop <= m_start:
            raise _err(where, f"stop ({m_stop}) must be after start ({m_start})")
        motions.append(
            MotionSpec(
                jn,
                _number(mt.get("amplitude"), f"{where}.amplitude"),
                _number(mt.get("frequency"), f"{where}.frequency", positive=True),
                m_start,
                m_stop,
            )
        )

    base_motion = (
        parse_base_motion(data["base_motion"], duration) if "base_motion" in data else None
    )

    nm = data.get("name", name)
    if not isinstance(nm, str):
        raise _err("name", "must be a string")
    return Scenario(
        robot=data["robot"],
        duration=duration,
        dt=dt,
        seed=seed,
        posture=posture,
        description=desc,
        name=nm,
        controller=controller,
        forces=tuple(forces),
        noise=noise,
        sim=sim,
        source=source,
        imu=imu,
        motions=tuple(motions),
        model_error=model_error,
        base_motion=base_motion,
    )


def _bool_or_none(value: Any, where: str) -> bool | None:
    if value is None or isinstance(value, bool):
        return value
    raise _err(where, f"must be true or false, got {value!r}")


def _parse_model_error(value: Any, joints: tuple[str, ...] | None, seed: int) -> ModelError:
    me = _check_keys(value, MODEL_ERROR_KEYS, "model_error")
    me_seed = me.get("seed", seed)
    if isinstance(me_seed, bool) or not isinstance(me_seed, int) or me_seed < 0:
        raise _err("model_error.seed", f"must be a non-negative integer, got {me_seed!r}")

    def per_joint(key: str) -> dict[str, float] | float:
        v = me.get(key, 0.0)
        if isinstance(v, dict):
            return _joint_table(v, f"model_error.{key}", joints, nonneg=True)
        return _number(v, f"model_error.{key}", nonneg=True)

    def offsets(key: str) -> dict[str, list[float]] | float:
        v = me.get(key, 0.0)
        if isinstance(v, dict):
            return {str(f): _vector(x, f"model_error.{key}.{f}").tolist() for f, x in v.items()}
        return _number(v, f"model_error.{key}", nonneg=True)

    for key in ("mass", "inertia"):
        if _number(me.get(key, 0.0), f"model_error.{key}", nonneg=True) >= 1.0:
            raise _err(f"model_error.{key}", "must be a relative bound below 1")
    return ModelError(
        seed=me_seed,
        mass=_number(me.get("mass", 0.0), "model_error.mass", nonneg=True),
        com=_number(me.get("com", 0.0), "model_error.com", nonneg=True),
        inertia=_number(me.get("inertia", 0.0), "model_error.inertia", nonneg=True),
        viscous=per_joint("viscous"),
        coulomb=per_joint("coulomb"),
        coulomb_velocity_scale=_number(
            me.get("coulomb_velocity_scale", 0.01),
            "model_error.coulomb_velocity_scale",
            positive=True,
        ),
        ft_force_offset=offsets("ft_force_offset"),
        ft_moment_offset=offsets("ft_moment_offset"),
    )


def _bundled_dir() -> Path:
    return Path(str(resources.files("contact_residuals") / "scenarios"))


def list_scenarios() -> list[str]:
    """Names of the bundled scenarios (``contact_residuals/scenarios/*.toml``)."""
    return sorted(p.stem for p in _bundled_dir().glob("*.toml"))


def load_scenario(path_or_name: str | os.PathLike[str], *, check_robot: bool = True) -> Scenario:
    """Load and validate a scenario file, or a bundled scenario by name.

    Args:
        path_or_name: a ``.toml`` path, or a bundled name such as ``"shoulder-sine"``.
        check_robot: load the robot to validate link and joint names.

    Raises:
        ContactResidualsError: missing file, TOML syntax error, or invalid content.
    """
    p = Path(path_or_name)
    if not p.is_file():
        bundled = _bundled_dir() / f"{p.name}.toml" if p.suffix != ".toml" else None
        if bundled is not None and bundled.is_file() and len(p.parts) == 1:
            p = bundled
        else:
            raise ContactResidualsError(
                f"scenario not found: {path_or_name} (bundled: {', '.join(list_scenarios())})"
            )
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        msg = " ".join(str(exc).split())
        raise ContactResidualsError(f"scenario {p.name}: invalid TOML: {msg}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ContactResidualsError(f"scenario {p}: cannot read: {exc}") from None
    try:
        return parse_scenario(data, name=p.stem, source=str(p), check_robot=check_robot)
    except ContactResidualsError as exc:
        raise ContactResidualsError(f"scenario {p.name}: {exc}") from None
