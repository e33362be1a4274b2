"""Unambiguous noun phrases for scene objects, plurals, articles and room phrases.

A subject phrase names exactly one object of its scope (the scene for location questions,
a room otherwise). Phrasings, tried in order:

- ``"{category}"`` when the category is unique in the scope;
- ``"{category} on the {host}"`` (``by the`` for small objects standing on the floor)
  when exactly one object of the category has a host of that category in the scope;
- ``"{colour} {category}"`` (only where colour may be named) when exactly one object of
  the category has that colour in the scope.
"""

from __future__ import annotations

from collections.abc import Sequence

from sim_host.world.model import Scene, SceneObject

_IRREGULAR = {"knife": "knives", "shelf": "shelves", "shoes": "shoes", "clothes": "clothes", "keys": "keys"}


def plural(category: str) -> str:
    """The plural of a category name ("dining chair" -> "dining chairs")."""
    head, _, last = category.rpartition(" ")
    if last in _IRREGULAR:
        word = _IRREGULAR[last]
    elif last.endswith(("s", "sh", "ch", "x")):
        word = last + "es"
    elif last.endswith("y") and last[-2:-1] not in "aeiou":
        word = last[:-1] + "ies"
    else:
        word = last + "s"
    return f"{head} {word}" if head else word


# Nouns with no singular ("clothes") and mass nouns ("soap"): "any", never "a".
PLURAL_ONLY = frozenset({"clothes", "shoes", "keys"})
MASS = frozenset({"soap", "detergent", "toilet paper"})


def article(word: str) -> str:
    """ "a" / "an", or "any" for a noun that has no singular or is uncountable."""
    if word in PLURAL_ONLY or word in MASS:
        return "any"
    return "an" if word[:1] in "aeiou" else "a"


def there_is(category: str) -> str:
    """ "Is there a lamp", "Is there any soap", "Are there any clothes"."""
    verb = "Are" if category in PLURAL_ONLY else "Is"
    return f"{verb} there {article(category)} {category}"


def room_phrase(room: str) -> str:
    """ "the kitchen", but "bedroom 2" (numbered rooms are proper names)."""
    return room if room.rsplit(" ", 1)[-1].isdigit() else f"the {room}"


def host_preposition(obj: SceneObject) -> str:
    return "by" if obj.host and obj.on_floor else "on"


def _host_category(scene: Scene, obj: SceneObject) -> str:
    return scene.object(obj.host).category if obj.host else ""


def subject_phrase(scene: Scene, obj: SceneObject, scope: Sequence[SceneObject], allow_colour: bool) -> str | None:
    """A phrase naming ``obj`` alone among ``scope`` (which holds it), or None."""
    same = [o for o in scope if o.category == obj.category]
    if len(same) == 1:
        return obj.category
    host = _host_category(scene, obj)
    if host and sum(_host_category(scene, o) == host for o in same) == 1:
        return f"{obj.category} {host_preposition(obj)} the {host}"
    if allow_colour and sum(o.colour == obj.colour for o in same) == 1:
        return f"{obj.colour} {obj.category}"
    return None
