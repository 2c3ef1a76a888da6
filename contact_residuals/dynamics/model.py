"""RobotModel: the kinematic tree of a (floating-base) robot as packed arrays.

Pinocchio parses the URDF; the project keeps its own copy of the tree (paper §II-A):

* bodies are numbered ``0..n``: body 0 is the floating base (frame F0 = the URDF's root
  link; on a fixed base, ``floating`` False, the mounted root link, F0 = the world frame
  unless a log gives the mount's orientation), body ``i ≥ 1`` is moved by joint ``i`` whose
  coordinate is ``q[i-1]``;
* ``parent[i] = λ(i) < i`` (``parent[0] = -1``);
* ``X_T(i) = i0_X_λ(i)`` is stored as ``(X_T_E[i], X_T_r[i])`` (see :mod:`spatial`): the
  placement of joint i's frame in the parent body's frame before the joint moves;
* ``S[i]`` is the joint's motion subspace in body i's frame, [angular; linear];
* ``inertia[i]`` is body i's spatial inertia about its origin, [angular; linear] (fixed
  URDF links are merged into the moving body they hang from, as Pinocchio does).

Every URDF link and fixed frame is kept in :attr:`RobotModel.frames` with its placement on
its moving body, and each link's collision geometry (from the URDF's ``<collision>``
elements, placed relative to the *link* frame and then to its body).
"""

from __future__ import annotations

import os
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.dynamics.calibrated import (
    CALIBRATED_URDF,
    CALIBRATION_FILE,
    RobotCalibration,
    read_calibration,
    read_calibration_header,
)
from contact_residuals.dynamics.inertia_consistency import InertiaCorrection, project_negligible
from contact_residuals.dynamics.robot_files import (
    ROBOTS,
    example_robot_data_dir,
    resolve_package_uri,
    robot_info,
)
from contact_residuals.dynamics.rotations import rpy_to_matrix
from contact_residuals.dynamics.spatial import spatial_inertia
from contact_residuals.dynamics.validation import (
    ModelWarning,
    check_body_inertias,
    check_parsed_model,
    parser_problems,
    raise_or_warn,
    run_capturing_stderr,
    validate_urdf_xml,
)
from contact_residuals.errors import ContactResidualsError

Array = NDArray[np.float64]

__all__ = [
    "RobotModel",
    "Frame",
    "CollisionGeometry",
    "load_robot",
    "visual_geometry",
    "JOINT_REVOLUTE",
    "JOINT_PRISMATIC",
]

JOINT_BASE = 0
JOINT_REVOLUTE = 1
JOINT_PRISMATIC = 2


def load_robot(
    name: str, *, allow_inconsistent: bool = False, fixed_base: bool = False
) -> RobotModel:
    """Load a bundled robot by name (see :func:`list_robots`), a URDF given by path, or a
    calibrated robot directory holding ``robot.urdf``.

    The base is fixed for a bundled arm (``panda``, ``ur5``, ``ur10``), a URDF fixed to the
    world (root link ``world``), a calibrated robot with ``[robot] base = "fixed"``, or with
    ``fixed_base``; floating otherwise.

    Args:
        name: robot name, URDF path or directory.
        allow_inconsistent: keep inertia inconsistencies with a warning (see
            :meth:`RobotModel.from_urdf`).
        fixed_base: the root link is mounted (fixed to the world), whatever the URDF says
            (``--fixed-base``).
    """
    floating = False if fixed_base else None
    is_path = name.endswith(".urdf") or os.sep in name or Path(name).is_dir()
    if name.lower() not in ROBOTS and is_path:
        robot = RobotModel.from_urdf(name, floating=floating, allow_inconsistent=allow_inconsistent)
        return robot if robot.calibration is not None else _as_bundled(robot)
    entry = robot_info(name)
    root = example_robot_data_dir()
    return RobotModel.from_urdf(
        root / entry.urdf,
        floating=False if entry.base == "fixed" else floating,
        name=name.lower(),
        srdf=root / entry.srdf if entry.srdf else None,
        feet=entry.feet,
        foot_kind=entry.foot_kind,
        foot_ft=entry.foot_ft,
        allow_inconsistent=allow_inconsistent,
    )


