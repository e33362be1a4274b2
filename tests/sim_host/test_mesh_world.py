"""A mesh scene made outside the project (open3d, HM3D layout, a 45° wall) run as the sim
host's world: depth against a direct raycast of the file, navigation around the rotated
wall, structure never listed or asked about, area from the floor, colours from the
appearance mesh, the mesh in the Rerun recording, and a scored episode end to end."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import cast

import numpy as np
import open3d as o3d
import pytest

from commcp_runtime import household as hh
from commcp_runtime.config import RunConfig, load_config
from commcp_runtime.geometry import Pose2D
from commcp_runtime.viz import paths
from sim_host.hm3d import is_structural
from sim_host.loading import World, load_world
from sim_host.mesh import load_mesh_scene
from sim_host.navigation import NavGrid
from sim_host.sensors import Sensors, camera_of

from . import hm3d_scene as hs
from .hm3d_scene import ROT_WALL, ROT_WALL_HALF_T, SCENE_ID

ROOT = Path(__file__).resolve().parents[2]
STRUCTURE = {p.instance for p in hs.parts() if is_structural(p.category)}


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return hs.write_scene_dir(tmp_path_factory.mktemp("hm3d"))


def mesh_config(scene_dir: Path, *extra: str) -> RunConfig:
    return load_config(None, ["scene.source=mesh", f"scene.path={scene_dir}", "robots.count=2", *extra])


@pytest.fixture(scope="module")
def world(scene_dir: Path) -> World:
    return load_world(mesh_config(scene_dir))


def _wall_distance(x: float, y: float) -> float:
    """Distance from the rotated wall's centre line (a segment)."""
    (ax, ay), (bx, by) = ROT_WALL
    t = np.clip(((x - ax) * (bx - ax) + (y - ay) * (by - ay)) / ((bx - ax) ** 2 + (by - ay) ** 2), 0.0, 1.0)
    return math.hypot(x - (ax + t * (bx - ax)), y - (ay + t * (by - ay)))


def _file_depth(scene_dir: Path, k: np.ndarray, c2w: np.ndarray, width: int, height: int) -> np.ndarray:
    """z-depth by open3d's own pinhole rays against the semantic file, turned z up here."""
    mesh = o3d.io.read_triangle_mesh(scene_dir / f"{SCENE_ID}.semantic.glb")
    v = np.asarray(mesh.vertices)
    z_up = np.stack([v[:, 0], -v[:, 2], v[:, 1]], axis=1).astype(np.float32)
    caster = o3d.t.geometry.RaycastingScene()
    caster.add_triangles(
        o3d.core.Tensor.from_numpy(z_up), o3d.core.Tensor.from_numpy(np.asarray(mesh.triangles, dtype=np.uint32))
    )
    # open3d's pinhole rays pass through pixel centres u + 0.5; the sim's through u (its
    # principal point is (w - 1) / 2): shifting the principal point by half a pixel makes
    # both cast the same rays.
    shifted = k.copy()
    shifted[:2, 2] += 0.5
    # open3d's stubs make Tensor's dtype and device required; they default at runtime
    rays = caster.create_rays_pinhole(
        o3d.core.Tensor(shifted),  # type: ignore[call-overload]
        o3d.core.Tensor(np.linalg.inv(c2w)),  # type: ignore[call-overload]
        width_px=width,
        height_px=height,
    )
    depth: np.ndarray = caster.cast_rays(rays)["t_hit"].numpy()
    return depth


def _jump(depth: np.ndarray, row: int, col: int) -> bool:
    near = depth[max(row - 1, 0) : row + 2, max(col - 1, 0) : col + 2]
    near = near[np.isfinite(near)]
    return bool(near.max() - near.min() > 0.05)


def test_depth_matches_a_direct_raycast_of_the_file(scene_dir: Path, world: World) -> None:
    cfg = mesh_config(scene_dir)
    sensors = Sensors.of_world(world.model, camera_of(cfg.camera))
    cam = sensors.camera
    compared = 0
    for pose in (Pose2D(3.0, 4.2, -0.6), Pose2D(1.0, 3.0, 0.0), Pose2D(6.5, 3.0, -2.0), Pose2D(4.0, 1.0, 1.2)):
        frame = sensors.sense(pose).frame
        direct = _file_depth(scene_dir, frame.k, frame.c2w, cam.width, cam.height)
        hit = frame.depth > 0
        both = hit & np.isfinite(direct)
        assert both.sum() > 0.9 * hit.size  # a closed house: nearly every pixel hits
        off = both & (np.abs(frame.depth - direct) >= 0.01)
        # The only pixels apart are rays grazing a silhouette, which the two casters' own
        # ray arithmetic sends to either side: the direct depth jumps there.
        assert off.sum() <= 0.002 * both.sum()
        assert all(_jump(direct, r, c) for r, c in np.argwhere(off))
        far = np.isfinite(direct) & (direct > cam.max_depth_m)
        assert not (hit & far).any() and not (~hit & np.isfinite(direct) & ~far).any()
        compared += int(both.sum())
    assert compared > 200_000


