"""The generator's furniture tables: the shared taxonomy's categories, each with a size, a
count range and colours the taxonomy knows."""

from __future__ import annotations

from commcp_runtime import household as hh
from sim_host.world import furniture as fu


def test_the_tables_list_the_taxonomys_categories_in_its_order() -> None:
    assert list(fu.FURNITURE) == list(hh.FURNITURE_ROOMS)
    assert list(fu.SMALL_OBJECTS) == list(hh.SMALL_OBJECT_HOSTS)
    assert (*fu.FURNITURE, *fu.SMALL_OBJECTS) == hh.all_categories()


def test_every_spec_is_placeable() -> None:
    specs: list[fu.FurnitureSpec | fu.SmallObjectSpec] = [*fu.FURNITURE.values(), *fu.SMALL_OBJECTS.values()]
    for spec in specs:
        assert spec.colours and all(c in hh.COLOURS for c in spec.colours), spec.category
        assert 0 <= spec.count[0] <= spec.count[1], spec.category
        assert all(x > 0 for x in spec.size), spec.category
        assert spec.states == hh.states_of(spec.category), spec.category


def test_every_room_type_has_required_furniture() -> None:
    for room in hh.ROOM_TYPES:
        assert any(f.count[0] >= 1 for f in fu.furniture_for_room(room)), room


def test_the_lookups_follow_the_shared_relations() -> None:
    assert [f.category for f in fu.furniture_for_room("bathroom")] == [
        "toilet",
        "bathtub",
        "bathroom sink",
        "towel rack",
    ]
    on_bed = ["pillow", "cushion", "blanket", "laptop", "clothes"]
    assert [s.category for s in fu.small_objects_for_host("bed")] == on_bed
    for host in fu.FURNITURE:
        assert {s.category for s in fu.small_objects_for_host(host)} == {
            c for c, hosts in hh.SMALL_OBJECT_HOSTS.items() if host in hosts
        }
    assert fu.SMALL_OBJECTS["bath mat"].on_floor and not fu.SMALL_OBJECTS["pillow"].on_floor
    assert fu.FURNITURE["bed"].against_wall and fu.FURNITURE["bed"].rooms == ("bedroom",)
