"""Household taxonomy: the vocabulary every process shares.

Room types, object categories, the colour and state words, synonyms and generic names
(:func:`canonical_category`), and how categories go together: the room types a piece of
furniture stands in, the furniture a small object goes on, the states a category takes.
From these the relevance oracle tells how related two categories are (:func:`relation`),
the question generator what a room is likely to hold, perception what a reported name is.
No numpy here on purpose: the inference worker's oracle imports this module. What only the
procedural world generator needs (sizes, counts, where in a room a piece stands, the colours
each category comes in, the building's colours) is the sim host's
(:mod:`sim_host.world.furniture`).

Category names are lower-case words separated by single spaces ("coffee table").
:func:`canonical_category` maps synonyms and plurals ("couch", "pillows") onto them.
"""

from __future__ import annotations

import re
from functools import lru_cache

RGB = tuple[int, int, int]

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

# The colour words an object can be named by, with the RGB the renderer paints (and
# perception and the oracle compare a segment's colour with).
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

_ON_OFF = STATE_PAIRS["power"]
_OPEN_CLOSED = STATE_PAIRS["open"]

# The room types each piece of furniture stands in (table order: the generator's order).
FURNITURE_ROOMS: dict[str, tuple[str, ...]] = {
    "sofa": ("living room",),
    "armchair": ("living room",),
    "coffee table": ("living room",),
    "tv stand": ("living room", "bedroom"),
    "bookshelf": ("living room", "office"),
    "floor lamp": ("living room", "office"),
    "side table": ("living room",),
    "kitchen counter": ("kitchen",),
    "fridge": ("kitchen",),
    "stove": ("kitchen",),
    "kitchen table": ("kitchen",),
    "bed": ("bedroom",),
    "nightstand": ("bedroom",),
    "wardrobe": ("bedroom",),
    "dresser": ("bedroom",),
    "toilet": ("bathroom",),
    "bathtub": ("bathroom",),
    "bathroom sink": ("bathroom",),
    "towel rack": ("bathroom",),
    "shoe rack": ("hallway",),
    "coat rack": ("hallway",),
    "console table": ("hallway",),
    "dining table": ("dining room",),
    "dining chair": ("dining room",),
    "sideboard": ("dining room",),
    "desk": ("office", "bedroom"),
    "office chair": ("office",),
    "filing cabinet": ("office",),
    "washing machine": ("laundry",),
    "dryer": ("laundry",),
    "laundry shelf": ("laundry",),
    "ironing board": ("laundry",),
    "potted plant": ("living room", "hallway", "office"),
}

# The furniture each small object is placed on (or beside).
SMALL_OBJECT_HOSTS: dict[str, tuple[str, ...]] = {
    "pillow": ("bed", "sofa"),
    "cushion": ("sofa", "armchair", "bed"),
    "blanket": ("bed", "sofa"),
    "tv": ("tv stand",),
    "remote": ("coffee table", "sofa", "tv stand"),
    "book": ("bookshelf", "coffee table", "nightstand", "desk"),
    "vase": ("coffee table", "sideboard", "console table", "dining table"),
    "table lamp": ("nightstand", "side table", "dresser"),
    "alarm clock": ("nightstand",),
    "microwave": ("kitchen counter",),
    "kettle": ("kitchen counter", "stove"),
    "toaster": ("kitchen counter",),
    "cutting board": ("kitchen counter",),
    "fruit bowl": ("kitchen counter", "kitchen table", "dining table"),
    "pot": ("stove",),
    "plate": ("dining table", "kitchen table"),
    "fork": ("dining table",),
    "knife": ("dining table", "kitchen counter"),
    "spoon": ("dining table",),
    "napkin": ("dining table",),
    "cup": ("dining table", "kitchen counter", "desk", "coffee table"),
    "candle": ("dining table", "sideboard"),
    "towel": ("towel rack", "bathtub"),
    "bath mat": ("bathtub", "bathroom sink"),
    "toothbrush": ("bathroom sink",),
    "soap": ("bathroom sink", "bathtub"),
    "toilet paper": ("toilet",),
    "shoes": ("shoe rack",),
    "umbrella": ("coat rack", "shoe rack"),
    "keys": ("console table",),
    "laptop": ("desk", "coffee table", "bed"),
    "monitor": ("desk",),
    "keyboard": ("desk",),
    "desk lamp": ("desk",),
    "pen": ("desk",),
    "detergent": ("washing machine", "laundry shelf"),
    "laundry basket": ("washing machine", "dryer"),
    "clothes": ("ironing board", "bed", "dryer"),
    "plant pot": ("sideboard", "desk", "console table"),
}

# The states a category takes (one of the pairs of STATE_PAIRS); other categories take none.
CATEGORY_STATES: dict[str, tuple[str, str]] = {
    "door": _OPEN_CLOSED,
    "floor lamp": _ON_OFF,
    "fridge": _OPEN_CLOSED,
    "stove": _ON_OFF,
    "wardrobe": _OPEN_CLOSED,
    "filing cabinet": _OPEN_CLOSED,
    "washing machine": _OPEN_CLOSED,
    "dryer": _OPEN_CLOSED,
    "tv": _ON_OFF,
    "table lamp": _ON_OFF,
    "microwave": _OPEN_CLOSED,
    "laptop": _ON_OFF,
    "monitor": _ON_OFF,
    "desk lamp": _ON_OFF,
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
        name in FURNITURE_ROOMS
        or name in SMALL_OBJECT_HOSTS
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
        if cat in FURNITURE_ROOMS:
            rooms.update(FURNITURE_ROOMS[cat])
        elif cat in SMALL_OBJECT_HOSTS:
            for host in SMALL_OBJECT_HOSTS[cat]:
                if host in FURNITURE_ROOMS:
                    rooms.update(FURNITURE_ROOMS[host])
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
        if cat in SMALL_OBJECT_HOSTS:
            hosts.update(SMALL_OBJECT_HOSTS[cat])
    return frozenset(hosts)


def states_of(name: str) -> tuple[str, ...]:
    """The state values a category can take ((), ("on", "off") or ("open", "closed"))."""
    return CATEGORY_STATES.get(canonical_category(name), ())


def all_categories() -> tuple[str, ...]:
    """Every placeable object category (furniture then small objects)."""
    return (*FURNITURE_ROOMS, *SMALL_OBJECT_HOSTS)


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
