"""What the procedural world generator needs to place each category: its size, how many of
it a room (or a host) gets, where it stands (against a wall, on the floor beside its host)
and the colours it comes in.

The rest of each category is the shared vocabulary (:mod:`commcp_runtime.household`): the
room types a piece of furniture stands in, the furniture a small object goes on and the
states a category takes, which the relevance oracle and the question generator reason with
too. The tables here list the same categories in the same order (the generator's order).
"""

from __future__ import annotations

from dataclasses import dataclass

from commcp_runtime import household as hh

# Width (object x), depth (object y), height (z) in metres. For furniture against a wall the
# width runs along the wall and the depth away from it (a bed is 1.6 wide, 2.0 deep).
Size = tuple[float, float, float]

_WOOD = ("brown", "beige", "white", "black")
_FABRIC = ("grey", "blue", "red", "green", "beige", "brown")
_BRIGHT = ("red", "blue", "green", "yellow", "orange", "pink", "purple", "white")
_APPLIANCE = ("white", "silver", "black")


@dataclass(frozen=True)
class FurnitureSpec:
    """A piece of furniture: its size, how many per room, whether it hugs a wall, its colours."""

    category: str
    size: Size
    count: tuple[int, int]  # inclusive range per room of a listed type
    against_wall: bool
    colours: tuple[str, ...]

    @property
    def rooms(self) -> tuple[str, ...]:
        """The room types it stands in."""
        return hh.FURNITURE_ROOMS[self.category]

    @property
    def states(self) -> tuple[str, ...]:
        """The states it takes (none, or a pair of :data:`~commcp_runtime.household.STATE_PAIRS`)."""
        return hh.CATEGORY_STATES.get(self.category, ())


@dataclass(frozen=True)
class SmallObjectSpec:
    """A small object, placed on (or, if ``on_floor``, beside) one of its host furniture."""

    category: str
    size: Size
    count: tuple[int, int]  # inclusive range per host instance
    colours: tuple[str, ...]
    on_floor: bool = False

    @property
    def hosts(self) -> tuple[str, ...]:
        """The furniture it goes on (or beside)."""
        return hh.SMALL_OBJECT_HOSTS[self.category]

    @property
    def states(self) -> tuple[str, ...]:
        """The states it takes (none, or a pair of :data:`~commcp_runtime.household.STATE_PAIRS`)."""
        return hh.CATEGORY_STATES.get(self.category, ())


_F = FurnitureSpec
FURNITURE: dict[str, FurnitureSpec] = {
    f.category: f
    for f in (
        _F("sofa", (2.0, 0.9, 0.85), (1, 1), True, _FABRIC),
        _F("armchair", (0.8, 0.8, 0.9), (0, 2), False, _FABRIC),
        _F("coffee table", (1.1, 0.6, 0.45), (1, 1), False, _WOOD),
        _F("tv stand", (1.6, 0.45, 0.5), (0, 1), True, _WOOD),
        _F("bookshelf", (1.0, 0.35, 1.8), (0, 1), True, _WOOD),
        _F("floor lamp", (0.4, 0.4, 1.6), (0, 1), False, ("black", "white", "silver")),
        _F("side table", (0.5, 0.5, 0.55), (0, 2), False, _WOOD),
        _F("kitchen counter", (2.4, 0.6, 0.9), (1, 2), True, _WOOD),
        _F("fridge", (0.8, 0.7, 1.8), (1, 1), True, _APPLIANCE),
        _F("stove", (0.75, 0.65, 0.9), (1, 1), True, _APPLIANCE),
        _F("kitchen table", (1.2, 0.8, 0.75), (0, 1), False, _WOOD),
        _F("bed", (1.6, 2.0, 0.55), (1, 1), True, _FABRIC),
        _F("nightstand", (0.5, 0.45, 0.55), (1, 2), True, _WOOD),
        _F("wardrobe", (1.4, 0.6, 2.0), (1, 1), True, _WOOD),
        _F("dresser", (1.2, 0.5, 0.9), (0, 1), True, _WOOD),
        _F("toilet", (0.4, 0.7, 0.8), (1, 1), True, ("white",)),
        _F("bathtub", (1.7, 0.75, 0.6), (0, 1), True, ("white", "beige")),
        _F("bathroom sink", (0.6, 0.45, 0.85), (1, 1), True, ("white",)),
        _F("towel rack", (0.6, 0.2, 1.0), (0, 1), True, ("silver", "white")),
        _F("shoe rack", (1.0, 0.35, 0.5), (1, 1), True, _WOOD),
        _F("coat rack", (0.5, 0.5, 1.8), (0, 1), False, ("black", "brown")),
        _F("console table", (1.0, 0.35, 0.8), (0, 1), True, _WOOD),
        _F("dining table", (1.8, 0.9, 0.75), (1, 1), False, _WOOD),
        _F("dining chair", (0.45, 0.5, 0.9), (2, 4), False, _WOOD),
        _F("sideboard", (1.6, 0.45, 0.85), (0, 1), True, _WOOD),
        _F("desk", (1.4, 0.7, 0.75), (0, 1), True, _WOOD),
        _F("office chair", (0.6, 0.6, 1.0), (1, 1), False, ("black", "grey")),
        _F("filing cabinet", (0.45, 0.6, 1.0), (0, 1), True, ("grey", "black", "white")),
        _F("washing machine", (0.6, 0.6, 0.85), (1, 1), True, _APPLIANCE),
        _F("dryer", (0.6, 0.6, 0.85), (0, 1), True, _APPLIANCE),
        _F("laundry shelf", (1.0, 0.4, 1.6), (0, 1), True, ("white", "grey")),
        _F("ironing board", (1.2, 0.35, 0.9), (0, 1), False, ("white", "blue")),
        _F("potted plant", (0.4, 0.4, 1.0), (0, 1), False, ("green",)),
    )
}

