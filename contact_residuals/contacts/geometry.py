"""Collision geometry of a robot as triangles in its moving bodies' frames (paper §VI).

Every ``<collision>`` element of :attr:`RobotModel.collision` becomes a triangle set in the
frame of the moving body it hangs from (placements from the URDF, relative to the link frame,
converted to the body frame by :mod:`model`). Meshes are read with trimesh; COLLADA files
declare an ``up_axis`` that trimesh ignores: a ``Y_UP`` (or ``X_UP``) file is rotated into
the URDF's Z-up convention here (iCub's and Romeo's meshes are ``Y_UP``), as ROS tools do.
Primitives (box, cylinder, sphere, capsule) are triangulated finely (sagitta < 0.5 mm for
10 cm radii).

The packed arrays feed the line-casting kernel of :mod:`localization`: the geometry never
moves; a query transforms the line into each body's frame instead.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass
from functools import cached_property, lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from contact_residuals.dynamics.model import CollisionGeometry, RobotModel
from contact_residuals.errors import ContactResidualsError

__all__ = [
    "RobotGeometry",
    "robot_geometry",
    "geometry_mesh",
    "collada_up_axis",
    "UP_AXIS_TO_Z",
]

Array = NDArray[np.float64]

#: Rotation taking a COLLADA file's coordinates to Z-up coordinates, by ``up_axis``.
UP_AXIS_TO_Z: dict[str, Array] = {
    "Z_UP": np.eye(3),
    "Y_UP": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),  # +90° about x
    "X_UP": np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]),  # −90° about y
}

_UP_RE = re.compile(rb"<up_axis>\s*([XYZ]_UP)\s*</up_axis>")


def collada_up_axis(path: str | Path) -> str:
    """The ``<up_axis>`` of a COLLADA file (``"Y_UP"`` is the COLLADA default)."""
    with open(path, "rb") as fh:
        head = fh.read(65536)
    m = _UP_RE.search(head)
    return m.group(1).decode() if m else "Y_UP"


def _trimesh():  # type: ignore[no-untyped-def]
    import trimesh

    return trimesh


def _load_mesh_file(path: str) -> tuple[Array, NDArray[np.int64]]:
    trimesh = _trimesh()
    if not Path(path).is_file():
        raise ContactResidualsError(f"collision mesh not found: {path}")
    suffix = Path(path).suffix.lower()
    if suffix == ".dae":
        try:
            import collada  # noqa: F401
        except ImportError:
            raise ContactResidualsError(
                f"reading COLLADA mesh {Path(path).name} needs pycollada (pip install pycollada)"
            ) from None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            mesh = trimesh.load(path, force="mesh", process=True)
    except Exception as exc:  # noqa: BLE001 - trimesh raises many types
        raise ContactResidualsError(f"collision mesh {path} could not be read: {exc}") from None
    V = np.asarray(mesh.vertices, dtype=float)
    Fc = np.asarray(mesh.faces, dtype=np.int64)
    if Fc.size == 0:
        raise ContactResidualsError(f"collision mesh {path} has no triangles")
    if suffix == ".dae":
        V = V @ UP_AXIS_TO_Z[collada_up_axis(path)].T
    # outward normals: a mesh with consistent winding and negative volume is inside out
    try:
        if mesh.is_winding_consistent and float(mesh.volume) < 0:
            Fc = Fc[:, ::-1].copy()
    except Exception:  # noqa: BLE001
        pass
    return V, Fc


@lru_cache(maxsize=256)
def _cached_mesh_file(path: str) -> tuple[Array, NDArray[np.int64]]:
    return _load_mesh_file(path)


def _primitive(kind: str, size: Array) -> tuple[Array, NDArray[np.int64]]:
    trimesh = _trimesh()
    if kind == "box":
        m = trimesh.creation.box(extents=size)
    elif kind == "cylinder":
        m = trimesh.creation.cylinder(radius=size[0], height=size[1], sections=48)
    elif kind == "sphere":
        m = trimesh.creation.icosphere(subdivisions=3, radius=size[0])
    elif kind == "capsule":
        m = trimesh.creation.capsule(height=size[1], radius=size[0], count=[48, 24])
    else:
        raise ContactResidualsError(f"unsupported collision geometry kind {kind!r}")
    return np.asarray(m.vertices, dtype=float), np.asarray(m.faces, dtype=np.int64)


def geometry_mesh(geom: CollisionGeometry) -> tuple[Array, NDArray[np.int64]]:
    """Vertices (in the geometry's own frame, scale and up_axis applied) and faces."""
    if geom.kind == "mesh":
        if geom.mesh_error:
            raise ContactResidualsError(geom.mesh_error)
        V, Fc = _cached_mesh_file(geom.mesh_path)
        if np.prod(geom.mesh_scale) < 0:
            # a mirroring scale (Talos's right limbs reuse the left meshes with y → −y)
            # reverses the winding: flip it back so that normals stay outward
            Fc = Fc[:, ::-1]
        return V * geom.mesh_scale, Fc
    return _primitive(geom.kind, np.asarray(geom.size, dtype=float))


@dataclass(frozen=True, eq=False)
class RobotGeometry:
    """All collision triangles of a robot, in the frames of their moving bodies.

    Attributes:
        links: URDF link of each geometry (G,).
        geom_body: moving body of each geometry (G,).
        geom_kind: kind of each geometry (G,).
        tri_start: triangles of geometry g are ``tri_start[g]:tri_start[g+1]`` (G+1,).
        v0, e1, e2: first vertex and the two edge vectors of each triangle, body frame (T,3).
        normal: unit outward normal of each triangle, body frame (T, 3).
        area: triangle areas (T,).
        aabb_min, aabb_max: bounding box of each geometry in its body frame (G, 3).
        body_has_geometry: (n+1,) mask of the bodies with collision geometry.
        cluster_start: the triangles of each geometry are ordered in spatial clusters of at
            most :data:`CLUSTER_SIZE`; cluster c is ``cluster_start[c]:cluster_start[c+1]``
            (C+1,); geometry g owns clusters ``geom_cluster[g]:geom_cluster[g+1]`` (G+1,).
        cluster_min, cluster_max: bounding box of each cluster, body frame (C, 3); a line
            test visits only the triangles of the clusters whose box it crosses.
    """

    links: tuple[str, ...]
    geom_body: NDArray[np.int64]
    geom_kind: tuple[str, ...]
    tri_start: NDArray[np.int64]
    v0: Array
    e1: Array
    e2: Array
    normal: Array
    area: Array
    aabb_min: Array
    aabb_max: Array
    body_has_geometry: NDArray[np.bool_]
    cluster_start: NDArray[np.int64]
    geom_cluster: NDArray[np.int64]
    cluster_min: Array
    cluster_max: Array

    @property
    def n_geometries(self) -> int:
        return len(self.links)

    @property
    def n_triangles(self) -> int:
        return int(self.v0.shape[0])

    @cached_property
    def packed(self) -> tuple[NDArray[Any], ...]:
        """The arrays the line-casting kernel reads, as one argument: ``(geom_body,
        aabb_min, aabb_max, geom_cluster, cluster_start, cluster_min, cluster_max, v0, e1,
        e2, normal)``."""
        return (
            self.geom_body,
            self.aabb_min,
            self.aabb_max,
            self.geom_cluster,
            self.cluster_start,
            self.cluster_min,
            self.cluster_max,
            self.v0,
            self.e1,
            self.e2,
            self.normal,
        )

    def vertices_body(self, g: int) -> Array:
        """(3·t, 3) triangle corners of geometry g in its body frame."""
        s, e = self.tri_start[g], self.tri_start[g + 1]
        a = self.v0[s:e]
        return np.concatenate([a, a + self.e1[s:e], a + self.e2[s:e]])

    def link_geometries(self, link: str) -> list[int]:
        return [g for g, lk in enumerate(self.links) if lk == link]


#: Triangles per spatial cluster of a geometry (a one-level hierarchy under each geometry's
#: bounding box, so that a line test visits only the triangles near the line).
CLUSTER_SIZE = 16


def _clusters(tri: Array, size: int = CLUSTER_SIZE) -> tuple[NDArray[np.int64], list[int]]:
    """Triangle order and cluster boundaries: recursive median splits of the centroids
    along their widest extent until at most ``size`` triangles remain."""
    centroid = tri.mean(axis=1)
    order: list[int] = []
    bounds = [0]
    stack = [np.arange(tri.shape[0])]
    while stack:
        idx = stack.pop()
        if idx.size <= size:
            order.extend(idx.tolist())
            bounds.append(len(order))
            continue
        c = centroid[idx]
        axis = int(np.argmax(c.max(axis=0) - c.min(axis=0)))
        srt = idx[np.argsort(c[:, axis], kind="stable")]
        half = srt.size // 2
        stack.append(srt[half:])
        stack.append(srt[:half])
    return np.array(order, dtype=np.int64), bounds


def _build(robot: RobotModel) -> RobotGeometry:
    links, bodies, kinds = [], [], []
    starts = [0]
    v0s, e1s, e2s = [], [], []
    amin, amax = [], []
    cmin: list[Array] = []
    cmax: list[Array] = []
    cstart = [0]
    gclus = [0]
    for geom in robot.collision:
        V, Fc = geometry_mesh(geom)
        Vb = V @ geom.body_R_geom.T + geom.body_p_geom
        tri = Vb[Fc]  # (t, 3, 3)
        e1 = tri[:, 1] - tri[:, 0]
        e2 = tri[:, 2] - tri[:, 0]
        keep = np.linalg.norm(np.cross(e1, e2), axis=1) > 1e-14
        if not keep.any():
            continue
        tri = tri[keep]
        order, bounds = _clusters(tri)
        tri = tri[order]
        e1 = tri[:, 1] - tri[:, 0]
        e2 = tri[:, 2] - tri[:, 0]
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            corners = tri[a:b].reshape(-1, 3)
            cmin.append(corners.min(axis=0))
            cmax.append(corners.max(axis=0))
            cstart.append(starts[-1] + b)
        gclus.append(len(cmin))
        links.append(geom.link)
        bodies.append(geom.body)
        kinds.append(geom.kind)
        v0s.append(tri[:, 0])
        e1s.append(e1)
        e2s.append(e2)
        starts.append(starts[-1] + tri.shape[0])
        amin.append(Vb.min(axis=0))
        amax.append(Vb.max(axis=0))
    if not links:
        raise ContactResidualsError(f"robot {robot.name!r} has no collision geometry")
    v0 = np.ascontiguousarray(np.concatenate(v0s))
    e1 = np.ascontiguousarray(np.concatenate(e1s))
    e2 = np.ascontiguousarray(np.concatenate(e2s))
    cr = np.cross(e1, e2)
    area2 = np.linalg.norm(cr, axis=1)
    has = np.zeros(robot.n + 1, dtype=bool)
    has[np.array(bodies)] = True
    pad = 1e-6
    return RobotGeometry(
        links=tuple(links),
        geom_body=np.array(bodies, dtype=np.int64),
        geom_kind=tuple(kinds),
        tri_start=np.array(starts, dtype=np.int64),
        v0=v0,
        e1=e1,
        e2=e2,
        normal=np.ascontiguousarray(cr / area2[:, None]),
        area=0.5 * area2,
        aabb_min=np.array(amin) - pad,
        aabb_max=np.array(amax) + pad,
        body_has_geometry=has,
        cluster_start=np.array(cstart, dtype=np.int64),
        geom_cluster=np.array(gclus, dtype=np.int64),
        cluster_min=np.array(cmin) - pad,
        cluster_max=np.array(cmax) + pad,
    )


_CACHE: dict[int, tuple[RobotModel, RobotGeometry]] = {}


def robot_geometry(robot: RobotModel) -> RobotGeometry:
    """The robot's collision triangles in body frames (built once per robot, then cached)."""
    hit = _CACHE.get(id(robot))
    if hit is not None and hit[0] is robot:
        return hit[1]
    geo = _build(robot)
    _CACHE[id(robot)] = (robot, geo)
    return geo
