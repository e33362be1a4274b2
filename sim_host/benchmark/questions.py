"""MM-EQA questions of the five types, generated from a scene's ground truth.

Every question is a :class:`~commcp_runtime.schema.GroundedQuestion` plus its correct letter,
kept apart (agents never see it). Choices are exactly the value strings the oracle VLM
derives from the visible evidence objects (docs/architecture.md, "The world"; compared case-insensitively):

=============== ====================================== ==================================
qtype           choices                                oracle value from evidence
=============== ====================================== ==================================
location        4 room names of the scene (``room``)   the evidence object's room
identification  4 colour names                         the evidence object's colour
counting        4 consecutive counts, ascending        number of visible evidence objects
existence       ``("Yes", "No")``                      yes: a visible object of a target
                                                       category in ``room``; no: the
                                                       evidence furniture seen, no match
state           the category's state pair, in          the evidence object's state
                :data:`household.STATE_PAIRS` order:
                ``("on", "off")`` or
                ``("open", "closed")``
=============== ====================================== ==================================

State questions read "Is the tv in the living room on or off?" with the two state words
as the choices, so the oracle maps its state value like any other value (no Yes/No
translation is needed and the question needs no extra field).

Subjects are named so that exactly one object fits (:mod:`sim_host.benchmark.phrases`).
Distractors: other real rooms of the scene (rooms where the category plausibly occurs
first), colours of the same category elsewhere in the scene then the category's palette
then any colour, counts around the truth; existence-no asks a category plausible for the
room's type that the room lacks, with the room's 2–4 largest furniture as evidence.

Order and owners: the types are cycled in a per-scene random permutation, so question
``i`` has type ``perm[i % 5]``; owner of question ``i`` is ``f"r{i // 3}"`` — any prefix
of ``3 n`` questions gives ``n`` robots three questions of three different types. The
sim may reassign owners (``dataclasses.replace``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from commcp_runtime import household as hh
from commcp_runtime.errors import CommCPError
from commcp_runtime.schema import GroundedQuestion
from commcp_runtime.schema.messages import LETTERS, QUESTION_TYPES
from sim_host.benchmark.phrases import plural, room_phrase, subject_phrase, there_is
from sim_host.world.furniture import FURNITURE, SMALL_OBJECTS
from sim_host.world.model import Scene, SceneObject

QUESTIONS_PER_SCENE = 12
ATTRIBUTE_OF = dict(zip(QUESTION_TYPES, ("room", "colour", "count", "exists", "state"), strict=True))
# Mass nouns and sets: "how many" reads badly for them.
NOT_COUNTED = frozenset({"clothes", "toilet paper", "detergent", "soap", "keys", "shoes"})
YES_NO = ("Yes", "No")
Question = tuple[GroundedQuestion, str]


@dataclass(frozen=True)
class Draft:
    """A question before its id and owner: choices final, ``answer`` an index into them."""

    qtype: str
    text: str
    choices: tuple[str, ...]
    answer: int
    target_categories: tuple[str, ...]
    evidence_ids: tuple[int, ...]
    room: str = ""


def _ordered(groups: list[list[str]], rng: np.random.Generator, exclude: str) -> list[str]:
    """Each group shuffled, concatenated, duplicates and ``exclude`` dropped."""
    out: list[str] = []
    for group in groups:
        for value in (group[i] for i in rng.permutation(len(group))):
            if value != exclude and value not in out:
                out.append(value)
    return out


def _four(truth: str, others: list[str], rng: np.random.Generator) -> tuple[tuple[str, ...], int]:
    """The truth and the first three distractors, shuffled."""
    options = [truth, *others[:3]]
    perm = rng.permutation(4)
    choices = tuple(options[i] for i in perm)
    return choices, int(np.flatnonzero(perm == 0)[0])


def _location(scene: Scene, rng: np.random.Generator) -> list[Draft]:
    if len(scene.rooms) < 4:
        return []
    drafts = []
    for obj in scene.objects:
        phrase = subject_phrase(scene, obj, scene.objects, allow_colour=True)
        if not obj.host or phrase is None or " " + obj.colour + " " not in f" {phrase} ":
            continue  # small objects, named by colour: "the red cushion"
        usual = hh.rooms_of_category(obj.category)
        likely = [r.name for r in scene.rooms if r.room_type in usual]
        rest = [r.name for r in scene.rooms if r.room_type not in usual]
        choices, answer = _four(obj.room, _ordered([likely, rest], rng, obj.room), rng)
        drafts.append(
            Draft("location", f"Where is the {phrase}?", choices, answer, (obj.category,), (obj.instance_id,))
        )
    return drafts


def _palette(category: str) -> list[str]:
    spec = FURNITURE.get(category) or SMALL_OBJECTS.get(category)
    return list(spec.colours) if spec else []


def _identification(scene: Scene, rng: np.random.Generator) -> list[Draft]:
    drafts = []
    for obj in scene.objects:
        palette = _palette(obj.category)
        if len(palette) < 2:
            continue  # a white toilet: nothing to ask
        in_room = [o for o in scene.objects if o.room == obj.room]
        phrase = subject_phrase(scene, obj, in_room, allow_colour=False)
        if phrase is None:
            continue
        elsewhere = [o.colour for o in scene.objects if o.category == obj.category]
        others = _ordered([elsewhere, palette, list(hh.COLOURS)], rng, obj.colour)
        choices, answer = _four(obj.colour, others, rng)
        text = f"What colour is the {phrase} in {room_phrase(obj.room)}?"
        drafts.append(Draft("identification", text, choices, answer, (obj.category,), (obj.instance_id,)))
    return drafts


def _counting(scene: Scene, rng: np.random.Generator) -> list[Draft]:
    groups: dict[tuple[str, str], list[int]] = {}
    for obj in scene.objects:
        if obj.category not in NOT_COUNTED:
            groups.setdefault((obj.room, obj.category), []).append(obj.instance_id)
    drafts = []
    for (room, category), ids in groups.items():
        n = len(ids)
        start = int(rng.integers(max(0, n - 3), n + 1))
        choices = tuple(str(v) for v in range(start, start + 4))
        text = f"How many {plural(category)} are there in {room_phrase(room)}?"
        drafts.append(Draft("counting", text, choices, n - start, (category,), tuple(ids), room))
    drafts = [drafts[i] for i in rng.permutation(len(drafts))]
    # Counts of two or more first: "how many wardrobes" with one wardrobe is dull.
    return sorted(drafts, key=lambda d: len(d.evidence_ids) < 2)


def _large_furniture(scene: Scene, room: str) -> list[SceneObject]:
    furniture = [o for o in scene.objects if o.room == room and not o.host and o.category in FURNITURE]
    return sorted(furniture, key=lambda o: (-o.size[0] * o.size[1], o.instance_id))[:4]


def _existence(scene: Scene, rng: np.random.Generator) -> list[Draft]:
    yes: list[Draft] = []
    no: list[Draft] = []
    for room in scene.rooms:
        present = {o.category for o in scene.objects if o.room == room.name}
        for category in sorted(present):
            ids = tuple(o.instance_id for o in scene.objects if o.room == room.name and o.category == category)
            yes.append(_exists_draft(category, room.name, 0, ids))
        evidence = tuple(o.instance_id for o in _large_furniture(scene, room.name))
        if len(evidence) < 2:
            continue
        for category in hh.all_categories():
            if category not in present and room.room_type in hh.rooms_of_category(category):
                no.append(_exists_draft(category, room.name, 1, evidence))
    yes = [yes[i] for i in rng.permutation(len(yes))]
    no = [no[i] for i in rng.permutation(len(no))]
    pairs = [d for pair in zip(yes, no, strict=False) for d in pair]
    return [*pairs, *yes[len(pairs) // 2 :], *no[len(pairs) // 2 :]]


def _exists_draft(category: str, room: str, answer: int, evidence: tuple[int, ...]) -> Draft:
    text = f"{there_is(category)} in {room_phrase(room)}?"
    return Draft("existence", text, YES_NO, answer, (category,), evidence, room)


def _state(scene: Scene, rng: np.random.Generator) -> list[Draft]:
    drafts = []
    for obj in scene.objects:
        pair = next((p for p in hh.STATE_PAIRS.values() if obj.state in p), None)
        if not obj.state or pair is None:
            continue
        in_room = [o for o in scene.objects if o.room == obj.room]
        phrase = subject_phrase(scene, obj, in_room, allow_colour=True)
        if phrase is None:
            continue
        text = f"Is the {phrase} in {room_phrase(obj.room)} {pair[0]} or {pair[1]}?"
        drafts.append(Draft("state", text, pair, pair.index(obj.state), (obj.category,), (obj.instance_id,)))
    return drafts


_BUILDERS: dict[str, Callable[[Scene, np.random.Generator], list[Draft]]] = {
    "location": _location,
    "identification": _identification,
    "counting": _counting,
    "existence": _existence,
    "state": _state,
}
_SHUFFLED = frozenset({"location", "identification", "state"})


def _pools(scene: Scene, rng: np.random.Generator) -> dict[str, list[Draft]]:
    pools = {}
    for qtype, build in _BUILDERS.items():
        drafts = build(scene, rng)
        if qtype in _SHUFFLED:  # counting and existence order themselves
            drafts = [drafts[i] for i in rng.permutation(len(drafts))]
        pools[qtype] = drafts
    return pools


def _pick(pools: dict[str, list[Draft]], order: list[str], count: int) -> list[Draft]:
    """Cycle through ``order``; never the same text or the same single subject twice."""
    picked: list[Draft] = []
    texts: set[str] = set()
    subjects: set[int] = set()
    while len(picked) < count and any(pools.values()):
        for qtype in order:
            pool = pools[qtype]
            while pool:
                draft = pool.pop(0)
                single = draft.evidence_ids[0] if len(draft.evidence_ids) == 1 else 0
                if draft.text in texts or single in subjects:
                    continue
                picked.append(draft)
                texts.add(draft.text)
                if single:
                    subjects.add(single)
                break
            if len(picked) == count:
                break
    return picked


class TooFewQuestions(CommCPError):
    """The scene cannot be asked ``wanted`` distinct questions; ``available`` it can."""

    def __init__(self, scene_id: str, available: int, wanted: int) -> None:
        super().__init__(f"scene {scene_id}: only {available} distinct questions can be asked, {wanted} wanted")
        self.available, self.wanted = available, wanted


def generate_questions(scene: Scene, rng: np.random.Generator, count: int = QUESTIONS_PER_SCENE) -> list[Question]:
    """``count`` questions about ``scene`` with their correct letters (see module doc).

    Picking is greedy, so the first ``k`` questions are the same for every ``count >= k``."""
    pools = _pools(scene, rng)
    order = [QUESTION_TYPES[i] for i in rng.permutation(len(QUESTION_TYPES))]
    drafts = _pick(pools, order, count)
    if len(drafts) < count:
        raise TooFewQuestions(scene.scene_id, len(drafts), count)
    return [_finish(scene, i, d) for i, d in enumerate(drafts)]


def _finish(scene: Scene, index: int, draft: Draft) -> Question:
    spec = GroundedQuestion(
        qid=f"{scene.scene_id}-q{index:02d}",
        owner=f"r{index // 3}",
        qtype=draft.qtype,
        text=draft.text,
        choices=draft.choices,
        target_categories=draft.target_categories,
        evidence_ids=draft.evidence_ids,
        attribute=ATTRIBUTE_OF[draft.qtype],
        room=draft.room,
    )
    return spec, LETTERS[draft.answer]
