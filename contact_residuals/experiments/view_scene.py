"""The static part of the 3-D view: the robot's visual meshes per moving body (decimated)
and the markers (points, arrows), as MeshCat scene commands.

MeshCat (``meshcat`` on PyPI, the viewer of Pinocchio's ``MeshcatVisualizer``) is used as a
dependency: its Python classes build and serialize the scene (``set_object`` commands,
msgpack), its bundled three.js viewer (``viewer/dist/main.min.js`` of the installed package)
renders it in the page. Nothing of it is copied into this project; the bundle is read from
the installed package when a page is written.
"""

from __future__ import annotations

import struct
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.contacts.geometry import geometry_mesh
from contact_residuals.dynamics.model import CollisionGeometry, RobotModel, visual_geometry
from contact_residuals.errors import ContactResidualsError

Array = NDArray[np.float64]

__all__ = [
    "BodyMesh",
    "MeshStats",
    "Marker",
    "robot_body_meshes",
    "scene_commands",
    "meshcat_bundle",
]

#: meshes are never decimated below this many triangles
MIN_DECIMATED_FACES = 60


@dataclass(frozen=True)
class BodyMesh:
    """All visual triangles of one moving body, in the body's frame.

    Attributes:
        body: body index (0 = floating base).
        vertices: (V, 3) float32, body frame.
        faces: (F, 3) int vertex indices.
    """

    body: int
    vertices: NDArray[np.float32]
    faces: NDArray[np.int64]


@dataclass(frozen=True)
class MeshStats:
    """What the meshes cost: triangles before and after decimation, and their source."""

    source: str  # "visual" or "collision" (URDF without <visual>)
    geometries: int
    faces_in: int
    faces_out: int


@dataclass(frozen=True)
class Marker:
    """A point (sphere) or an arrow of the view, drawn in one colour.

    Attributes:
        name: scene path under ``/meshcat/markers``.
        kind: ``"point"`` or ``"arrow"``.
        color: 0xRRGGBB.
        size: sphere radius, or shaft radius of an arrow (m).
    """

    name: str
    kind: str
    color: int
    size: float


def _decimate(V: Array, F: NDArray[np.int64], keep: float) -> tuple[Array, NDArray[np.int64]]:
    """Quadric edge-collapse decimation (fast-simplification) to about ``keep`` of the faces."""
    if keep >= 1.0 or len(F) < MIN_DECIMATED_FACES:
        return V, F
    import fast_simplification

    keep = max(keep, MIN_DECIMATED_FACES / len(F))
    V2, F2 = fast_simplification.simplify(
        np.ascontiguousarray(V, dtype=np.float32),
        np.ascontiguousarray(F, dtype=np.int32),
        target_reduction=1.0 - keep,
    )
    if len(F2) == 0:  # degenerate input: keep the original
        return V, F
    return np.asarray(V2, dtype=float), np.asarray(F2, dtype=np.int64)


