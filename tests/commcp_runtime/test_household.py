"""Household taxonomy: consistency of the tables and the relation() contract."""

from __future__ import annotations

import pytest

from commcp_runtime import household as hh


def test_every_host_is_furniture_and_every_room_is_known() -> None:
    for spec in hh.SMALL_OBJECTS.values():
        assert spec.hosts, spec.category
        assert all(h in hh.FURNITURE for h in spec.hosts), spec.category
        assert all(c in hh.COLOURS for c in spec.colours), spec.category
    for furniture in hh.FURNITURE.values():
        assert all(r in hh.ROOM_TYPES for r in furniture.rooms), furniture.category
        assert all(c in hh.COLOURS for c in furniture.colours), furniture.category
        assert 0 <= furniture.count[0] <= furniture.count[1]


def test_every_room_type_has_required_furniture() -> None:
    for room in hh.ROOM_TYPES:
        assert any(f.count[0] >= 1 for f in hh.furniture_for_room(room)), room


def test_synonyms_resolve_to_known_categories() -> None:
    known = set(hh.all_categories()) | hh.STRUCTURAL_CATEGORIES
    assert all(target in known for target in hh.SYNONYMS.values())
    assert all(kinds <= known for kinds in hh.GENERIC.values())
    assert hh.canonical_category("Couch") == "sofa"
    assert hh.canonical_category("pillows") == "pillow"
    assert hh.canonical_category("coffee_table") == "coffee table"


@pytest.mark.parametrize(
    ("observed", "target", "expected"),
    [
        ("pillow", "pillow", "A"),
        ("pillows", "Pillow", "A"),
        ("couch", "sofa", "A"),
        ("lamp", "table lamp", "A"),
        ("door", "door", "A"),
        ("bed", "pillow", "B"),
        ("pillow", "bed", "B"),
        ("sofa", "tv", "B"),
        ("remote", "tv", "B"),
        ("fork", "napkin", "B"),
        ("bathtub", "bath mat", "B"),
        ("washing machine", "detergent", "B"),
        ("fridge", "pillow", "C"),
        ("toilet", "fork", "C"),
        ("spaceship", "pillow", "C"),
        ("wall", "tv", "D"),
        ("door", "fridge", "D"),
        ("floor", "pillow", "D"),
        ("rug", "sofa", "D"),
    ],
)
def test_relation(observed: str, target: str, expected: str) -> None:
    assert hh.relation(observed, target) == expected


def test_states_and_rooms() -> None:
    assert hh.states_of("tv") == ("on", "off")
    assert hh.states_of("fridge") == ("open", "closed")
    assert hh.states_of("door") == ("open", "closed")
    assert hh.states_of("pillow") == ()
    assert hh.room_of_category("washing machine") == "laundry"
    assert "bedroom" in hh.rooms_of_category("pillow")
    assert hh.room_of_category("wall") is None
    assert "bed" in hh.hosts_of_category("pillows")
