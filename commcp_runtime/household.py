"""Household taxonomy: room types, furniture, small objects, colours, states, relations.

Plain data plus lookup functions, shared by the procedural world generator (what goes
where), the question generator and the relevance oracle (how related two categories are).
No numpy here on purpose: the inference worker's oracle imports this module.

Category names are lower-case words separated by single spaces ("coffee table").
:func:`canonical_category` maps synonyms and plurals ("couch", "pillows") onto them.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import lru_cache

RGB = tuple[int, int, int]
# Width (object x), depth (object y), height (z) in metres. For furniture against a wall the
# width runs along the wall and the depth away from it (a bed is 1.6 wide, 2.0 deep).
Size = tuple[float, float, float]

ROOM_TYPES: tuple[str, ...] = (
    "living room",
    "kitchen",
    "bedroom",
    "bathroom",
    "hallway",
    "dining room",
    "office",
    "laundry",
)

# Named colours an object can take; RGB used by the renderer.
COLOURS: dict[str, RGB] = {
    "white": (235, 235, 230),
    "black": (30, 30, 32),
    "grey": (128, 128, 128),
    "red": (190, 40, 40),
    "blue": (45, 80, 180),
    "green": (50, 140, 60),
    "yellow": (225, 200, 50),
    "orange": (230, 130, 40),
    "brown": (120, 80, 45),
    "beige": (215, 195, 160),
    "pink": (230, 150, 170),
    "purple": (120, 60, 150),
    "silver": (190, 190, 195),
}

# Colours of the building itself (not objects): used by the renderer for walls and floor.
WALL_RGB: RGB = (210, 205, 195)
FLOOR_RGB: RGB = (160, 140, 115)

# Structural or ubiquitous features: seeing one says nothing about where a target is.
STRUCTURAL_CATEGORIES: frozenset[str] = frozenset(
    {
        "wall",
        "floor",
        "ceiling",
        "door",
        "doorway",
        "window",
        "rug",
        "carpet",
        "stairs",
        "curtain",
        "light switch",
        "baseboard",
        "column",
        "ceiling light",
        "radiator",
        "picture",
        "mirror",
    }
)

STATE_PAIRS: dict[str, tuple[str, str]] = {
    "power": ("on", "off"),
    "open": ("open", "closed"),
}

_WOOD = ("brown", "beige", "white", "black")
_FABRIC = ("grey", "blue", "red", "green", "beige", "brown")
_BRIGHT = ("red", "blue", "green", "yellow", "orange", "pink", "purple", "white")
_APPLIANCE = ("white", "silver", "black")


@dataclass(frozen=True)
class FurnitureSpec:
    """A piece of furniture: which rooms hold it, how many, and whether it hugs a wall."""

    category: str
    size: Size
    rooms: tuple[str, ...]
    count: tuple[int, int]  # inclusive range per room of a listed type
    against_wall: bool
    colours: tuple[str, ...]
    states: tuple[str, ...] = ()


@dataclass(frozen=True)
class SmallObjectSpec:
    """A small object, placed on (or, if ``on_floor``, beside) one of its host furniture."""

    category: str
    size: Size
    hosts: tuple[str, ...]
    count: tuple[int, int]  # inclusive range per host instance
    colours: tuple[str, ...]
    states: tuple[str, ...] = ()
    on_floor: bool = False


_ON_OFF = STATE_PAIRS["power"]
_OPEN_CLOSED = STATE_PAIRS["open"]

_F = FurnitureSpec
FURNITURE: dict[str, FurnitureSpec] = {
    f.category: f
    for f in (
        _F("sofa", (2.0, 0.9, 0.85), ("living room",), (1, 1), True, _FABRIC),
        _F("armchair", (0.8, 0.8, 0.9), ("living room",), (0, 2), False, _FABRIC),
        _F("coffee table", (1.1, 0.6, 0.45), ("living room",), (1, 1), False, _WOOD),
        _F("tv stand", (1.6, 0.45, 0.5), ("living room", "bedroom"), (0, 1), True, _WOOD),
        _F("bookshelf", (1.0, 0.35, 1.8), ("living room", "office"), (0, 1), True, _WOOD),
        _F(
            "floor lamp",
            (0.4, 0.4, 1.6),
            ("living room", "office"),
            (0, 1),
            False,
            ("black", "white", "silver"),
            _ON_OFF,
        ),
        _F("side table", (0.5, 0.5, 0.55), ("living room",), (0, 2), False, _WOOD),
        _F("kitchen counter", (2.4, 0.6, 0.9), ("kitchen",), (1, 2), True, _WOOD),
        _F("fridge", (0.8, 0.7, 1.8), ("kitchen",), (1, 1), True, _APPLIANCE, _OPEN_CLOSED),
        _F("stove", (0.75, 0.65, 0.9), ("kitchen",), (1, 1), True, _APPLIANCE, _ON_OFF),
        _F("kitchen table", (1.2, 0.8, 0.75), ("kitchen",), (0, 1), False, _WOOD),
        _F("bed", (1.6, 2.0, 0.55), ("bedroom",), (1, 1), True, _FABRIC),
        _F("nightstand", (0.5, 0.45, 0.55), ("bedroom",), (1, 2), True, _WOOD),
        _F("wardrobe", (1.4, 0.6, 2.0), ("bedroom",), (1, 1), True, _WOOD, _OPEN_CLOSED),
        _F("dresser", (1.2, 0.5, 0.9), ("bedroom",), (0, 1), True, _WOOD),
        _F("toilet", (0.4, 0.7, 0.8), ("bathroom",), (1, 1), True, ("white",)),
        _F("bathtub", (1.7, 0.75, 0.6), ("bathroom",), (0, 1), True, ("white", "beige")),
        _F("bathroom sink", (0.6, 0.45, 0.85), ("bathroom",), (1, 1), True, ("white",)),
        _F("towel rack", (0.6, 0.2, 1.0), ("bathroom",), (0, 1), True, ("silver", "white")),
        _F("shoe rack", (1.0, 0.35, 0.5), ("hallway",), (1, 1), True, _WOOD),
        _F("coat rack", (0.5, 0.5, 1.8), ("hallway",), (0, 1), False, ("black", "brown")),
        _F("console table", (1.0, 0.35, 0.8), ("hallway",), (0, 1), True, _WOOD),
        _F("dining table", (1.8, 0.9, 0.75), ("dining room",), (1, 1), False, _WOOD),
        _F("dining chair", (0.45, 0.5, 0.9), ("dining room",), (2, 4), False, _WOOD),
        _F("sideboard", (1.6, 0.45, 0.85), ("dining room",), (0, 1), True, _WOOD),
        _F("desk", (1.4, 0.7, 0.75), ("office", "bedroom"), (0, 1), True, _WOOD),
        _F("office chair", (0.6, 0.6, 1.0), ("office",), (1, 1), False, ("black", "grey")),
        _F("filing cabinet", (0.45, 0.6, 1.0), ("office",), (0, 1), True, ("grey", "black", "white"), _OPEN_CLOSED),
        _F("washing machine", (0.6, 0.6, 0.85), ("laundry",), (1, 1), True, _APPLIANCE, _OPEN_CLOSED),
        _F("dryer", (0.6, 0.6, 0.85), ("laundry",), (0, 1), True, _APPLIANCE, _OPEN_CLOSED),
        _F("laundry shelf", (1.0, 0.4, 1.6), ("laundry",), (0, 1), True, ("white", "grey")),
        _F("ironing board", (1.2, 0.35, 0.9), ("laundry",), (0, 1), False, ("white", "blue")),
        _F("potted plant", (0.4, 0.4, 1.0), ("living room", "hallway", "office"), (0, 1), False, ("green",)),
    )
}

_S = SmallObjectSpec
SMALL_OBJECTS: dict[str, SmallObjectSpec] = {
    s.category: s
    for s in (
        _S("pillow", (0.5, 0.35, 0.15), ("bed", "sofa"), (1, 2), _BRIGHT),
        _S("cushion", (0.4, 0.4, 0.12), ("sofa", "armchair", "bed"), (0, 2), _BRIGHT),
        _S("blanket", (0.8, 0.6, 0.05), ("bed", "sofa"), (0, 1), _FABRIC),
        _S("tv", (1.1, 0.1, 0.65), ("tv stand",), (1, 1), ("black",), _ON_OFF),
        _S("remote", (0.18, 0.05, 0.03), ("coffee table", "sofa", "tv stand"), (0, 1), ("black", "grey")),
        _S("book", (0.22, 0.16, 0.04), ("bookshelf", "coffee table", "nightstand", "desk"), (0, 2), _BRIGHT),
        _S("vase", (0.15, 0.15, 0.3), ("coffee table", "sideboard", "console table", "dining table"), (0, 1), _BRIGHT),
        _S(
            "table lamp",
            (0.3, 0.3, 0.5),
            ("nightstand", "side table", "dresser"),
            (0, 1),
            ("white", "beige", "black"),
            _ON_OFF,
        ),
        _S("alarm clock", (0.15, 0.08, 0.1), ("nightstand",), (0, 1), ("black", "white", "red")),
        _S("microwave", (0.5, 0.38, 0.3), ("kitchen counter",), (0, 1), _APPLIANCE, _OPEN_CLOSED),
        _S("kettle", (0.2, 0.18, 0.25), ("kitchen counter", "stove"), (0, 1), _APPLIANCE),
        _S("toaster", (0.28, 0.18, 0.2), ("kitchen counter",), (0, 1), (*_APPLIANCE, "red")),
        _S("cutting board", (0.4, 0.25, 0.02), ("kitchen counter",), (0, 1), ("brown",)),
        _S("fruit bowl", (0.3, 0.3, 0.12), ("kitchen counter", "kitchen table", "dining table"), (0, 1), _BRIGHT),
        _S("pot", (0.28, 0.28, 0.18), ("stove",), (0, 1), ("silver", "black", "red")),
        _S("plate", (0.26, 0.26, 0.03), ("dining table", "kitchen table"), (1, 4), ("white", "blue", "black")),
        _S("fork", (0.2, 0.03, 0.02), ("dining table",), (0, 2), ("silver",)),
        _S("knife", (0.22, 0.03, 0.02), ("dining table", "kitchen counter"), (0, 2), ("silver",)),
        _S("spoon", (0.18, 0.04, 0.02), ("dining table",), (0, 2), ("silver",)),
        _S("napkin", (0.2, 0.2, 0.01), ("dining table",), (0, 2), ("white", "red", "yellow")),
        _S("cup", (0.09, 0.09, 0.1), ("dining table", "kitchen counter", "desk", "coffee table"), (0, 2), _BRIGHT),
        _S("candle", (0.08, 0.08, 0.2), ("dining table", "sideboard"), (0, 1), ("white", "red")),
        _S("towel", (0.5, 0.1, 0.6), ("towel rack", "bathtub"), (1, 1), _BRIGHT),
        _S("bath mat", (0.8, 0.5, 0.01), ("bathtub", "bathroom sink"), (1, 1), _BRIGHT, on_floor=True),
        _S("toothbrush", (0.2, 0.03, 0.03), ("bathroom sink",), (0, 2), _BRIGHT),
        _S("soap", (0.09, 0.06, 0.04), ("bathroom sink", "bathtub"), (0, 1), ("white", "yellow", "pink")),
        _S("toilet paper", (0.12, 0.12, 0.11), ("toilet",), (1, 1), ("white",)),
        _S("shoes", (0.3, 0.2, 0.12), ("shoe rack",), (1, 2), ("black", "brown", "white")),
        _S("umbrella", (0.12, 0.12, 0.9), ("coat rack", "shoe rack"), (0, 1), _BRIGHT, on_floor=True),
        _S("keys", (0.08, 0.05, 0.02), ("console table",), (0, 1), ("silver",)),
        _S("laptop", (0.34, 0.24, 0.02), ("desk", "coffee table", "bed"), (0, 1), ("silver", "black"), _ON_OFF),
        _S("monitor", (0.6, 0.18, 0.42), ("desk",), (0, 1), ("black",), _ON_OFF),
        _S("keyboard", (0.44, 0.14, 0.03), ("desk",), (0, 1), ("black", "white")),
        _S("desk lamp", (0.2, 0.2, 0.45), ("desk",), (0, 1), ("black", "white", "silver"), _ON_OFF),
        _S("pen", (0.14, 0.01, 0.01), ("desk",), (0, 2), ("blue", "black", "red")),
        _S("detergent", (0.2, 0.12, 0.3), ("washing machine", "laundry shelf"), (0, 1), ("blue", "orange", "green")),
        _S(
            "laundry basket",
            (0.5, 0.4, 0.5),
            ("washing machine", "dryer"),
            (0, 1),
            ("white", "beige", "blue"),
            on_floor=True,
        ),
        _S("clothes", (0.35, 0.3, 0.05), ("ironing board", "bed", "dryer"), (0, 1), _BRIGHT),
        _S("plant pot", (0.15, 0.15, 0.2), ("sideboard", "desk", "console table"), (0, 1), ("green",)),
    )
}

# Synonyms and generic names. A generic name (e.g. "lamp") is the same category ("A") as
# each of its kinds; a synonym maps to exactly one canonical category.
SYNONYMS: dict[str, str] = {
    "couch": "sofa",
    "settee": "sofa",
    "television": "tv",
    "tv set": "tv",
    "remote control": "remote",
    "refrigerator": "fridge",
    "fridge freezer": "fridge",
    "cooker": "stove",
    "oven": "stove",
    "bedside table": "nightstand",
    "night stand": "nightstand",
    "closet": "wardrobe",
    "chest of drawers": "dresser",
    "bath": "bathtub",
    "tub": "bathtub",
    "washbasin": "bathroom sink",
    "sink": "bathroom sink",
    "washer": "washing machine",
    "tumble dryer": "dryer",
    "bookcase": "bookshelf",
    "computer monitor": "monitor",
    "screen": "monitor",
    "notebook computer": "laptop",
    "mug": "cup",
    "bath rug": "bath mat",
    "shoe": "shoes",
    "sneakers": "shoes",
    "houseplant": "potted plant",
    "plant": "potted plant",
    "sofa chair": "armchair",
    "counter": "kitchen counter",
    "worktop": "kitchen counter",
    "serviette": "napkin",
    "dish": "plate",
    "duvet": "blanket",
    "throw": "blanket",
    "hamper": "laundry basket",
}
GENERIC: dict[str, frozenset[str]] = {
    "lamp": frozenset({"floor lamp", "table lamp", "desk lamp"}),
    "chair": frozenset({"armchair", "dining chair", "office chair"}),
    "table": frozenset({"coffee table", "dining table", "kitchen table", "console table", "nightstand", "desk"}),
    "utensil": frozenset({"fork", "knife", "spoon"}),
    "cutlery": frozenset({"fork", "knife", "spoon"}),
    "cabinet": frozenset({"filing cabinet", "sideboard", "wardrobe", "dresser"}),
    "shelf": frozenset({"bookshelf", "laundry shelf", "shoe rack"}),
    "appliance": frozenset({"fridge", "stove", "microwave", "washing machine", "dryer", "kettle", "toaster"}),
}


def normalize(name: str) -> str:
    """Lower case, ``_``/``-`` as spaces, single spaces."""
    return re.sub(r"\s+", " ", re.sub(r"[_\-]", " ", name.strip().lower()))


def _known(name: str) -> bool:
    return (
        name in FURNITURE
        or name in SMALL_OBJECTS
        or name in STRUCTURAL_CATEGORIES
        or name in SYNONYMS
        or name in GENERIC
    )


CATEGORY_CACHE_SIZE = 1024  # names come from query contexts: bounded (the taxonomy has about 120)


@lru_cache(maxsize=CATEGORY_CACHE_SIZE)
def canonical_category(name: str) -> str:
    """The canonical category for ``name`` (synonyms and simple plurals resolved).

    Generic names ("lamp") and unknown names are returned normalized but unchanged.
    """
    norm = normalize(name)
    candidates = [norm]
    if norm.endswith("es"):
        candidates.append(norm[:-2])
    if norm.endswith("s"):
        candidates.append(norm[:-1])
    for cand in candidates:
        if _known(cand):
            return SYNONYMS.get(cand, cand)
    return norm


def _kinds(name: str) -> frozenset[str]:
    """Specific categories a canonical name denotes (itself, or a generic's kinds)."""
    return GENERIC.get(name, frozenset({name}))


@lru_cache(maxsize=CATEGORY_CACHE_SIZE)
def rooms_of_category(name: str) -> frozenset[str]:
    """Room types where the category typically occurs (empty for structural / unknown)."""
    rooms: set[str] = set()
    for cat in _kinds(canonical_category(name)):
        if cat in FURNITURE:
            rooms.update(FURNITURE[cat].rooms)
        elif cat in SMALL_OBJECTS:
            for host in SMALL_OBJECTS[cat].hosts:
                if host in FURNITURE:
                    rooms.update(FURNITURE[host].rooms)
    return frozenset(rooms)


def room_of_category(name: str) -> str | None:
    """The single most typical room type of a category (first in :data:`ROOM_TYPES`)."""
    rooms = rooms_of_category(name)
    return next((r for r in ROOM_TYPES if r in rooms), None)


@lru_cache(maxsize=CATEGORY_CACHE_SIZE)
def hosts_of_category(name: str) -> frozenset[str]:
    """Furniture a small object is placed on or beside (empty for furniture / unknown)."""
    hosts: set[str] = set()
    for cat in _kinds(canonical_category(name)):
        if cat in SMALL_OBJECTS:
            hosts.update(SMALL_OBJECTS[cat].hosts)
    return frozenset(hosts)


def states_of(name: str) -> tuple[str, ...]:
    """The state values a category can take ((), ("on", "off") or ("open", "closed"))."""
    cat = canonical_category(name)
    if cat == "door":
        return _OPEN_CLOSED
    if cat in FURNITURE:
        return FURNITURE[cat].states
    if cat in SMALL_OBJECTS:
        return SMALL_OBJECTS[cat].states
    return ()


def furniture_for_room(room_type: str) -> tuple[FurnitureSpec, ...]:
    """Furniture specs that may appear in a room of the given type, in table order."""
    return tuple(f for f in FURNITURE.values() if room_type in f.rooms)


def small_objects_for_host(host_category: str) -> tuple[SmallObjectSpec, ...]:
    """Small-object specs that may be placed on / beside the given furniture."""
    return tuple(s for s in SMALL_OBJECTS.values() if host_category in s.hosts)


def all_categories() -> tuple[str, ...]:
    """Every placeable object category (furniture then small objects)."""
    return (*FURNITURE, *SMALL_OBJECTS)


def is_structural(name: str) -> bool:
    """Whether the category is a structural / common feature of any home."""
    return canonical_category(name) in STRUCTURAL_CATEGORIES


def relation(observed_category: str, target_category: str) -> str:
    """How seeing ``observed_category`` bears on finding ``target_category``.

    "A": the same category (synonyms, plurals and generic names count);
    "D": the observed thing is a structural / common feature (wall, door, floor, ...);
    "B": highly relevant: one hosts the other, they share a host, or they occur in a
    common room type; "C": not strongly related (also for unknown categories).
    """
    obs, tgt = canonical_category(observed_category), canonical_category(target_category)
    if _kinds(obs) & _kinds(tgt):
        return "A"
    if obs in STRUCTURAL_CATEGORIES:
        return "D"
    obs_hosts, tgt_hosts = hosts_of_category(obs), hosts_of_category(tgt)
    if _kinds(obs) & tgt_hosts or _kinds(tgt) & obs_hosts or obs_hosts & tgt_hosts:
        return "B"
    if rooms_of_category(obs) & rooms_of_category(tgt):
        return "B"
    return "C"
