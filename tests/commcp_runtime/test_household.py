"""Household taxonomy: consistency of the shared tables and the relation() contract."""

from __future__ import annotations

import pytest

from commcp_runtime import household as hh


def test_every_host_is_furniture_and_every_room_is_known() -> None:
    for category, hosts in hh.SMALL_OBJECT_HOSTS.items():
        assert hosts, category
        assert all(h in hh.FURNITURE_ROOMS for h in hosts), category
    for category, rooms in hh.FURNITURE_ROOMS.items():
        assert rooms, category
        assert all(r in hh.ROOM_TYPES for r in rooms), category
    assert not set(hh.FURNITURE_ROOMS) & set(hh.SMALL_OBJECT_HOSTS)


def test_every_state_is_a_state_pair_of_a_known_category() -> None:
    known = set(hh.all_categories()) | hh.STRUCTURAL_CATEGORIES
    for category, states in hh.CATEGORY_STATES.items():
        assert category in known, category
        assert states in hh.STATE_PAIRS.values(), category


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