def _geometry_triangles(g: CollisionGeometry, what: str) -> tuple[Array, NDArray[np.int64]]:
    if g.kind == "mesh" and not Path(g.mesh_path).is_file():
        raise ContactResidualsError(f"{what} mesh of link {g.link!r} not found: {g.mesh_path}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        V, F = geometry_mesh(g)
    return np.asarray(V, dtype=float), np.asarray(F, dtype=np.int64)


def robot_body_meshes(
    robot: RobotModel, max_faces: int | None = 40000
) -> tuple[list[BodyMesh], MeshStats]:
    """The robot's visual meshes merged per moving body, decimated to ``max_faces`` in total.

    Every URDF ``<visual>`` (the ``<collision>`` elements when there is none) is read with
    its scale (mirroring scales keep outward normals), placed in its moving body's frame
    and, when the robot has more than ``max_faces`` triangles, every mesh is decimated by
    the same ratio (quadric edge collapse; none below 60 triangles).

    Args:
        robot: the model.
        max_faces: triangle budget of the whole robot, a target: every mesh keeps at least
            60 triangles (None: no decimation).

    Returns:
        The meshes (one per body that has geometry) and their statistics.

    Raises:
        ContactResidualsError: a mesh file that is missing or unreadable.
    """
    source = "visual"
    geoms: tuple[CollisionGeometry, ...] = visual_geometry(robot)
    if not geoms:
        source, geoms = "collision", robot.collision
    tri = [_geometry_triangles(g, source) for g in geoms]
    faces_in = int(sum(len(F) for _, F in tri))
    small = sum(len(F) for _, F in tri if len(F) <= MIN_DECIMATED_FACES)
    keep = 1.0
    if max_faces and faces_in > max_faces:
        keep = max(max_faces - small, 0) / max(faces_in - small, 1)
    per_body: dict[int, tuple[list[Array], list[NDArray[np.int64]]]] = {}
    for g, (V, F) in zip(geoms, tri, strict=True):
        V, F = _decimate(V, F, keep)
        V_body = V @ np.asarray(g.body_R_geom).T + np.asarray(g.body_p_geom)
        vs, fs = per_body.setdefault(int(g.body), ([], []))
        offset = sum(len(v) for v in vs)
        vs.append(V_body)
        fs.append(F + offset)
    meshes = [
        BodyMesh(b, np.concatenate(vs).astype(np.float32), np.concatenate(fs))
        for b, (vs, fs) in sorted(per_body.items())
    ]
    faces_out = int(sum(len(m.faces) for m in meshes))
    return meshes, MeshStats(source, len(geoms), faces_in, faces_out)


def meshcat_bundle() -> str:
    """The three.js viewer bundled with the installed ``meshcat`` package (JavaScript)."""
    try:
        import meshcat
    except ImportError:
        raise ContactResidualsError(
            "the 3-D view needs the Python package 'meshcat' (pip install meshcat)"
        ) from None
    path = Path(meshcat.viewer_assets_path()) / "dist" / "main.min.js"
    if not path.is_file():
        raise ContactResidualsError(f"the meshcat package has no viewer bundle at {path}")
    text = path.read_text(encoding="utf-8")
    if "</script" in text.lower():  # it is inlined into a <script> element
        raise ContactResidualsError(f"{path} cannot be inlined into a page (contains </script)")
    return text


class _RecordingWindow:
    """A stand-in for MeshCat's ``ViewerWindow`` that keeps the commands instead of sending
    them to a server (``Visualizer(window=...)``)."""

    def __init__(self) -> None:
        self.commands: list[dict[str, Any]] = []

    def send(self, command: Any) -> None:
        self.commands.append(command.lower())


def scene_commands(
    meshes: list[BodyMesh],
    markers: list[Marker],
    robot_rgb: tuple[float, float, float],
) -> bytes:
    """The scene as MeshCat commands, each msgpack-encoded after its length (uint32, LE).

    Paths: ``/meshcat/robot/b{i}`` (one node per moving body, posed by the page),
    ``/meshcat/markers/{name}`` (points; arrows are a node with the children ``shaft``, a
    unit-height cylinder along +y, and ``head``, a cone along +y).

    Args:
        meshes: the robot's body meshes.
        markers: the points and arrows.
        robot_rgb: the robot's colour where no residual acts, in [0, 1].
    """
    import meshcat
    import meshcat.geometry as mg
    import umsgpack

    window = _RecordingWindow()
    vis = meshcat.Visualizer(window=window)
    rgb = int(robot_rgb[0] * 255) << 16 | int(robot_rgb[1] * 255) << 8 | int(robot_rgb[2] * 255)
    for m in meshes:
        geom = mg.TriangularMeshGeometry(m.vertices, m.faces)
        vis[f"robot/b{m.body}"].set_object(geom, mg.MeshLambertMaterial(color=rgb))
    for mk in markers:
        node = vis[f"markers/{mk.name}"]
        # drawn over the robot (a contact point is often inside a link's mesh)
        material = mg.MeshLambertMaterial(
            color=mk.color, opacity=0.92, transparent=True, depthTest=False
        )
        if mk.kind == "point":
            node.set_object(mg.Sphere(mk.size), material)
        elif mk.kind == "arrow":
            node["shaft"].set_object(mg.Cylinder(1.0, mk.size), material)
            head = mg.Cylinder(1.0, radiusTop=0.0, radiusBottom=2.4 * mk.size)
            node["head"].set_object(head, material)
        else:
            raise ValueError(f"unknown marker kind {mk.kind!r}")
        node.set_property("visible", False)
    # no full-screen background quad (slow on software renderers): the page's CSS shows
    vis["/Background"].set_property("visible", False)
    vis["/Axes"].set_property("visible", False)
    blobs = [umsgpack.packb(c) for c in window.commands]
    return b"".join(struct.pack("<I", len(b)) + b for b in blobs)