def test_navigation_goes_around_the_rotated_wall(world: World) -> None:
    a, b = (3.3, 4.3), (5.0, 2.0)  # either side of the 45° wall, both inside its bounding box
    (x0, y0), (x1, y1) = ROT_WALL
    for x, y in (a, b):
        assert min(x0, x1) <= x <= max(x0, x1) and min(y0, y1) <= y <= max(y0, y1)  # a box grid blocks them
        assert world.nav.is_free(x, y)
    moved = world.nav.move(Pose2D(*a, 0.0), b, 0.0, 100.0)
    assert moved.reached and not moved.blocked
    radius = cast(NavGrid, world.nav).robot_radius  # a mesh world navigates a NavGrid (NavGrid.from_mesh)
    assert moved.path_length > math.dist(a, b) + 1.0  # around an end of the wall, not through it
    for (ax, ay), (bx, by) in zip(moved.path, moved.path[1:], strict=False):
        for t in np.linspace(0.0, 1.0, 50):
            p = (ax + t * (bx - ax), ay + t * (by - ay))
            assert _wall_distance(*p) > ROT_WALL_HALF_T + radius - 0.1, p


def test_structure_is_never_listed_or_asked(scene_dir: Path, world: World) -> None:
    categories = {o.category for o in world.scene.objects}
    assert categories and not any(hh.is_structural(c) or is_structural(c) for c in categories)
    assert not STRUCTURE & {o.instance_id for o in world.scene.objects}
    for spec, _ in world.questions:
        assert not set(spec.evidence_ids) & STRUCTURE
        assert not any(is_structural(c) for c in spec.target_categories)
        words = spec.text.lower().replace("?", "").split()
        assert not {"wall", "walls", "floor", "floors", "frame", "frames"} & set(words), spec.text
    cfg = mesh_config(scene_dir)
    sensors = Sensors.of_world(world.model, camera_of(cfg.camera))
    rng = np.random.default_rng(0)
    seen: set[int] = set()
    for pose in world.nav.sample_free_poses(rng, 30, 0.3):
        sensing = sensors.sense(pose)
        assert not {v.instance_id for v in sensing.visible} & STRUCTURE
        assert not any(is_structural(v.category) for v in sensing.visible)
        assert not np.isin(sensing.frame.instance_ids, sorted(STRUCTURE)).any()  # rendered with id 0
        seen |= {v.instance_id for v in sensing.visible}
    assert len(seen) >= 8


def test_area_is_the_navigable_floor(world: World) -> None:
    expected = hs.footprint_area()
    # One 0.1 m cell of tolerance along every obstacle edge (a cell an edge passes is blocked).
    assert abs(world.area_m2 - expected) <= hs.obstacle_perimeter() * 0.1
    assert abs(world.area_m2 - expected) < 0.15 * expected
    assert world.area_m2 < sum(r.area_m2 for r in world.scene.rooms)  # the region boxes overlap


def test_colours_come_from_the_appearance_mesh(scene_dir: Path, world: World) -> None:
    sofa = next(o for o in world.scene.objects if o.category == "sofa")
    assert sofa.colour == "green"  # the appearance's colour, not the semantic one
    assert any("appearance mesh" in n for n in world.model.notes)
    frame = Sensors.of_world(world.model, camera_of(mesh_config(scene_dir).camera)).sense(Pose2D(3.5, 0.9, 3.0))
    pixels = frame.frame.rgb[frame.frame.instance_ids == sofa.instance_id].astype(int)
    assert len(pixels) > 100 and (pixels[:, 1] > pixels[:, 0]).all() and (pixels[:, 1] > pixels[:, 2]).all()


