"""Collision geometry (§VI): placement on the link frames, COLLADA up_axis, outward normals."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from conftest import robot_named

from contact_residuals.contacts.geometry import UP_AXIS_TO_Z, collada_up_axis, robot_geometry


@pytest.mark.parametrize("name", ["talos", "icub", "g1", "romeo"])
def test_geometry_near_link_frames(name: str) -> None:
    if name in ("icub", "romeo"):  # COLLADA meshes
        pytest.importorskip("collada", reason="pycollada is needed for COLLADA meshes")
    robot = robot_named(name)
    geo = robot_geometry(robot)
    assert geo.n_geometries == len(robot.collision) and geo.n_triangles > 100
    for g in range(geo.n_geometries):
        fr = robot.frames[geo.links[g]]
        V = geo.vertices_body(g)
        centre = V.mean(axis=0)
        # every link's collision geometry lies near its own link frame (G1's head mesh is
        # drawn in a frame at the waist: 0.42 m)
        assert np.linalg.norm(centre - fr.body_p_frame) < 0.5, geo.links[g]
    assert np.all(geo.normal.shape == geo.v0.shape)


def test_icub_up_axis_feet_flat() -> None:
    """iCub's COLLADA meshes are Y_UP: rotated into Z-up, each foot lies flat on its sole
    frame (bottom at z ≈ 0, many vertices there) and is long along the sole's x."""
    pytest.importorskip("collada", reason="pycollada is needed for COLLADA meshes")
    robot = robot_named("icub")
    geo = robot_geometry(robot)
    assert collada_up_axis(robot.collision[0].mesh_path) == "Y_UP"
    np.testing.assert_allclose(UP_AXIS_TO_Z["Y_UP"] @ [0, 1.0, 0], [0, 0, 1.0])
    for foot, sole in (("l_foot", "l_sole"), ("r_foot", "r_sole")):
        (g,) = geo.link_geometries(foot)
        fs = robot.frames[sole]
        V = (geo.vertices_body(g) - fs.body_p_frame) @ fs.body_R_frame
        ext = V.max(axis=0) - V.min(axis=0)
        assert abs(V[:, 2].min()) < 0.005
        assert ext[0] > 0.13 and ext[1] < 0.08, ext
        # the sole is a flat face: its triangles with downward normals sit at z_min
        assert np.mean(V[:, 2] < V[:, 2].min() + 0.002) > 0.05


@pytest.mark.parametrize("name", ["talos", "icub", "g1", "romeo"])
def test_normals_point_outward(name: str) -> None:
    """Every closed collision surface encloses a positive volume with its normals (outward).

    Talos's right limbs reuse the left meshes with ``scale="1 -1 1"``: a mirror, which
    reverses the triangle winding; without the flip their normals pointed inward.
    """
    if name in ("icub", "romeo"):
        pytest.importorskip("collada", reason="pycollada is needed for COLLADA meshes")
    robot = robot_named(name)
    geo = robot_geometry(robot)
    closed = 0
    for g in range(geo.n_geometries):
        k = np.arange(geo.tri_start[g], geo.tri_start[g + 1])
        V = np.concatenate([geo.v0[k], geo.v0[k] + geo.e1[k], geo.v0[k] + geo.e2[k]])
        F = np.arange(V.shape[0]).reshape(3, -1).T
        mesh = trimesh.Trimesh(V, F, process=True)
        if not mesh.is_watertight:
            continue
        closed += 1
        # signed volume Σ v0 · (e1 × e2) / 6 from the stored normals' orientation
        vol = float(np.sum(geo.v0[k] * np.cross(geo.e1[k], geo.e2[k])) / 6.0)
        assert vol > 0, (geo.links[g], vol)
        np.testing.assert_allclose(
            np.einsum("ij,ij->i", np.cross(geo.e1[k], geo.e2[k]), geo.normal[k]),
            2 * geo.area[k],
            rtol=1e-9,
        )
    assert closed >= 2  # Romeo: most of its meshes are open shells