def _as_bundled(robot: RobotModel) -> RobotModel:
    """A URDF copied from a bundled robot (same ``<robot name>``, with its sole frames) keeps
    the bundled robot's name, feet and SRDF postures (e.g. an edited ``talos_reduced.urdf``)."""
    for key, entry in ROBOTS.items():
        if entry.robot_name == robot.name and all(f in robot.frames for f in entry.feet):
            srdf = example_robot_data_dir() / entry.srdf if entry.srdf else None
            return replace(
                robot,
                name=key,
                feet=entry.feet,
                foot_kind=entry.foot_kind,
                foot_ft=entry.foot_ft,
                srdf_path=str(srdf) if srdf else None,
            )
    return robot


@dataclass(frozen=True)
class Frame:
    """A URDF link or fixed frame, placed on its moving body.

    Attributes:
        name: URDF link or joint name.
        body: index of the moving body it is rigidly attached to (0 = base).
        body_R_frame: orientation of the frame in the body frame (3, 3).
        body_p_frame: origin of the frame in the body frame (3,).
        kind: ``"link"``, ``"fixed_joint"`` or ``"joint"``.
    """

    name: str
    body: int
    body_R_frame: Array
    body_p_frame: Array
    kind: str


@dataclass(frozen=True)
class CollisionGeometry:
    """One ``<collision>`` element of a URDF link.

    Attributes:
        link: URDF link name.
        body: moving body the link is attached to.
        kind: ``"mesh"``, ``"box"``, ``"cylinder"``, ``"sphere"`` or ``"capsule"``.
        link_R_geom, link_p_geom: placement of the geometry in the *link* frame (URDF origin).
        body_R_geom, body_p_geom: the same placement in the moving body's frame.
        size: box (x, y, z); cylinder/capsule (radius, length); sphere (radius,).
        mesh_path: resolved absolute mesh path ('' for primitives and missing meshes).
        mesh_scale: mesh scale (3,).
        mesh_error: why a mesh was not found (every place tried), '' when found.
    """

    link: str
    body: int
    kind: str
    link_R_geom: Array
    link_p_geom: Array
    body_R_geom: Array
    body_p_geom: Array
    size: Array
    mesh_path: str
    mesh_scale: Array
    mesh_error: str = ""


def _floats(text: str | None, default: list[float]) -> Array:
    if text is None:
        return np.array(default, dtype=float)
    return np.array([float(t) for t in text.split()], dtype=float)


def _parse_urdf_xml(path: Path) -> ET.Element:
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ContactResidualsError(f"URDF {path} does not parse: {exc}") from None


def _single_root(root: ET.Element) -> str | None:
    """The URDF's root link, or None when it has not exactly one (validation says why)."""
    links = [lk.get("name", "") for lk in root.findall("link")]
    children = {c.get("link") for j in root.findall("joint") if (c := j.find("child")) is not None}
    roots = [lk for lk in links if lk not in children]
    return roots[0] if len(roots) == 1 else None


def _urdf_root_link(root: ET.Element, path: Path) -> str:
    links = [lk.get("name", "") for lk in root.findall("link")]
    if root.tag != "robot" or not links:
        raise ContactResidualsError(f"URDF {path} has no <robot> with links")
    children = set()
    for j in root.findall("joint"):
        child = j.find("child")
        if child is not None:
            children.add(child.get("link"))
    roots = [lk for lk in links if lk not in children]
    if len(roots) != 1:
        raise ContactResidualsError(f"URDF {path} must have exactly one root link, found {roots}")
    return roots[0]


def _pinocchio() -> Any:
    import pinocchio as pin

    return pin