def test_without_an_appearance_mesh_the_semantic_colours_are_used(tmp_path: Path) -> None:
    scene_dir = hs.write_scene_dir(tmp_path, appearance=False)
    loaded = load_mesh_scene(scene_dir / f"{SCENE_ID}.semantic.glb")
    assert loaded.colour_source.startswith("semantic colours (no appearance mesh")
    sofa = next(o for o in loaded.scene.objects if o.category == "sofa")
    assert sofa.rgb == hs.semantic_colour(10)


def test_rerun_recording_holds_the_mesh(
    scene_dir: Path, world: World, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from rerun.chunk import RrdReader

    from commcp_runtime.viz.sink import part_path
    from sim_host.viz import SimViz

    monkeypatch.delenv("RERUN", raising=False)
    rrd = tmp_path / "sim.rrd"
    cfg = mesh_config(scene_dir, "rerun.mode=save", f"rerun.target={rrd}")
    viz = SimViz(cfg, world.model, list(world.starts), [q for q, _ in world.questions])
    viz.close()
    part = part_path(rrd, "sim")
    chunks = [c for c in RrdReader(part).stream().to_chunks() if c.entity_path.lstrip("/") == paths.MESH]
    assert chunks and all(c.is_static for c in chunks)
    assert sum(c.num_rows for c in chunks) == 1


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_commcp_up_on_the_scene_directory(scene_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "result.json"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "commcp_apps",
            "up",
            "--robots",
            "2",
            "--method",
            "commcp",
            "--scene.source=mesh",
            f"--scene.path={scene_dir}",
            "--time.t_max=150",
            f"--output.results={out}",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=280,
        env={**os.environ, "RERUN": "off"},
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    result = json.loads(out.read_text())
    assert result["scene_id"] == SCENE_ID and len(result["questions"]) == 6
    assert all(q["correct_letter"] in "ABCD" for q in result["questions"])
    assert 0.0 <= result["success_rate"] <= 1.0 and sum(r["steps"] for r in result["robots"]) > 2
    assert "colours from appearance mesh" in proc.stdout + proc.stderr


SMALL_DROP = frozenset(range(17, 24))  # 7 objects in two regions: 7 distinct questions


@pytest.fixture(scope="module")
def small_scene_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return hs.write_scene_dir(tmp_path_factory.mktemp("hm3d-small"), drop=SMALL_DROP)


def test_a_seven_question_scene_asks_exactly_what_the_team_needs(small_scene_dir: Path) -> None:
    """No questions file: robots x per robot questions, not the benchmark's 12 (issue 32)."""
    for per, robots in ((1, 2), (3, 2), (7, 1)):
        cfg = mesh_config(small_scene_dir, f"robots.questions_per_robot={per}", f"robots.count={robots}")
        questions = load_world(cfg).questions
        assert len(questions) == per * robots
        assert [q.owner for q, _ in questions] == [f"r{i % robots}" for i in range(per * robots)]
    first = load_world(mesh_config(small_scene_dir, "robots.questions_per_robot=1")).questions
    assert [q.text for q, _ in first] == [q.text for q, _ in questions[:2]]  # a prefix of the longer list


def test_too_many_questions_for_the_scene_names_what_fits(small_scene_dir: Path) -> None:
    from commcp_runtime.errors import CommCPError

    with pytest.raises(CommCPError) as exc:
        load_world(mesh_config(small_scene_dir, "robots.questions_per_robot=4"))
    text = str(exc.value)
    assert "only 7 distinct questions can be asked, 8 wanted" in text and "2 robots x 4 questions need 8" in text
    assert "--robots.questions_per_robot=3 (2 robots)" in text and "--robots.count=1 (x 4 questions)" in text
    assert f"{small_scene_dir}.questions.json" in text  # a mesh scene's questions file


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_commcp_up_runs_the_seven_question_scene_with_two_robots_one_question_each(
    small_scene_dir: Path, tmp_path: Path
) -> None:
    out = tmp_path / "result.json"
    argv = ["up", "--robots", "2", "--scene.source=mesh", f"--scene.path={small_scene_dir}"]
    argv += ["--robots.questions_per_robot=1", "--time.t_max=150", f"--output.results={out}"]
    proc = subprocess.run(
        [sys.executable, "-m", "commcp_apps", *argv],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=280,
        env={**os.environ, "RERUN": "off"},
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    result = json.loads(out.read_text())
    assert result["scene_id"] == SCENE_ID and len(result["questions"]) == 2
    assert sorted(q["owner"] for q in result["questions"]) == ["r0", "r1"]
