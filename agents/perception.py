"""Perception by the VLM (``agent.perception = "vlm"``): the paper's PERCEIVE prompt on the RGB
frame, its answer parsed into (object, colour) reports, each placed with depth and the
instance mask. docs/vlm.md states the rules; in short:

* **Parsing** (:func:`parse_reports`): one report per line (or per ``;``-separated part);
  list markers, numbering and articles are stripped; ``name, colour`` (also ``name:
  colour`` or ``name - colour``), ``colour name`` ("red sofa") and a lone name are read;
  a comma-separated line is read as ``name, colour`` pairs when every second part is a
  colour (colour words only, or one word naming no object), else as a list of objects.
  Names go through the household taxonomy
  (:func:`~commcp_runtime.household.canonical_category`: synonyms, plurals; the longest
  tail of the words the taxonomy knows, so "wooden chairs" is a chair). Structural
  names (wall, floor, door...) are dropped, as are names that are not 1–3 words of letters
  (unknown ones: of 3 letters or more);
  other names outside the taxonomy are **kept** (a real VLM says "potted plant"; the
  prompts can still name it). A colour is the first of the household's colour words in
  the colour part, else the part itself (at most 32 characters), else empty. Repeated
  (name, colour) reports are kept: two red chairs are two chairs.
* **Matching** (:func:`match_segments`): the segments are the instance mask's non-zero ids
  with at least 0.1 % of the image's pixels (the sim sensor's own threshold) and a depth.
  Every (report, segment) pair gets a cost: the Euclidean distance between the segment's
  mean RGB and the reported colour's RGB (household ``COLOURS``), or 1000 (beyond any
  RGB distance) for a colour that is not one of them; pairs are taken in increasing
  cost (ties: the larger segment, then report order, then the smaller id), each report
  and each segment at most once. Reports left without a segment are dropped.
* **Positioning**: a matched object stands at the mean of its segment's pixels
  back-projected with the depth, the camera intrinsics and the robot's camera pose, the
  same ones the agent maps with (:func:`commcp_runtime.geometry.backproject`).

The instance mask is the sim's instance segmentation, standing in for a class-agnostic
segmenter and tracker: it says *where* things are and keeps an instance's id across views,
never *what* they are. The resulting :class:`ObjectInfo` carries the reported category and
colour, the segment's id, centroid and pixel count, and no room and no state.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass

import numpy as np

from agents.vision import VisionModel
from commcp_runtime.config import RunConfig
from commcp_runtime.geometry import backproject
from commcp_runtime.household import COLOURS, canonical_category, is_structural, rooms_of_category
from commcp_runtime.schema import ObjectInfo, Observation

log = logging.getLogger("agent")

UNKNOWN_COLOUR_COST = 1000.0
PERCEIVE_TOKENS = 128
_MARKER = re.compile(r"^\s*(?:[-*•]+|\(?\d+[.)]|\d+\s*-)\s*")
_ARTICLE = re.compile(r"^(?:a|an|the|some|two|three)\s+")
_NAME = re.compile(r"[a-z]+(?: [a-z]+){0,2}")
_SHADES = frozenset({"light", "dark", "bright", "pale", "deep", "and", "or", "coloured", "colored", "gray"})


@dataclass(frozen=True)
class Report:
    """One object the VLM says it sees: its (canonical) name and its colour as said."""

    name: str
    colour: str


def _words(text: str) -> str:
    return re.sub(r"\s+", " ", re.sub(r"[^a-z ]", " ", text.lower())).strip()


def _colour(text: str) -> str:
    words = ["grey" if w == "gray" else w for w in _words(text).split()]
    known = [w for w in words if w in COLOURS]
    return known[0] if known else " ".join(words)[:32]


def _report(name_part: str, colour_part: str) -> Report | None:
    name = _ARTICLE.sub("", _words(name_part))
    words = name.split()
    colour = _colour(colour_part)
    while words and words[0] in COLOURS:  # "red sofa": the colour comes first
        colour = colour or words[0]
        words = words[1:]
    name = _category(words)
    if not _NAME.fullmatch(name) or is_structural(name):
        return None
    if not _is_object(name) and min(len(w) for w in name.split()) < 3:
        return None  # "qq": not a word
    return Report(name, colour)


def _is_object(name: str) -> bool:
    return bool(rooms_of_category(name)) or is_structural(name)


def _category(words: list[str]) -> str:
    """The taxonomy's name for the longest known tail of ``words`` ("wooden chairs" -> chair),
    else the words as they are."""
    for start in range(len(words)):
        tail = " ".join(words[start:])
        for cand in (tail, re.sub(r"ves$", "f", tail)):
            name = canonical_category(cand)
            if _is_object(name):
                return name
    return " ".join(words)


def _is_colour_text(part: str) -> bool:
    """Colour words only ("dark blue"), or one word that names no object ("navy")."""
    words = _words(part).split()
    if not words or len(words) > 3:
        return False
    if all(w in COLOURS or w in _SHADES for w in words):
        return True
    return len(words) == 1 and not _is_object(_category(words))


def _line_reports(line: str) -> list[Report | None]:
    for sep in (":", " - "):
        if sep in line and "," not in line:
            name, colour = line.split(sep, 1)
            return [_report(name, colour)]
    parts = [p for p in (p.strip() for p in line.split(",")) if p]
    if len(parts) % 2 == 0 and all(_is_colour_text(c) for c in parts[1::2]):
        return [_report(n, c) for n, c in zip(parts[0::2], parts[1::2], strict=True)]
    return [_report(p, "") for p in parts]


def parse_reports(text: str) -> list[Report]:
    """The objects and colours in a VLM's answer to PERCEIVE, in the order given."""
    out: list[Report] = []
    for raw in re.split(r"[\n;]", text):
        line = _MARKER.sub("", raw).strip().rstrip(".")
        if line:
            out += [r for r in _line_reports(line) if r is not None]
    return out


