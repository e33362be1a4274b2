"""Mesh scenes: two boxes on a floor as .ply and .glb (y-up, HM3D layout), labels, render,
free space and paths."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest

from commcp_runtime.errors import CommCPError
from commcp_runtime.geometry import Pose2D
from sim_host.mesh import HM3D_HEADER, hm3d_paths, load_mesh_scene, read_annotations
from sim_host.mesh_space import floor_height, free_space
from sim_host.navigation import NavGrid
from sim_host.render import SURFACE_FLOOR, SURFACE_OBJECT, Camera, TriangleRenderer, visible_objects

from .hm3d_scene import write_glb

# Semantic colours (hex) per instance: floor, a red chair-ish box, a blue box.
FLOOR, RED, BLUE = (40, 200, 90), (190, 40, 40), (45, 80, 180)
ANNOTATIONS = (
    f"{HM3D_HEADER}\n"
    '1,28C85A,"floor",0\n'
    '7,BE2828,"couch",0\n'
    '9,2D50B4,"Refrigerator",1\n'
    '12,FFFFFF,"lamp",1\n'
)  # no faces: left out of the scene


def _box(
    lo: tuple[float, float, float], hi: tuple[float, float, float], rgb: tuple[int, int, int]
) -> o3d.geometry.TriangleMesh:
    box = o3d.geometry.TriangleMesh.create_box(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2])
    box.translate(lo)
    box.paint_uniform_color(np.array(rgb) / 255.0)
    return box


def _world_z_up() -> o3d.geometry.TriangleMesh:
    """Floor 6 x 4 m at z = 0, a sofa box at x 1..2 and a fridge box at x 4..5."""
    return (
        _box((0, 0, -0.05), (6, 4, 0), FLOOR)
        + _box((1, 1, 0), (2, 2, 0.8), RED)
        + _box((4, 2, 0.02), (5, 3, 1.8), BLUE)
    )  # a fridge on feet, taller than clearance


def _to_y_up(mesh: o3d.geometry.TriangleMesh) -> o3d.geometry.TriangleMesh:
    v = np.asarray(mesh.vertices)
    out = o3d.geometry.TriangleMesh(mesh)
    out.vertices = o3d.utility.Vector3dVector(np.stack([v[:, 0], v[:, 2], -v[:, 1]], axis=1))
    return out


@pytest.fixture(params=["ply", "glb"])
def mesh_file(request: pytest.FixtureRequest, tmp_path: Path) -> Path:
    path = tmp_path / f"00001-test.semantic.{request.param}"
    y_up = _to_y_up(_world_z_up())
    if request.param == "ply":
        assert o3d.io.write_triangle_mesh(path, y_up)
    else:
        write_glb(path, y_up)
    (tmp_path / "00001-test.semantic.txt").write_text(ANNOTATIONS)
    return path


def test_objects_come_through(mesh_file: Path) -> None:
    mesh = load_mesh_scene(mesh_file)
    objects = {o.instance_id: o for o in mesh.scene.objects}
    assert sorted(objects) == [7, 9]  # the floor is structure, not an object
    assert mesh.structural == (1,) and mesh.colour_source.startswith("semantic colours")
    assert (objects[7].category, objects[9].category) == ("sofa", "fridge")
    assert (objects[7].colour, objects[9].colour) == ("red", "blue")
    assert objects[9].room == "region 1" and objects[7].room == "region 0"
    np.testing.assert_allclose(objects[9].position, (4.5, 2.5, 0.91), atol=1e-5)
    np.testing.assert_allclose(objects[9].size, (1.0, 1.0, 1.78), atol=1e-5)
    assert abs(floor_height(mesh.mesh)) < 1e-6
    assert {r.name for r in mesh.scene.rooms} == {"region 0", "region 1"}
    assert mesh.scene.room_at(0.5, 3.5) is not None  # region 0 spans the floor, structure included


def test_render_sees_the_instances(mesh_file: Path) -> None:
    mesh = load_mesh_scene(mesh_file)
    renderer = TriangleRenderer(mesh.mesh)
    frame = renderer.render(Pose2D(0.3, 2.0, 0.0), Camera(160, 120, 90.0, tilt_deg=-20.0))
    assert {7, 9} <= set(visible_objects(frame.instance_ids, 5))
    sofa = frame.instance_ids == 7
    assert (frame.surface[sofa] == SURFACE_OBJECT).all()
    assert not (frame.instance_ids == 1).any()  # structure renders with no instance id
    assert (frame.surface[(frame.instance_ids == 0) & (frame.depth > 0)] == SURFACE_FLOOR).all()
    red = frame.rgb[sofa].astype(int)
    assert (red[:, 0] > red[:, 2]).all()  # shaded, but still red
    d = frame.depth[sofa]
    assert d.min() > 0.5 and d.max() < 3.0


def test_free_space_and_paths(mesh_file: Path) -> None:
    mesh = load_mesh_scene(mesh_file)
    nav = NavGrid.from_mesh(free_space(mesh.mesh, mesh.scene.bounds))
    assert nav.is_free(0.5, 0.5) and nav.is_free(3.0, 2.0)
    assert not nav.is_free(1.5, 1.5) and not nav.is_free(4.5, 2.5)  # the boxes
    assert not nav.is_free(1.5, 0.85)  # inflated by the robot radius
    found = nav.shortest_path((0.5, 1.5), (5.5, 2.5))
    assert found is not None
    path, _ = found
    length = sum(math.dist(a, b) for a, b in itertools.pairwise(path))
    assert 5.0 < length < 8.0


def test_z_up_input(tmp_path: Path) -> None:
    path = tmp_path / "scene.ply"
    o3d.io.write_triangle_mesh(path, _world_z_up())
    (tmp_path / "scene.txt").write_text(ANNOTATIONS)
    mesh = load_mesh_scene(path, up="z")
    assert mesh.scene.object(9).position[2] == pytest.approx(0.91)
    with pytest.raises(CommCPError, match="up axis"):
        load_mesh_scene(path, up="x")


@pytest.mark.parametrize(
    "text, reason",
    [
        ("", "first line"),
        (f'{HM3D_HEADER}\n1,12345,"floor",0\n', "colour"),
        (f'{HM3D_HEADER}\nx,123456,"floor",0\n', "bad id"),
        (f'{HM3D_HEADER}\n1,123456,"floor"\n', "expected"),
        (f'{HM3D_HEADER}\n1,123456,"a",0\n1,654321,"b",0\n', "unique"),
    ],
)
def test_bad_annotations(tmp_path: Path, text: str, reason: str) -> None:
    bad = tmp_path / "bad.semantic.txt"
    bad.write_text(text)
    with pytest.raises(CommCPError, match=reason):
        read_annotations(bad)


def test_bad_meshes_and_hm3d_dir(tmp_path: Path) -> None:
    (tmp_path / "a.semantic.txt").write_text(ANNOTATIONS)
    with pytest.raises(CommCPError, match="no such mesh"):
        load_mesh_scene(tmp_path / "a.semantic.glb")
    with pytest.raises(CommCPError, match="unsupported"):
        load_mesh_scene(tmp_path / "a.semantic.stl", tmp_path / "a.semantic.txt")
    with pytest.raises(CommCPError, match="expected one"):
        hm3d_paths(tmp_path)
    write_glb(tmp_path / "a.semantic.glb", _to_y_up(_world_z_up()))
    assert hm3d_paths(tmp_path)[1].name == "a.semantic.txt"