@dataclass(frozen=True, eq=False)
class RobotModel:
    """An immutable kinematic tree with packed arrays (see module docstring).

    Build one with :meth:`from_urdf` or :func:`load_robot`.
    """

    name: str
    urdf_path: str
    floating: bool
    joint_names: tuple[str, ...]
    parent: NDArray[np.int64]
    joint_type: NDArray[np.int64]
    continuous: NDArray[np.bool_]
    S: Array
    X_T_E: Array
    X_T_r: Array
    inertia: Array
    mass: Array
    com: Array
    inertia_com: Array
    lower_limit: Array
    upper_limit: Array
    effort_limit: Array
    velocity_limit: Array
    frames: dict[str, Frame]
    link_names: tuple[str, ...]
    collision: tuple[CollisionGeometry, ...]
    root_link: str
    srdf_path: str | None = None
    feet: tuple[str, ...] = ()
    foot_kind: str = "sole"
    foot_ft: bool = True
    calibration: RobotCalibration | None = None
    _pin_model: Any = field(default=None, repr=False)
    validation_warnings: tuple[str, ...] = ()
    projected_inertias: tuple[InertiaCorrection, ...] = ()

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_urdf(
        cls,
        path: str | os.PathLike[str],
        *,
        floating: bool | None = None,
        name: str | None = None,
        srdf: str | os.PathLike[str] | None = None,
        feet: Sequence[str] = (),
        foot_kind: str = "sole",
        foot_ft: bool = True,
        allow_inconsistent: bool = False,
    ) -> RobotModel:
        """Build the tree of a URDF, validated (see :mod:`~contact_residuals.dynamics.validation`).

        Args:
            path: URDF file, or a calibrated robot directory: its ``robot.urdf`` is loaded and
                ``calibration.toml`` (friction, F/T offsets) becomes :attr:`calibration`; the
                robot name, SRDF and feet are taken from the file's ``[robot]`` table.
                ``package://`` mesh paths are resolved (see :func:`resolve_package_uri`).
            floating: True: the root link is the floating base F0 (a URDF fixed to the world,
                root link ``world``, is refused). False: the root link is fixed (its frame F0
                is the world frame) and ``S``/``X_T`` describe a fixed-base manipulator. None
                (default): fixed when the URDF is fixed to the world, else floating; a
                calibrated robot directory's ``[robot] base = "fixed"`` makes it fixed.
            name: model name (default: the URDF's robot name).
            srdf: optional SRDF with named postures (``group_state``).
            feet: the foot frames (any number: two soles, four point feet, ...), for
                simulation, F/T defaults and the feet as known contacts.
            foot_kind: ``"sole"`` (flat soles, a 6-D ground wrench each) or ``"point"`` (point
                feet, a 3-D ground force each).
            foot_ft: whether the robot has F/T sensors at its feet (a log without ``ft_*``
                keys estimates the feet's wrenches whatever this says).
            allow_inconsistent: keep inertia inconsistencies (a triangle inequality or an
                inertia without mass beyond round-off) and warn once (:class:`ModelWarning`);
                they are listed in :attr:`validation_warnings`. Without it they are errors,
                except the negligible ones (any link inertia inconsistency, negative moments
                included, whose correction changes the joint torques by ≤ 5e-3 N·m under a
                stated motion bound or the kinetic energy by ≤ 1 %, see
                :mod:`~contact_residuals.dynamics.inertia_consistency`): those are always
                projected onto the nearest consistent inertia, with one warning, and listed in
                :attr:`projected_inertias` and :attr:`validation_warnings`.

        Raises:
            ContactResidualsError: missing/unparsable file, invalid model (one line listing
                every problem, including what the C++ URDF parser reported), fixed-base URDF
                where a floating one is required, or an unsupported joint type.
        """
        urdf = Path(path)
        if urdf.is_dir():
            return cls._from_directory(urdf, floating, allow_inconsistent)
        if not urdf.is_file():
            raise ContactResidualsError(f"URDF file not found: {urdf}")
        xml = _parse_urdf_xml(urdf)
        problems = validate_urdf_xml(xml)
        if floating is None:  # an invalid tree is reported below, with every problem
            floating = _single_root(xml) != "world"
        pin = _pinocchio()

        def build() -> Any:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                if floating:
                    return pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
                return pin.buildModelFromUrdf(str(urdf))

        pm, said, exc = run_capturing_stderr(build)  # the C++ parser prints to fd 2
        parser_errors, parser_warnings = parser_problems(said)
        if exc is not None and not parser_errors:
            text = str(exc).strip()
            parser_errors = [text.splitlines()[0] if text else type(exc).__name__]
        if any(not p.keepable and not p.link for p in problems) or parser_errors:
            raise_or_warn(urdf, problems, parser_errors)
        if pm is None:  # pragma: no cover - Pinocchio raised, so parser_errors was not empty
            raise ContactResidualsError(f"URDF {urdf} could not be parsed")
        written = problems  # a refusal lists them all, the negligible ones too (as before)
        problems, projected, projected_text = project_negligible(pm, xml, problems)
        if any(not p.keepable for p in problems):
            raise_or_warn(urdf, written)
        parser_errors = check_parsed_model(
            xml, float(sum(Y.mass for Y in pm.inertias)), pm.njoints - (2 if floating else 1)
        )
        root_link = _urdf_root_link(xml, urdf)
        if floating and root_link == "world":
            raise ContactResidualsError(
                f"URDF {urdf} is fixed to the world (root link 'world'); a floating-base robot "
                "is required here (use RobotModel.from_urdf(path, floating=False) for a "
                "fixed-base arm)"
            )
        model = cls._from_pinocchio(
            pm, urdf, xml, root_link, floating, name or str(xml.get("name", urdf.stem)), srdf
        )
        model = replace(
            model, feet=tuple(str(f) for f in feet), foot_kind=foot_kind, foot_ft=foot_ft
        )
        for f in model.feet:
            if f:
                model.frame(f)  # unknown foot frame → clear error
        body_link: dict[int, str] = {}
        for fr in model.frames.values():
            if fr.kind == "link":
                body_link.setdefault(fr.body, fr.name)
        bodies = [body_link.get(b, f"#{b}") for b in range(model.nbodies)]
        body_problems = check_body_inertias(bodies, model.mass, model.com, model.inertia_com)
        problems += body_problems
        if parser_errors or any(not p.keepable or not allow_inconsistent for p in problems):
            raise_or_warn(urdf, written + body_problems, parser_errors)
        kept = raise_or_warn(
            urdf,
            problems,
            parser_errors,
            allow_inconsistent=allow_inconsistent,
            projected=projected_text,
            stacklevel=3,
        )
        kept = [c.report() for c in projected] + kept
        kept += [f"URDF parser: {w}" for w in parser_warnings]
        if parser_warnings:
            warnings.warn(
                f"URDF {urdf}: the URDF parser warned: {'; '.join(parser_warnings)}",
                ModelWarning,
                stacklevel=2,
            )
        return replace(model, validation_warnings=tuple(kept), projected_inertias=projected)

    @classmethod
    def _from_directory(
        cls, folder: Path, floating: bool | None, allow_inconsistent: bool
    ) -> RobotModel:
        """A robot directory (DESIGN.md): ``robot.urdf`` and, for a calibrated robot,
        ``calibration.toml`` (friction and F/T offsets, name, SRDF and feet in ``[robot]``)."""
        urdf, cal = folder / CALIBRATED_URDF, folder / CALIBRATION_FILE
        if not urdf.is_file():
            raise ContactResidualsError(
                f"robot directory {folder} has no {CALIBRATED_URDF}: not a calibrated robot "
                f"directory ({CALIBRATED_URDF} + {CALIBRATION_FILE}) nor a URDF folder"
            )
        if not cal.is_file():
            return cls.from_urdf(urdf, floating=floating, allow_inconsistent=allow_inconsistent)
        head = read_calibration_header(cal)
        model = cls.from_urdf(
            urdf,
            floating=False if head.base == "fixed" else floating,
            name=head.name,
            srdf=head.srdf,
            feet=head.feet,
            foot_kind=head.foot_kind,
            foot_ft=head.foot_ft,
            allow_inconsistent=allow_inconsistent,
        )
        calib = read_calibration(cal, model.joint_names)
        for f in calib.ft_offsets:
            model.frame(f)  # unknown frame → clear error
        return replace(model, calibration=calib)

    @classmethod
    def _from_pinocchio(
        cls,
        pm: Any,
        urdf: Path,
        xml: ET.Element,
        root_link: str,
        floating: bool,
        name: str,
        srdf: str | os.PathLike[str] | None,
    ) -> RobotModel:
        pin = _pinocchio()
        first = 2 if floating else 1  # first Pinocchio joint that is an actuated joint
        pin_joints = list(range(first, pm.njoints))
        n = len(pin_joints)
        data = pm.createData()
        pin.forwardKinematics(pm, data, pin.neutral(pm))

        parent = np.full(n + 1, -1, dtype=np.int64)
        jtype = np.zeros(n + 1, dtype=np.int64)
        cont = np.zeros(n + 1, dtype=bool)
        S = np.zeros((n + 1, 6))
        E = np.tile(np.eye(3), (n + 1, 1, 1))
        r = np.zeros((n + 1, 3))
        inertia = np.zeros((n + 1, 6, 6))
        mass = np.zeros(n + 1)
        com = np.zeros((n + 1, 3))
        icom = np.zeros((n + 1, 3, 3))
        lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
        eff, vel = np.full(n, np.inf), np.full(n, np.inf)

        def body_of_pin_joint(j: int) -> int:
            return j - first + 1 if j >= first else 0

        base_pin = 1 if floating else 0
        for b, j in enumerate([base_pin, *pin_joints]):
            Y = pm.inertias[j]
            mass[b] = Y.mass
            com[b] = Y.lever
            icom[b] = Y.inertia
            inertia[b] = spatial_inertia(float(Y.mass), np.array(Y.lever), np.array(Y.inertia))
        for b, j in enumerate(pin_joints, start=1):
            jm = pm.joints[j]
            short = jm.shortname()
            if jm.nv != 1:
                raise ContactResidualsError(
                    f"joint {pm.names[j]!r}: unsupported Pinocchio joint {short} (nv={jm.nv})"
                )
            parent[b] = body_of_pin_joint(pm.parents[j])
            S_pin = np.array(data.joints[j].S).reshape(6)  # [linear; angular], joint frame
            lin, ang = S_pin[:3], S_pin[3:]
            if np.linalg.norm(ang) > 0.5 and np.linalg.norm(lin) < 1e-12:
                jtype[b] = JOINT_REVOLUTE
            elif np.linalg.norm(lin) > 0.5 and np.linalg.norm(ang) < 1e-12:
                jtype[b] = JOINT_PRISMATIC
            else:
                raise ContactResidualsError(f"joint {pm.names[j]!r}: unsupported motion {short}")
            S[b, :3], S[b, 3:] = ang, lin
            cont[b] = jm.nq == 2
            M = pm.jointPlacements[j]  # λ_M_i0: pose of joint frame in parent body frame
            E[b] = np.array(M.rotation).T
            r[b] = np.array(M.translation)
            iq, iv = jm.idx_q, jm.idx_v
            if not cont[b]:
                lo[b - 1] = pm.lowerPositionLimit[iq]
                hi[b - 1] = pm.upperPositionLimit[iq]
            eff[b - 1] = pm.effortLimit[iv]
            vel[b - 1] = pm.velocityLimit[iv]
        # Pinocchio reports +-max float for unbounded limits
        lo[lo < -1e30] = -np.inf
        hi[hi > 1e30] = np.inf

        frames: dict[str, Frame] = {}
        link_names: list[str] = []
        for f in pm.frames:
            if f.name == "universe" or (floating and f.name == "root_joint"):
                continue
            if f.type == pin.FrameType.BODY:
                kind = "link"
                link_names.append(f.name)
            elif f.type == pin.FrameType.FIXED_JOINT:
                kind = "fixed_joint"
            elif f.type == pin.FrameType.JOINT:
                kind = "joint"
            else:
                continue
            body = body_of_pin_joint(f.parentJoint)
            frames[f.name] = Frame(
                f.name,
                body,
                np.array(f.placement.rotation),
                np.array(f.placement.translation),
                kind,
            )
        if root_link not in frames:
            frames[root_link] = Frame(root_link, 0, np.eye(3), np.zeros(3), "link")
            link_names.insert(0, root_link)

        collision = tuple(_collision_geometry(xml, urdf, frames))
        return cls(
            name=name,
            urdf_path=str(urdf.resolve()),
            floating=floating,
            joint_names=tuple(pm.names[j] for j in pin_joints),
            parent=parent,
            joint_type=jtype,
            continuous=cont,
            S=S,
            X_T_E=E,
            X_T_r=r,
            inertia=inertia,
            mass=mass,
            com=com,
            inertia_com=icom,
            lower_limit=lo,
            upper_limit=hi,
            effort_limit=eff,
            velocity_limit=vel,
            frames=frames,
            link_names=tuple(link_names),
            collision=collision,
            root_link=root_link,
            srdf_path=str(srdf) if srdf else None,
            _pin_model=pm,
        )

    # ------------------------------------------------------------------ basic queries
    @property
    def n(self) -> int:
        """Number of actuated joints."""
        return len(self.joint_names)

    @property
    def nbodies(self) -> int:
        """Number of moving bodies including the base (n + 1)."""
        return self.n + 1

    @property
    def total_mass(self) -> float:
        return float(self.mass.sum())

    @property
    def pinocchio_model(self) -> Any:
        """The Pinocchio model parsed from the same URDF (free-flyer root if floating), with
        the same inertias as this model (negligible inconsistencies projected)."""
        return self._pin_model

    def frame(self, name: str) -> Frame:
        """A link or fixed frame by URDF name (clear error when unknown)."""
        try:
            return self.frames[name]
        except KeyError:
            raise ContactResidualsError(
                f"unknown frame {name!r} for robot {self.name!r} (links: "
                f"{', '.join(self.link_names[:6])}, ...)"
            ) from None

    def joint_index(self, name: str) -> int:
        """Index of a joint in ``q`` by URDF name."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise ContactResidualsError(f"unknown joint {name!r} for robot {self.name!r}") from None

    def body_of(self, frame_name: str) -> int:
        return self.frame(frame_name).body

    @cached_property
    def ancestors(self) -> NDArray[np.bool_]:
        """(n+1, n) mask: ``ancestors[b, j]`` is True when joint j moves body b."""
        A = np.zeros((self.n + 1, self.n), dtype=bool)
        for b in range(1, self.n + 1):
            A[b] = A[self.parent[b]]
            A[b, b - 1] = True
        return A

    @cached_property
    def tree_int(self) -> NDArray[np.int64]:
        """Packed integer tree for the kernels: columns (parent, joint_type)."""
        return np.ascontiguousarray(np.stack([self.parent, self.joint_type], axis=1))

    @cached_property
    def tree_float(self) -> Array:
        """Packed float tree for the kernels: columns S(6), E_T(9), r_T(3), I(36)."""
        nb = self.n + 1
        return np.ascontiguousarray(
            np.concatenate(
                [
                    self.S,
                    self.X_T_E.reshape(nb, 9),
                    self.X_T_r,
                    self.inertia.reshape(nb, 36),
                ],
                axis=1,
            )
        )

    def reference_posture(self, name: str | None = None) -> Array:
        """A named joint posture from the SRDF (``group_state``), zeros if none is known.

        Args:
            name: posture name (default: the registry's standing posture, e.g. Talos's
                ``half_sitting``).
        """
        q = np.zeros(self.n)
        if not self.srdf_path:
            return q
        if name is None:
            entry = ROBOTS.get(self.name)
            name = entry.posture if entry else None
        if name is None:
            return q
        root = ET.parse(self.srdf_path).getroot()
        found = False
        for gs in root.findall("group_state"):
            if gs.get("name") != name:
                continue
            found = True
            for j in gs.findall("joint"):
                jn = j.get("name", "")
                if jn in self.joint_names:
                    vals = _floats(j.get("value"), [0.0])
                    q[self.joint_names.index(jn)] = vals[0]
        if not found:
            raise ContactResidualsError(f"posture {name!r} not in {self.srdf_path}")
        return q

    # ------------------------------------------------------------------ Pinocchio bridge
    def pinocchio_configuration(self, state: Any) -> tuple[Array, Array]:
        """Pinocchio (q, v) of a :class:`RobotState` (tests and benchmarks only).

        Pinocchio's free-flyer velocity is [linear; angular] in the base frame; continuous
        joints take (cos, sin).
        """
        pm = self._pin_model
        q = np.zeros(pm.nq)
        v = np.zeros(pm.nv)
        first = 2 if self.floating else 1
        if self.floating:
            p = state.base_position if state.base_position is not None else np.zeros(3)
            q[:3] = p
            q[3:7] = state.base_quaternion
            v[:3] = state.base_linear_velocity
            v[3:6] = state.base_angular_velocity
        for b in range(1, self.n + 1):
            jm = pm.joints[first + b - 1]
            qi = state.q[b - 1]
            if self.continuous[b]:
                q[jm.idx_q], q[jm.idx_q + 1] = np.cos(qi), np.sin(qi)
            else:
                q[jm.idx_q] = qi
            v[jm.idx_v] = state.dq[b - 1]
        return q, v


def visual_geometry(robot: RobotModel) -> tuple[CollisionGeometry, ...]:
    """The ``<visual>`` elements of the robot's URDF, placed like :attr:`RobotModel.collision`
    (package:// mesh paths resolved; URDF materials are not read)."""
    urdf = Path(robot.urdf_path)
    return tuple(_collision_geometry(_parse_urdf_xml(urdf), urdf, robot.frames, "visual"))


def _collision_geometry(
    xml: ET.Element, urdf: Path, frames: dict[str, Frame], tag: str = "collision"
) -> list[CollisionGeometry]:
    out: list[CollisionGeometry] = []
    for link in xml.findall("link"):
        lname = link.get("name", "")
        fr = frames.get(lname)
        if fr is None:
            continue
        for col in link.findall(tag):
            org = col.find("origin")
            xyz = _floats(org.get("xyz") if org is not None else None, [0, 0, 0])
            rpy = _floats(org.get("rpy") if org is not None else None, [0, 0, 0])
            R_lg = rpy_to_matrix(rpy)
            geom = col.find("geometry")
            if geom is None or len(geom) == 0:
                continue
            g = geom[0]
            kind = g.tag
            size = np.zeros(0)
            mesh_path = mesh_error = ""
            scale = np.ones(3)
            if kind == "box":
                size = _floats(g.get("size"), [0, 0, 0])
            elif kind in ("cylinder", "capsule"):
                size = np.array([float(g.get("radius", 0)), float(g.get("length", 0))])
            elif kind == "sphere":
                size = np.array([float(g.get("radius", 0))])
            elif kind == "mesh":
                try:
                    mesh_path = resolve_package_uri(g.get("filename", ""), urdf)
                except ContactResidualsError as exc:  # reported when the mesh is needed
                    mesh_error = f"link {lname!r}: collision {exc}"
                scale = _floats(g.get("scale"), [1, 1, 1])
                if scale.size == 1:
                    scale = np.repeat(scale, 3)
            else:
                continue
            out.append(
                CollisionGeometry(
                    link=lname,
                    body=fr.body,
                    kind=kind,
                    link_R_geom=R_lg,
                    link_p_geom=xyz,
                    body_R_geom=fr.body_R_frame @ R_lg,
                    body_p_geom=fr.body_p_frame + fr.body_R_frame @ xyz,
                    size=size,
                    mesh_path=mesh_path,
                    mesh_scale=scale,
                    mesh_error=mesh_error,
                )
            )
    return out