@dataclass(frozen=True)
class Segment:
    instance_id: int
    pixels: int
    mean_rgb: tuple[float, float, float]
    rows: np.ndarray
    cols: np.ndarray


def segments(rgb: np.ndarray, depth: np.ndarray, instance: np.ndarray, min_pixels: int) -> list[Segment]:
    """The mask's object segments (non-zero id, >= ``min_pixels``, some depth), by id."""
    out = []
    for iid in np.unique(instance):
        if iid == 0:
            continue
        rows, cols = np.nonzero((instance == iid) & (depth > 0))
        if len(rows) < min_pixels:
            continue
        mean = rgb[rows, cols].astype(np.float64).mean(axis=0)
        out.append(Segment(int(iid), len(rows), (float(mean[0]), float(mean[1]), float(mean[2])), rows, cols))
    return out


def colour_cost(colour: str, segment: Segment) -> float:
    rgb = COLOURS.get(colour)
    if rgb is None:
        return UNKNOWN_COLOUR_COST
    return float(np.sqrt(sum((a - b) ** 2 for a, b in zip(segment.mean_rgb, rgb, strict=True))))


def match_segments(reports: list[Report], segs: list[Segment]) -> list[tuple[Report, Segment]]:
    """Each report to at most one segment and back, cheapest colour distance first."""
    pairs = sorted(
        (
            (colour_cost(r.colour, s), -s.pixels, i, s.instance_id, i_s)
            for i, r in enumerate(reports)
            for i_s, s in enumerate(segs)
        )
    )
    used_r: set[int] = set()
    used_s: set[int] = set()
    matched: list[tuple[int, int]] = []
    for _cost, _px, i, _iid, i_s in pairs:
        if i not in used_r and i_s not in used_s:
            used_r.add(i)
            used_s.add(i_s)
            matched.append((i, i_s))
    return [(reports[i], segs[i_s]) for i, i_s in sorted(matched)]


def place(report: Report, segment: Segment, depth: np.ndarray, k: np.ndarray, c2w: np.ndarray) -> ObjectInfo:
    """The object at its segment's depth-backprojected centroid."""
    only = np.zeros_like(depth)
    only[segment.rows, segment.cols] = depth[segment.rows, segment.cols]
    x, y, z = backproject(only, k, c2w).mean(axis=0)
    return ObjectInfo(
        instance_id=segment.instance_id,
        category=report.name[:64],
        colour=report.colour[:32],
        position=(round(float(x), 3), round(float(y), 3), round(float(z), 3)),
        room="",
        state="",
        pixels=segment.pixels,
    )


def perceived_objects(text: str, obs: Observation, k: np.ndarray, c2w: np.ndarray) -> list[ObjectInfo]:
    """What the VLM's answer ``text`` says is in ``obs``, placed in the world, by instance id."""
    min_pixels = max(8, obs.depth.size // 1000)
    segs = segments(obs.rgb, obs.depth, obs.instance, min_pixels)
    placed = [place(r, s, obs.depth, k, c2w) for r, s in match_segments(parse_reports(text), segs)]
    return sorted(placed, key=lambda o: o.instance_id)


class Perceiver:
    """The objects a frame holds, by the VLM's PERCEIVE answer (:meth:`VisionModel.perceive`),
    parsed and placed on the frame's segments."""

    def __init__(self, vlm: VisionModel, max_new_tokens: int = PERCEIVE_TOKENS) -> None:
        self.vlm, self.max_new_tokens = vlm, max_new_tokens

    async def perceive(self, obs: Observation, k: np.ndarray, c2w: np.ndarray) -> list[ObjectInfo]:
        text = await self.vlm.perceive(obs.rgb, obs.sim_time, self.max_new_tokens)
        objects = perceived_objects(text, obs, k, c2w)
        log.info(
            "%s step %d perceives %s (VLM said %r)",
            obs.robot,
            obs.step,
            ", ".join(f"{o.colour} {o.category}".strip() for o in objects) or "nothing placeable",
            text[:200],
        )
        return objects


def needs_images(cfg: RunConfig) -> bool:
    """Whether a robot reads its frames' RGB and instance images: perception by a VLM, an
    image sent to a model, or a Rerun sink (depth and the visible list are always sent)."""
    models = (cfg.models.llm, cfg.models.vlm)
    return cfg.agent.perception == "vlm" or any(m.send_image for m in models) or cfg.rerun.mode != "off"
