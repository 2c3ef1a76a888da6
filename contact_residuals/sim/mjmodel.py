"""Build a MuJoCo model from the robot's URDF.

The URDF is imported with its geometry stripped (MuJoCo cannot read COLLADA meshes and resolves
no ``package://`` paths) and with ``fusestatic`` off, so that every URDF link stays a MuJoCo body
with the URDF's name and placement. The builder then

* sets every body's inertial from the URDF (tiny regularization for point masses, which MuJoCo
  refuses; see :data:`INERTIA_EPS`),
* adds a free joint on the root link (frame F0), a floor plane and box/sphere contact geometry at
  the soles, sized from the URDF collision geometry (COLLADA ``up_axis`` honoured),
* zeroes joint damping, friction and limits, sets the armature, adds one motor per joint,
* optionally adds the URDF visual meshes MuJoCo can read (STL/OBJ) for offscreen rendering.

Only the foot geoms collide, and only with the floor. The ground is a spring-damper: MuJoCo
``solref = (-stiffness, -damping)``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from contact_residuals.dynamics.model import RobotModel
from contact_residuals.dynamics.robot_files import resolve_package_uri
from contact_residuals.errors import ContactResidualsError

__all__ = [
    "MujocoRobot",
    "GroundParams",
    "build_mujoco_model",
    "foot_contact_shapes",
    "point_foot_radius",
    "urdf_inertials",
    "mesh_vertices",
    "INERTIA_EPS",
]

Array = NDArray[np.float64]

#: Rotational inertia (kg m²) added to bodies whose URDF inertia is singular (point masses).
INERTIA_EPS = 1e-9

FLOOR_NAME = "floor"
FOOT_RGBA = (0.9, 0.5, 0.1, 0.6)


@dataclass(frozen=True)
class GroundParams:
    """Spring-damper ground contact.

    Attributes:
        stiffness: MuJoCo reference stiffness (``solref[0] = -stiffness``), 1/s² per m of
            penetration acting on the constraint's effective mass.
        damping: MuJoCo reference damping (``solref[1] = -damping``), 1/s.
        friction: Coulomb friction coefficient (sliding).
        solimp: MuJoCo impedance (d0, dwidth, width, mid, power).
    """

    stiffness: float = 2.0e4
    damping: float = 300.0
    friction: float = 1.0
    solimp: tuple[float, float, float, float, float] = (0.95, 0.99, 0.002, 0.5, 2.0)


@dataclass
class MujocoRobot:
    """A compiled MuJoCo model and its index maps to the :class:`RobotModel`.

    Attributes:
        robot: the project's robot model (same URDF).
        model: the compiled ``mujoco.MjModel``.
        qpos_adr: (n,) qpos address of each joint, in ``robot.joint_names`` order.
        dof_adr: (n,) dof (qvel) address of each joint, in ``robot.joint_names`` order.
        actuator_ids: (n,) motor id of each joint, in ``robot.joint_names`` order.
        root_body: MuJoCo body id of the root link (F0).
        foot_bodies: MuJoCo body ids of the sole frames (``robot.feet`` order).
        foot_geoms: for each foot, the ids of its contact geoms.
        armature: (n,) armature per joint (kg m²), in ``robot.joint_names`` order.
        info: what the builder did (regularized inertias, foot shapes...), for metadata.
    """

    robot: RobotModel
    model: Any
    qpos_adr: NDArray[np.int64]
    dof_adr: NDArray[np.int64]
    actuator_ids: NDArray[np.int64]
    root_body: int
    foot_bodies: tuple[int, ...]
    foot_geoms: tuple[tuple[int, ...], ...]
    armature: Array
    info: dict[str, Any] = field(default_factory=dict)

    def body_id(self, link: str) -> int:
        """MuJoCo body id of a URDF link (one-line error when unknown)."""
        bid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, link)
        if bid < 0:
            raise ContactResidualsError(f"unknown link {link!r} for robot {self.robot.name!r}")
        return int(bid)


# ---------------------------------------------------------------------------- URDF parsing
def _floats(text: str | None, default: list[float]) -> Array:
    if text is None:
        return np.array(default, dtype=float)
    return np.array([float(t) for t in text.split()], dtype=float)


def _rpy_to_matrix(rpy: Array) -> Array:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def _origin(elem: ET.Element) -> tuple[Array, Array]:
    org = elem.find("origin")
    xyz = _floats(org.get("xyz") if org is not None else None, [0, 0, 0])
    rpy = _floats(org.get("rpy") if org is not None else None, [0, 0, 0])
    return _rpy_to_matrix(rpy), xyz


def _mat2quat(R: Array) -> Array:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).reshape(9))
    return q


def _urdf_inertials(xml: ET.Element) -> dict[str, tuple[float, Array, Array]]:
    """Per link: (mass, com in link frame, rotational inertia about the com in link frame)."""
    out: dict[str, tuple[float, Array, Array]] = {}
    for link in xml.findall("link"):
        ine = link.find("inertial")
        if ine is None:
            continue
        R, xyz = _origin(ine)
        m_el = ine.find("mass")
        mass = float(m_el.get("value", 0.0)) if m_el is not None else 0.0
        i_el = ine.find("inertia")
        I = np.zeros((3, 3))
        if i_el is not None:
            g = {k: float(i_el.get(k, 0.0)) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")}
            I = np.array(
                [
                    [g["ixx"], g["ixy"], g["ixz"]],
                    [g["ixy"], g["iyy"], g["iyz"]],
                    [g["ixz"], g["iyz"], g["izz"]],
                ]
            )
        out[link.get("name", "")] = (mass, xyz, R @ I @ R.T)
    return out


def urdf_inertials(robot: RobotModel) -> dict[str, tuple[float, Array, Array]]:
    """Per URDF link of ``robot``: (mass, CoM in the link frame, inertia about the CoM)."""
    return _urdf_inertials(ET.parse(robot.urdf_path).getroot())


def _stripped_urdf(xml: ET.Element) -> str:
    """The URDF without geometry/plugins and with a MuJoCo compiler block that keeps links."""
    root = ET.fromstring(ET.tostring(xml))
    for link in root.findall("link"):
        for tag in ("visual", "collision", "inertial"):
            for e in link.findall(tag):
                link.remove(e)
    for tag in ("transmission", "gazebo", "mujoco"):
        for e in root.findall(tag):
            root.remove(e)
    mj = ET.SubElement(root, "mujoco")
    ET.SubElement(
        mj,
        "compiler",
        fusestatic="false",
        discardvisual="false",
        inertiafromgeom="false",
        balanceinertia="false",
        strippath="false",
        angle="radian",
    )
    return ET.tostring(root, encoding="unicode")


# ---------------------------------------------------------------------------- meshes
def _dae_vertices(path: str) -> Array:
    """Vertex positions of a COLLADA file, converted to Z-up (the ``up_axis`` is honoured)."""
    root = ET.parse(path).getroot()
    ns = root.tag.split("}")[0] + "}" if root.tag.startswith("{") else ""
    up = root.find(f"{ns}asset/{ns}up_axis")
    chunks = []
    for mesh in root.iter(f"{ns}mesh"):
        sources = {s.get("id"): s for s in mesh.findall(f"{ns}source")}
        for vert in mesh.findall(f"{ns}vertices"):
            for inp in vert.findall(f"{ns}input"):
                if inp.get("semantic") != "POSITION":
                    continue
                src = sources.get((inp.get("source") or "").lstrip("#"))
                arr = src.find(f"{ns}float_array") if src is not None else None
                if arr is not None and arr.text:
                    chunks.append(np.array(arr.text.split(), dtype=float).reshape(-1, 3))
    if not chunks:
        raise ContactResidualsError(f"no vertices in COLLADA mesh {path}")
    V = np.vstack(chunks)
    axis = (up.text or "Y_UP").strip().upper() if up is not None else "Y_UP"
    # COLLADA's default is Y_UP; Pinocchio/coal ignore this, viewers rotate to Z-up.
    if axis == "Y_UP":
        V = V @ np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]).T
    elif axis == "X_UP":
        V = V @ np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]).T
    return V


def mesh_vertices(path: str, scale: Array | None = None) -> Array:
    """Vertices (N, 3) of a mesh file (STL/OBJ via trimesh, COLLADA parsed here, Z-up)."""
    if path.lower().endswith(".dae"):
        V = _dae_vertices(path)
    else:
        import trimesh

        mesh: Any = trimesh.load(path, force="mesh")
        V = np.asarray(mesh.vertices, dtype=np.float64)
    return V * (np.ones(3) if scale is None else np.asarray(scale, dtype=float))


@dataclass(frozen=True)
class FootShape:
    """Contact geometry of one foot, in its sole frame.

    Attributes:
        kind: ``"box"`` or ``"spheres"``.
        center: box centre (3,) or sphere centres (k, 3), sole frame.
        size: box half sizes (3,) or sphere radii (k,).
        down: +1 when the sole frame's z axis points out of the foot (towards the floor),
            -1 when it points into the foot.
    """

    kind: str
    center: Array
    size: Array
    down: float


BOX_THICKNESS = 0.01  # m; only the bottom face matters


def foot_contact_shapes(robot: RobotModel) -> list[FootShape]:
    """Foot contact geometry per sole frame, from the URDF collision geometry of the foot body.

    URDF spheres become contact spheres (G1); meshes, boxes and cylinders become one box
    whose bottom face is the lowest extent of the geometry along the sole normal. Point feet
    (``robot.foot_kind == "point"``) get one sphere each, see :func:`point_foot_radius`.
    """
    shapes = []
    for foot in robot.feet:
        if not foot:
            raise ContactResidualsError(f"robot {robot.name!r} has no foot frames defined")
        if robot.foot_kind == "point":
            r = point_foot_radius(robot, foot)
            shapes.append(FootShape("spheres", np.zeros((1, 3)), np.array([r]), 1.0))
            continue
        sole = robot.frame(foot)
        geoms = [c for c in robot.collision if c.body == sole.body]
        if not geoms:
            raise ContactResidualsError(f"no collision geometry on the body of foot {foot!r}")
        sole_R_body = sole.body_R_frame.T

        def to_sole(P: Array, sole_R_body: Array = sole_R_body, sole: Any = sole) -> Array:
            return (sole_R_body @ (P - sole.body_p_frame).T).T

        spheres = [g for g in geoms if g.kind == "sphere"]
        if spheres:
            centers = to_sole(np.array([g.body_p_geom for g in spheres]))
            radii = np.array([g.size[0] for g in spheres])
            down = -1.0 if np.mean(centers[:, 2]) < 0 else 1.0
            shapes.append(FootShape("spheres", centers, radii, down))
            continue
        pts = []
        for g in geoms:
            if g.kind == "mesh":
                if g.mesh_error:
                    raise ContactResidualsError(g.mesh_error)
                V = mesh_vertices(g.mesh_path, g.mesh_scale)
            elif g.kind == "box":
                h = g.size / 2
                V = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
                V = V * h
            elif g.kind in ("cylinder", "capsule"):
                r, L = g.size
                V = np.array(
                    [
                        [sx * r, sy * r, sz * L / 2]
                        for sx in (-1, 1)
                        for sy in (-1, 1)
                        for sz in (-1, 1)
                    ]
                )
            else:
                continue
            pts.append(to_sole((g.body_R_geom @ V.T).T + g.body_p_geom))
        P = np.vstack(pts)
        lo, hi = P.min(axis=0), P.max(axis=0)
        # The sole frame lies on the sole: the foot extends away from it on one side of z.
        down = -1.0 if abs(lo[2]) < abs(hi[2]) else 1.0
        z_bottom = lo[2] if down < 0 else hi[2]
        center = np.array(
            [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, z_bottom - down * BOX_THICKNESS / 2]
        )
        half = np.array([(hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2, BOX_THICKNESS / 2])
        shapes.append(FootShape("box", center, half, down))
    return shapes


def point_foot_radius(robot: RobotModel, foot: str) -> float:
    """Radius (m) of a point foot's contact sphere, which is centred on the foot frame.

    The radius of the URDF collision sphere of the foot link when it has one (B1, ANYmal C),
    else half the extent along the foot frame's z axis of the link's collision geometry (the
    foot meshes of Go2 and Solo12, centred on their frames). The sphere is centred on the
    frame whatever the URDF's sphere offset (ANYmal C's sphere is 2.25 cm above its FOOT
    frame): the point foot of the estimator is then the contact sphere's centre, the one
    point of the foot every normal force passes through.

    Raises:
        ContactResidualsError: the foot link has no usable collision geometry.
    """
    fr = robot.frame(foot)
    geoms = [c for c in robot.collision if c.link == foot] or [
        c for c in robot.collision if c.body == fr.body
    ]
    spheres = [g for g in geoms if g.kind == "sphere"]
    if spheres:
        return float(spheres[0].size[0])
    zs = []
    for g in geoms:
        if g.kind == "mesh" and not g.mesh_error:
            V = mesh_vertices(g.mesh_path, g.mesh_scale)
        elif g.kind == "box":
            V = _BOX_UNIT * (g.size / 2)
        else:
            continue
        P = (g.body_R_geom @ V.T).T + g.body_p_geom  # body frame
        zs.append((fr.body_R_frame.T @ (P - fr.body_p_frame).T)[2])
    if not zs:
        raise ContactResidualsError(
            f"no collision sphere, mesh or box on point foot {foot!r} of robot {robot.name!r}"
        )
    z = np.concatenate(zs)
    return float((z.max() - z.min()) / 2)


_BOX_UNIT = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)


def _add_visuals(spec: Any, xml: ET.Element, urdf: Path, info: dict[str, Any]) -> None:
    """Add the URDF visual geometry MuJoCo can read (no collisions, group 1)."""
    meshes: dict[tuple[str, tuple[float, ...]], str] = {}
    skipped = 0
    for link in xml.findall("link"):
        body = spec.body(link.get("name", ""))
        if body is None:
            continue
        for vis in link.findall("visual"):
            R, xyz = _origin(vis)
            geom_el = vis.find("geometry")
            if geom_el is None or len(geom_el) == 0:
                continue
            g = geom_el[0]
            kw: dict[str, Any] = {}
            if g.tag == "mesh":
                try:
                    path = resolve_package_uri(g.get("filename", ""), urdf)
                except ContactResidualsError:
                    path = ""  # a missing visual mesh is only not drawn
                if not path.lower().endswith((".stl", ".obj")):
                    skipped += 1
                    continue
                scale = _floats(g.get("scale"), [1, 1, 1])
                scale = np.repeat(scale, 3) if scale.size == 1 else scale
                key = (path, tuple(scale))
                if key not in meshes:
                    meshes[key] = f"vis_mesh_{len(meshes)}"
                    spec.add_mesh(name=meshes[key], file=path, scale=scale)
                kw = {"type": mujoco.mjtGeom.mjGEOM_MESH, "meshname": meshes[key]}
            elif g.tag == "box":
                half = _floats(g.get("size"), [0.0] * 3) / 2
                kw = {"type": mujoco.mjtGeom.mjGEOM_BOX, "size": half}
            elif g.tag == "cylinder":
                kw = {
                    "type": mujoco.mjtGeom.mjGEOM_CYLINDER,
                    "size": [float(g.get("radius", 0)), float(g.get("length", 0)) / 2, 0],
                }
            elif g.tag == "sphere":
                kw = {"type": mujoco.mjtGeom.mjGEOM_SPHERE, "size": [float(g.get("radius", 0))] * 3}
            else:
                continue
            body.add_geom(
                pos=xyz,
                quat=_mat2quat(R),
                contype=0,
                conaffinity=0,
                group=1,
                mass=0,
                rgba=(0.7, 0.7, 0.75, 1.0),
                **kw,
            )
    info["visual_meshes"] = len(meshes)
    info["visual_skipped"] = skipped


def _add_imu(spec: Any, robot: RobotModel, frame: str) -> None:
    """Site ``imu`` at a URDF frame (a link, or a fixed frame placed on its link) with a
    gyro and an accelerometer (MuJoCo: specific force, +g up at rest)."""
    fr = robot.frame(frame)
    body = spec.body(frame)
    pos, R = np.zeros(3), np.eye(3)
    if body is None:
        # a fixed frame: MuJoCo keeps the moving body's URDF link; place the site on it
        link = next(
            (
                name
                for name in robot.link_names
                if robot.frames[name].body == fr.body
                and np.allclose(robot.frames[name].body_p_frame, 0.0)
                and np.allclose(robot.frames[name].body_R_frame, np.eye(3))
            ),
            None,
        )
        body = spec.body(link) if link is not None else None
        if body is None:
            raise ContactResidualsError(f"IMU frame {frame!r} is not on a MuJoCo body")
        pos, R = fr.body_p_frame, fr.body_R_frame
    body.add_site(name="imu", pos=pos, quat=_mat2quat(R), size=[0.01, 0.0, 0.0])
    spec.add_sensor(name="imu_gyro", type=mujoco.mjtSensor.mjSENS_GYRO,
                    objtype=mujoco.mjtObj.mjOBJ_SITE, objname="imu")  # fmt: skip
    spec.add_sensor(name="imu_accel", type=mujoco.mjtSensor.mjSENS_ACCELEROMETER,
                    objtype=mujoco.mjtObj.mjOBJ_SITE, objname="imu")  # fmt: skip


# ---------------------------------------------------------------------------- builder
def build_mujoco_model(
    robot: RobotModel,
    *,
    timestep: float = 1e-3,
    ground: GroundParams | None = None,
    armature: dict[str, float] | float | None = None,
    damping: dict[str, float] | float | None = None,
    frictionloss: dict[str, float] | float | None = None,
    visual: bool = False,
    integrator: str = "euler",
    inertials: dict[str, tuple[float, Array, Array]] | None = None,
    imu_frame: str | None = None,
    fixed_base: bool | None = None,
) -> MujocoRobot:
    """Compile a MuJoCo model of ``robot`` standing on a spring-damper floor, or of a
    fixed-base robot on its mount (no free joint, no floor, no feet).

    Args:
        robot: the robot (its URDF is re-imported; names and placements are the URDF's).
        timestep: simulator step (s).
        ground: floor contact parameters (default :class:`GroundParams`).
        armature: rotor inertia per joint name (or one value for all); default 0.
        damping: viscous joint damping per joint name (or one value); default 0.
        frictionloss: dry joint friction per joint name (or one value); default 0.
        visual: add visual meshes for rendering (slower to compile).
        integrator: ``"euler"`` (semi-implicit), ``"implicitfast"`` or ``"rk4"``.
        inertials: per URDF link (mass, CoM, inertia about the CoM) replacing the URDF's
            (a perturbed "true" robot, see :mod:`.model_error`).
        imu_frame: URDF frame of an IMU: a site there with MuJoCo ``gyro`` and
            ``accelerometer`` sensors (sensordata [0:3] and [3:6], noise free).
        fixed_base: the root link welded to the world at the origin, upright (default: the
            robot's own, ``not robot.floating``).

    Returns:
        The compiled model with its index maps.

    Raises:
        ContactResidualsError: unknown joint names, or a URDF MuJoCo cannot compile.
    """
    ground = ground or GroundParams()
    urdf = Path(robot.urdf_path)
    xml = ET.parse(urdf).getroot()
    try:
        spec = mujoco.MjSpec.from_string(_stripped_urdf(xml))
    except Exception as exc:  # mujoco raises plain ValueError with multi-line text
        msg = " ".join(str(exc).split())
        raise ContactResidualsError(f"MuJoCo cannot import {urdf.name}: {msg}") from None
    info: dict[str, Any] = {"inertia_regularized": []}

    # Inertials from the URDF, expressed in each link (body) frame. A link whose inertia the
    # model loader projected (a negligible inconsistency MuJoCo would refuse, e.g. ANYmal C's
    # cameras) gets the projected principal moments about its own principal axes: the
    # simulated robot is the robot the estimator loads.
    projected = {c.link: np.asarray(c.projected, float) for c in robot.projected_inertias}
    info["inertia_projected"] = sorted(projected)
    for lname, (mass, com, I) in (inertials or _urdf_inertials(xml)).items():
        if lname in projected:
            _, V = np.linalg.eigh(I)
            I = V @ np.diag(projected[lname]) @ V.T
        body = spec.body(lname)
        if body is None:
            continue
        body.explicitinertial = True
        body.mass = mass
        body.ipos = com
        body.iquat = [1.0, 0.0, 0.0, 0.0]
        if mass <= 0.0:
            body.inertia = [0.0, 0.0, 0.0]
            body.fullinertia = [np.nan] * 6
            continue
        w = np.linalg.eigvalsh(I)
        if w.min() < INERTIA_EPS or w[0] + w[1] < w[2] * (1 - 1e-9):
            I = I + INERTIA_EPS * np.eye(3)
            info["inertia_regularized"].append(lname)
        body.fullinertia = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]

    fixed = (not robot.floating) if fixed_base is None else bool(fixed_base)
    root = spec.body(robot.root_link)
    if root is None and not (fixed and robot.root_link == "world"):
        raise ContactResidualsError(f"root link {robot.root_link!r} not found by MuJoCo")
    if not fixed:
        root.add_freejoint(name="root_free")

    names = set(robot.joint_names)

    def per_joint(values: dict[str, float] | float | None, what: str) -> dict[str, float]:
        if values is None:
            return {}
        if isinstance(values, (int, float)):
            return dict.fromkeys(robot.joint_names, float(values))
        unknown = sorted(set(values) - names)
        if unknown:
            raise ContactResidualsError(f"{what}: unknown joint {unknown[0]!r}")
        return {k: float(v) for k, v in values.items()}

    arm = per_joint(armature, "armature")
    damp = per_joint(damping, "damping")
    fric = per_joint(frictionloss, "frictionloss")
    for j in spec.joints:
        if j.type == mujoco.mjtJoint.mjJNT_FREE:
            continue
        j.damping = [damp.get(j.name, 0.0), 0.0, 0.0]
        j.frictionloss = fric.get(j.name, 0.0)
        j.armature = arm.get(j.name, 0.0)
        j.stiffness = [0.0, 0.0, 0.0]
        # Limits would add constraint torques that are neither motor nor external.
        j.limited = mujoco.mjtLimited.mjLIMITED_FALSE
        j.actfrclimited = mujoco.mjtLimited.mjLIMITED_FALSE
    for jn in robot.joint_names:
        spec.add_actuator(
            name=f"motor_{jn}",
            target=jn,
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            gainprm=[1.0] + [0.0] * 9,
            ctrllimited=mujoco.mjtLimited.mjLIMITED_FALSE,
        )

    solref = [-float(ground.stiffness), -float(ground.damping)]
    feet_of_model = () if fixed else tuple(robot.feet)
    if not fixed:
        spec.worldbody.add_geom(
            name=FLOOR_NAME,
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[5.0, 5.0, 0.1],
            contype=1,
            conaffinity=2,
            condim=3,
            friction=[ground.friction, 0.005, 0.0001],
            solref=solref,
            solimp=list(ground.solimp),
            rgba=(0.85, 0.85, 0.8, 1.0),
        )
    shapes = foot_contact_shapes(robot) if not fixed else []
    foot_geom_names: list[list[str]] = []
    for foot, shape in zip(feet_of_model, shapes, strict=False):
        body = spec.body(foot)
        if body is None:
            raise ContactResidualsError(f"foot frame {foot!r} is not a MuJoCo body")
        gnames = []
        common = {
            "contype": 2,
            "conaffinity": 1,
            "condim": 3,
            "group": 3,
            "friction": [ground.friction, 0.005, 0.0001],
            "solref": solref,
            "solimp": list(ground.solimp),
            "mass": 0.0,
            "rgba": FOOT_RGBA,
        }
        if shape.kind == "box":
            gnames.append(f"{foot}_contact")
            body.add_geom(
                name=gnames[-1],
                type=mujoco.mjtGeom.mjGEOM_BOX,
                pos=shape.center,
                size=shape.size,
                **common,
            )
        else:
            for i, (c, r) in enumerate(zip(shape.center, shape.size, strict=False)):
                gnames.append(f"{foot}_contact_{i}")
                body.add_geom(
                    name=gnames[-1],
                    type=mujoco.mjtGeom.mjGEOM_SPHERE,
                    pos=c,
                    size=[r, 0, 0],
                    **common,
                )
        foot_geom_names.append(gnames)
    info["foot_down"] = [s.down for s in shapes]
    info["foot_shapes"] = [
        {
            "kind": s.kind,
            "center": np.round(s.center, 5).tolist(),
            "size": np.round(s.size, 5).tolist(),
        }
        for s in shapes
    ]

    if imu_frame is not None:
        _add_imu(spec, robot, imu_frame)

    if visual:
        _add_visuals(spec, xml, urdf, info)
        spec.worldbody.add_light(pos=[0, -2, 4], dir=[0, 0.4, -1], diffuse=[0.8, 0.8, 0.8])
        spec.visual.global_.offwidth = 1280
        spec.visual.global_.offheight = 960

    opt = spec.option
    opt.timestep = float(timestep)
    opt.gravity = [0.0, 0.0, -9.81]
    opt.integrator = {
        "euler": mujoco.mjtIntegrator.mjINT_EULER,
        "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
        "rk4": mujoco.mjtIntegrator.mjINT_RK4,
    }[integrator]
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
    opt.iterations = 100
    opt.tolerance = 1e-10
    try:
        model = spec.compile()
    except Exception as exc:
        msg = " ".join(str(exc).split())
        raise ContactResidualsError(f"MuJoCo cannot compile {robot.name!r}: {msg}") from None

    def jid(name: str) -> int:
        i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if i < 0:
            raise ContactResidualsError(f"joint {name!r} missing from the MuJoCo model")
        return int(i)

    jids = [jid(n) for n in robot.joint_names]
    qpos_adr = np.array([model.jnt_qposadr[i] for i in jids], dtype=np.int64)
    dof_adr = np.array([model.jnt_dofadr[i] for i in jids], dtype=np.int64)
    act = np.array(
        [
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"motor_{n}")
            for n in robot.joint_names
        ],
        dtype=np.int64,
    )
    root_id = max(0, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, robot.root_link))
    if not fixed and (
        model.body_dofadr[root_id] != 0 or model.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE
    ):
        raise ContactResidualsError("internal: the free joint must come first")
    feet = tuple(int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f)) for f in feet_of_model)
    fgeoms = tuple(
        tuple(int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g)) for g in names_)
        for names_ in foot_geom_names
    )
    return MujocoRobot(
        robot=robot,
        model=model,
        qpos_adr=qpos_adr,
        dof_adr=dof_adr,
        actuator_ids=act,
        root_body=int(root_id),
        foot_bodies=feet,
        foot_geoms=fgeoms,
        armature=np.array([arm.get(n, 0.0) for n in robot.joint_names]),
        info=info,
    )
