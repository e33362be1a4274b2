"""Procedural scenes: determinism, file round trip, size buckets, sane placement."""

from __future__ import annotations

from functools import cache
from pathlib import Path

import pytest

from commcp_runtime import household as hh
from sim_host.navigation import NavGrid
from sim_host.world import Scene, dumps_scene, generate_scene, load_scene, loads_scene, save_scene
from sim_host.world.furniture import small_objects_for_host
from sim_host.world.occupancy import obstacle_objects


@cache
def scene(seed: int, size_class: str) -> Scene:
    return generate_scene(seed, size_class)


CASES = [(seed, size) for seed in (0, 1, 2) for size in ("small", "medium", "large")]


def test_same_seed_gives_byte_identical_json(tmp_path: Path) -> None:
    first = save_scene(generate_scene(7, "medium"), tmp_path / "a.json")
    second = save_scene(generate_scene(7, "medium"), tmp_path / "b.json")
    assert first.read_bytes() == second.read_bytes()
    assert dumps_scene(generate_scene(8, "medium")) != first.read_text()


def test_json_round_trip(tmp_path: Path) -> None:
    original = scene(1, "small")
    path = save_scene(original, tmp_path / "scene.json")
    loaded = load_scene(path)
    assert loaded == original
    assert dumps_scene(loaded) == path.read_text()


def test_json_rejects_other_formats() -> None:
    with pytest.raises(ValueError):
        loads_scene('{"format": "something-else"}')


@pytest.mark.parametrize(("seed", "size_class"), CASES)
def test_area_buckets(seed: int, size_class: str) -> None:
    s = scene(seed, size_class)
    assert s.size_class == size_class
    assert 80.0 <= s.area_m2 <= 350.0
    x0, y0, x1, y1 = s.bounds
    assert abs((x1 - x0) * (y1 - y0) - s.area_m2) < 1e-6


def test_drawn_size_classes_cover_all_buckets() -> None:
    drawn = {generate_scene(seed).size_class for seed in range(12)}
    assert drawn == {"small", "medium", "large"}


@pytest.mark.parametrize(("seed", "size_class"), CASES)
def test_rooms_connected(seed: int, size_class: str) -> None:
    s = scene(seed, size_class)
    nav = NavGrid.from_scene(s)
    xs, ys = nav.spec.centres()
    rows, cols = nav.free.nonzero()
    reach = nav.reachable_from(xs[cols[0]], ys[rows[0]])
    assert (reach == nav.free).all(), "some free cells are cut off"
    for room in s.rooms:
        in_room = [room.contains(xs[c], ys[r]) for r, c in zip(rows, cols, strict=True)]
        assert any(in_room), f"{room.name} has no free cell"


@pytest.mark.parametrize(("seed", "size_class"), CASES)
def test_objects_are_consistent(seed: int, size_class: str) -> None:
    s = scene(seed, size_class)
    ids = [o.instance_id for o in s.objects]
    assert ids == list(range(1, len(ids) + 1))
    names = {r.name for r in s.rooms}
    assert len(names) == len(s.rooms)
    by_id = {o.instance_id: o for o in s.objects}
    for obj in s.objects:
        assert obj.room in names
        room = next(r for r in s.rooms if r.name == obj.room)
        assert all(room.contains(x, y) for x, y in obj.footprint()), obj
        assert obj.category in hh.all_categories()
        assert obj.state in ("", *hh.states_of(obj.category))
        assert obj.rgb == hh.COLOURS[obj.colour]
        if obj.host:
            host = by_id[obj.host]
            assert obj.category in {sp.category for sp in small_objects_for_host(host.category)}
            if not obj.on_floor:
                assert abs(obj.position[2] - obj.size[2] / 2 - host.size[2]) < 1e-6


@pytest.mark.parametrize(("seed", "size_class"), CASES)
def test_floor_obstacles_do_not_overlap(seed: int, size_class: str) -> None:
    obstacles = obstacle_objects(scene(seed, size_class).objects)
    boxes = [_aabb(o.footprint()) for o in obstacles]
    for i, a in enumerate(boxes):
        for b in boxes[i + 1 :]:
            assert not (a[0] < b[2] - 1e-6 and b[0] < a[2] - 1e-6 and a[1] < b[3] - 1e-6 and b[1] < a[3] - 1e-6)


def _aabb(corners: tuple[tuple[float, float], ...]) -> tuple[float, float, float, float]:
    xs, ys = [c[0] for c in corners], [c[1] for c in corners]
    return (min(xs), min(ys), max(xs), max(ys))


def test_household_content_appears() -> None:
    scenes = [scene(seed, size) for seed, size in CASES]
    categories = {o.category for s in scenes for o in s.objects}
    for expected in ("bed", "pillow", "sofa", "tv", "dining table", "fork", "toilet", "fridge"):
        assert expected in categories
    types = {r.room_type for s in scenes for r in s.rooms}
    assert types == set(hh.ROOM_TYPES)
    states = {o.state for s in scenes for o in s.objects}
    assert {"on", "off", "open", "closed"} <= states