_S = SmallObjectSpec
SMALL_OBJECTS: dict[str, SmallObjectSpec] = {
    s.category: s
    for s in (
        _S("pillow", (0.5, 0.35, 0.15), (1, 2), _BRIGHT),
        _S("cushion", (0.4, 0.4, 0.12), (0, 2), _BRIGHT),
        _S("blanket", (0.8, 0.6, 0.05), (0, 1), _FABRIC),
        _S("tv", (1.1, 0.1, 0.65), (1, 1), ("black",)),
        _S("remote", (0.18, 0.05, 0.03), (0, 1), ("black", "grey")),
        _S("book", (0.22, 0.16, 0.04), (0, 2), _BRIGHT),
        _S("vase", (0.15, 0.15, 0.3), (0, 1), _BRIGHT),
        _S("table lamp", (0.3, 0.3, 0.5), (0, 1), ("white", "beige", "black")),
        _S("alarm clock", (0.15, 0.08, 0.1), (0, 1), ("black", "white", "red")),
        _S("microwave", (0.5, 0.38, 0.3), (0, 1), _APPLIANCE),
        _S("kettle", (0.2, 0.18, 0.25), (0, 1), _APPLIANCE),
        _S("toaster", (0.28, 0.18, 0.2), (0, 1), (*_APPLIANCE, "red")),
        _S("cutting board", (0.4, 0.25, 0.02), (0, 1), ("brown",)),
        _S("fruit bowl", (0.3, 0.3, 0.12), (0, 1), _BRIGHT),
        _S("pot", (0.28, 0.28, 0.18), (0, 1), ("silver", "black", "red")),
        _S("plate", (0.26, 0.26, 0.03), (1, 4), ("white", "blue", "black")),
        _S("fork", (0.2, 0.03, 0.02), (0, 2), ("silver",)),
        _S("knife", (0.22, 0.03, 0.02), (0, 2), ("silver",)),
        _S("spoon", (0.18, 0.04, 0.02), (0, 2), ("silver",)),
        _S("napkin", (0.2, 0.2, 0.01), (0, 2), ("white", "red", "yellow")),
        _S("cup", (0.09, 0.09, 0.1), (0, 2), _BRIGHT),
        _S("candle", (0.08, 0.08, 0.2), (0, 1), ("white", "red")),
        _S("towel", (0.5, 0.1, 0.6), (1, 1), _BRIGHT),
        _S("bath mat", (0.8, 0.5, 0.01), (1, 1), _BRIGHT, on_floor=True),
        _S("toothbrush", (0.2, 0.03, 0.03), (0, 2), _BRIGHT),
        _S("soap", (0.09, 0.06, 0.04), (0, 1), ("white", "yellow", "pink")),
        _S("toilet paper", (0.12, 0.12, 0.11), (1, 1), ("white",)),
        _S("shoes", (0.3, 0.2, 0.12), (1, 2), ("black", "brown", "white")),
        _S("umbrella", (0.12, 0.12, 0.9), (0, 1), _BRIGHT, on_floor=True),
        _S("keys", (0.08, 0.05, 0.02), (0, 1), ("silver",)),
        _S("laptop", (0.34, 0.24, 0.02), (0, 1), ("silver", "black")),
        _S("monitor", (0.6, 0.18, 0.42), (0, 1), ("black",)),
        _S("keyboard", (0.44, 0.14, 0.03), (0, 1), ("black", "white")),
        _S("desk lamp", (0.2, 0.2, 0.45), (0, 1), ("black", "white", "silver")),
        _S("pen", (0.14, 0.01, 0.01), (0, 2), ("blue", "black", "red")),
        _S("detergent", (0.2, 0.12, 0.3), (0, 1), ("blue", "orange", "green")),
        _S("laundry basket", (0.5, 0.4, 0.5), (0, 1), ("white", "beige", "blue"), on_floor=True),
        _S("clothes", (0.35, 0.3, 0.05), (0, 1), _BRIGHT),
        _S("plant pot", (0.15, 0.15, 0.2), (0, 1), ("green",)),
    )
}


def furniture_for_room(room_type: str) -> tuple[FurnitureSpec, ...]:
    """Furniture specs that may appear in a room of the given type, in table order."""
    return tuple(f for f in FURNITURE.values() if room_type in f.rooms)


def small_objects_for_host(host_category: str) -> tuple[SmallObjectSpec, ...]:
    """Small-object specs that may be placed on / beside the given furniture."""
    return tuple(s for s in SMALL_OBJECTS.values() if host_category in s.hosts)
