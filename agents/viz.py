"""What one agent logs to Rerun each step (entity tree in docs/rerun.md).

On the event loop only cheap snapshots are taken (copies of the grids, references to the
observation's fresh images); building archetypes and logging happen on the sink's thread.
With ``rerun.mode = off`` every call returns at once and rerun is never imported.
"""

from __future__ import annotations

import atexit
import logging
import math
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from agents.agent import AgentBrain, Outgoing
from agents.exploration import Decision
from commcp_runtime.config import RunConfig
from commcp_runtime.grid import GridSpec
from commcp_runtime.schema import CalibratedMessage, Envelope, Observation, Request, SharedAnswer
from commcp_runtime.viz import Sink, open_sink, paths

if TYPE_CHECKING:
    import rerun as rr
    from rerun import GridMap, RecordingStream
    from rerun.components import Colormap

log = logging.getLogger("viz")
MAP_Z = -0.02
MARK_Z = 0.15
LABEL_GAP = (1.6, 0.5)  # metres (x, y) a detection label keeps from another
LABEL_WEIGHT = 0.1  # frontiers below this sampling weight get no label (less clutter)
SENT, RECEIVED = (255, 150, 40), (60, 200, 255)
JPEG_QUALITY = 80
DECIMATE = 2  # depth and instance images: every 2nd pixel of each row and column
# Detections coloured by category (a stable hash into a colour-blind-safe palette).
PALETTE = ((0, 114, 178), (230, 159, 0), (0, 158, 115), (204, 121, 167), (86, 180, 233), (213, 94, 0), (240, 228, 66))
Detection = tuple[str, tuple[float, float, float]]  # category, position where it was detected


def category_colour(category: str) -> tuple[int, int, int]:
    return PALETTE[zlib.crc32(category.encode()) % len(PALETTE)]


@dataclass(frozen=True)
class MapSnapshot:
    """Copies of one agent's map state at one step."""

    spec: GridSpec
    explored: NDArray[np.bool_]
    occupied: NDArray[np.bool_]
    values: NDArray[np.float64] | None
    frontiers: list[tuple[float, float]]
    weights: list[float]
    goal: tuple[float, float] | None
    pose: tuple[float, float, float]
    path: list[tuple[float, float]]

    detections: tuple[Detection, ...] = ()

    def log(self, rec: RecordingStream, rid: str) -> None:
        import rerun as rr

        rec.log(
            paths.robot(rid, "map/grid"),
            grid_map(self.spec, occupancy(self.explored, self.occupied), rr.components.Colormap.RvizMap),
        )
        if self.values is not None:
            rec.log(
                paths.robot(rid, "values"),
                grid_map(self.spec, value_image(self.values), rr.components.Colormap.Viridis),
            )
        rec.log(paths.robot(rid, "map/detections"), detections_points(self.detections))
        rec.log(
            paths.robot(rid, "map/frontiers"),
            rr.Points3D(
                [(x, y, MARK_Z) for x, y in self.frontiers],
                radii=[0.1 + 0.4 * w for w in self.weights],
                labels=[f"{w:.2f}" if w >= LABEL_WEIGHT else "" for w in self.weights],
                colors=(255, 210, 0),
            ),
        )
        goal = [(*self.goal, MARK_Z)] if self.goal else []
        rec.log(paths.robot(rid, "map/goal"), rr.Points3D(goal, radii=0.15, colors=(255, 60, 60)))
        log_track(rec, rid, self.pose, self.path)


def log_track(
    rec: RecordingStream, rid: str, pose: tuple[float, float, float], path: list[tuple[float, float]]
) -> None:
    """The robot's pose arrow and its path so far: a few hundred bytes, logged every step."""
    import rerun as rr

    x, y, yaw = pose
    rec.log(
        paths.robot(rid, "map/pose"),
        rr.Arrows3D(
            origins=[(x, y, MARK_Z)],
            vectors=[(0.8 * np.cos(yaw), 0.8 * np.sin(yaw), 0.0)],
            radii=0.08,
            labels=[rid],
            colors=(255, 255, 255),
        ),
    )
    rec.log(
        paths.robot(rid, "map/path"),
        rr.LineStrips3D([[(px, py, MARK_Z) for px, py in path]], radii=0.04, colors=(255, 120, 200)),
    )


def detections_points(detections: tuple[Detection, ...]) -> rr.Points3D:
    """What the robot knows of the objects: each detected instance as its category at the
    position it was detected (not the ground-truth box, size or colour)."""
    import rerun as rr

    return rr.Points3D(
        [(x, y, MARK_Z) for _, (x, y, _z) in detections],
        radii=0.12,
        colors=[category_colour(c) for c, _ in detections],
        labels=spaced_labels(detections),
        show_labels=True,
    )


def spaced_labels(detections: tuple[Detection, ...], gap: tuple[float, float] = LABEL_GAP) -> list[str]:
    """Category labels, but none whose box (``gap`` = width, height in metres, the size a
    label takes in a top-down map of a house) overlaps one already placed: objects cluster
    on furniture and their labels would overlap. Unlabelled points keep their category's
    colour."""
    placed: list[tuple[float, float]] = []
    labels = []
    for category, (x, y, _z) in detections:
        free = all(abs(x - px) >= gap[0] or abs(y - py) >= gap[1] for px, py in placed)
        labels.append(category if free else "")
        if free:
            placed.append((x, y))
    return labels


def occupancy(explored: NDArray[np.bool_], occupied: NDArray[np.bool_]) -> NDArray[np.uint8]:
    """ROS occupancy convention for the RvizMap colormap: 0 free, 100 occupied, 255 unknown."""
    out = np.full(explored.shape, 255, dtype=np.uint8)
    out[explored] = 0
    out[occupied] = 100
    return out


def value_image(values: NDArray[np.float64]) -> NDArray[np.uint8]:
    top = float(values.max()) if values.size else 0.0
    scaled = values / top if top > 1e-9 else np.zeros_like(values)
    return np.asarray(np.clip(scaled * 255.0, 0, 255), dtype=np.uint8)


def gridmap_rows(cells: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """A grid indexed [ix, iy] in GridMap data order: Rerun draws the first row at the top
    (the largest y) and places ``translation`` at the lower-left corner, so row ``r`` is
    ``iy = ny - 1 - r`` (north first) and column ``c`` is ``ix`` (see docs/rerun.md,
    "Orientation")."""
    return np.ascontiguousarray(cells.T[::-1])


def grid_map(spec: GridSpec, cells: NDArray[np.uint8], colormap: Colormap) -> GridMap:
    """A grid indexed [ix, iy] as a GridMap whose lower-left corner is the grid origin."""
    import rerun as rr

    rows = gridmap_rows(cells)
    fmt = rr.components.ImageFormat(width=spec.nx, height=spec.ny, color_model="L", channel_datatype="U8")
    return rr.GridMap(
        data=rows.tobytes(),
        format=fmt,
        cell_size=spec.cell,
        translation=[spec.x0, spec.y0, MAP_Z],
        colormap=colormap,
    )


def log_camera(rec: RecordingStream, rid: str, obs: Observation) -> None:
    """RGB as JPEG (a 320x240 frame about 15 kB instead of 230 kB raw), depth in metres as
    float16 and instance ids, both at every ``DECIMATE``-th pixel of each row and column."""
    import rerun as rr

    rec.log(paths.robot(rid, "camera/rgb"), rr.Image(obs.rgb).compress(jpeg_quality=JPEG_QUALITY))
    depth = obs.depth[::DECIMATE, ::DECIMATE]
    rec.log(paths.robot(rid, "camera/depth"), rr.DepthImage(depth.astype(np.float16), meter=1.0))
    ids = obs.instance[::DECIMATE, ::DECIMATE]
    seg = ids.astype(np.uint16) if ids.size == 0 or (ids.min() >= 0 and ids.max() < 65536) else ids.astype(np.uint32)
    rec.log(paths.robot(rid, "camera/instance"), rr.SegmentationImage(seg))


def snapshot(
    brain: AgentBrain,
    obs: Observation,
    decision: Decision | None,
    path: list[tuple[float, float]],
) -> MapSnapshot:
    ex = brain.explorer
    still = [q.qid for q in brain.book.own_open()]
    # With no open own question the value map is all zero: not logged, the last one stays.
    values = ex.values.final(still) if brain.method.semantic_values and still else None
    choice = decision.choice if decision else None
    weights = [float(p) for p in choice.probabilities] if choice is not None else [0.0] * len(ex.frontiers)
    goal = decision.goal if decision and decision.kind == "frontier" else None
    return MapSnapshot(
        ex.spec,
        ex.grids.explored.copy(),
        ex.grids.occupied.copy(),
        values,
        [f.xy for f in ex.frontiers],
        weights,
        goal,
        obs.pose,
        list(path),
        tuple((o.category, o.position) for _, o in sorted(brain.detections.best.items())),
    )


def describe(pub: Envelope, me: str, sent: bool) -> tuple[str, tuple[float, float] | None] | None:
    """A text-log line for a publication (and the map position it speaks of), or None."""
    arrow = "->" if sent else "<-"
    if isinstance(pub, CalibratedMessage) and (sent or pub.recipient == me):
        other = pub.recipient if sent else pub.sender
        return f"{me} {arrow} {other} [{pub.qid}] message: {pub.text}", pub.position
    if isinstance(pub, SharedAnswer) and (sent or pub.owner == me):
        other = pub.owner if sent else pub.sender
        return f"{me} {arrow} {other} [{pub.qid}] answer {pub.letter} (confidence {pub.confidence:.2f})", None
    if isinstance(pub, Request) and (sent or pub.sender != me):
        verb = "withdraws" if pub.withdrawn else "asks"
        who = me if sent else pub.sender
        return f"{who} {verb} [{pub.qid}] {pub.question}", None
    return None


def latest_label(labels: list[str]) -> list[str]:
    """Only the newest message mark keeps its label (``rA -> rB``): marks pile up at the
    same few places, and one label per mark would overlap; every message is in the comm log."""
    return [""] * (len(labels) - 1) + labels[-1:]


@dataclass
class _Marks:
    """Map positions of the messages this robot sent or received (all kept, logged together)."""

    xy: list[tuple[float, float]]
    labels: list[str]
    colors: list[tuple[int, int, int]]


class AgentViz:
    """Owned by an agent process: one call per step and per publication batch."""

    def __init__(
        self, cfg: RunConfig, rid: str, sink: Sink | None = None, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.rid, self.clock = rid, clock
        self.sink = sink if sink is not None else open_sink(cfg.rerun, cfg.run, rid)
        self.path: list[tuple[float, float]] = []
        self.marks = _Marks([], [], [])
        self.status: tuple[tuple[str, ...], tuple[str, ...]] | None = None
        self.steps, self.spent_s = 0, 0.0
        live = cfg.rerun.mode in ("serve", "connect")
        self.camera_pace = Pacer(cfg.rerun.camera_hz if live else 0.0)
        self.map_pace = Pacer(cfg.rerun.map_hz if live else 0.0)
        self.pending: tuple[Observation, AgentBrain, Decision | None] | None = None
        if self.sink.enabled:
            atexit.register(self.report)

    def step(self, obs: Observation, brain: AgentBrain, decision: Decision | None) -> None:
        """After a decision: pose and path every step; camera, map, frontiers and goal (live,
        each at its bounded rate; a step left out is sent at exit if it was the last); status changes."""
        if not self.sink.enabled:
            return
        start = time.perf_counter()
        self.path.append((obs.pose[0], obs.pose[1]))
        now = self.clock()
        camera, maps = self.camera_pace.due(now), self.map_pace.due(now)
        self._submit(obs, brain, decision, camera, maps)
        self.pending = None if camera and maps else (obs, brain, decision)
        self._status(brain, obs)
        self.steps += 1
        self.spent_s += time.perf_counter() - start

    def _submit(self, obs: Observation, brain: AgentBrain, decision: Decision | None, camera: bool, maps: bool) -> None:
        snap = snapshot(brain, obs, decision, self.path) if maps else None
        track = None if snap is not None else (obs.pose, list(self.path))
        self.sink.submit(
            lambda rec: _step_job(rec, self.rid, obs if camera else None, snap, track), obs.sim_time, obs.step
        )

    def _status(self, brain: AgentBrain, obs: Observation) -> None:
        answered = tuple(sorted(q for q in brain.book.accepted if brain.book.questions[q].owner == self.rid))
        still = tuple(q.qid for q in brain.book.own_open())
        if (answered, still) == self.status:
            return
        self.status = (answered, still)
        text = f"{self.rid} step {obs.step}: answered {list(answered) or '-'}, open {list(still) or '-'}"
        self.sink.submit(lambda rec: _text(rec, paths.robot(self.rid, "status"), text), obs.sim_time, obs.step)

    def sent(self, out: Outgoing, obs: Observation) -> None:
        if self.sink.enabled:
            self._publications([*out.charged, *out.free], obs, sent=True)

    def received(self, pubs: list[Envelope], obs: Observation) -> None:
        self._publications(pubs, obs, sent=False)

    def _publications(self, pubs: list[Envelope], obs: Observation, sent: bool) -> None:
        if not self.sink.enabled or not pubs:
            return
        start = time.perf_counter()
        lines = [d for d in (describe(p, self.rid, sent) for p in pubs) if d is not None]
        for text, xy in lines:
            if xy is not None:
                self.marks.xy.append(xy)
                self.marks.labels.append(text.split(" [", 1)[0])
                self.marks.colors.append(SENT if sent else RECEIVED)
        if lines:
            marks = _Marks(list(self.marks.xy), list(self.marks.labels), list(self.marks.colors))
            texts = [text for text, _ in lines]
            self.sink.submit(lambda rec: _comm(rec, self.rid, texts, marks), obs.sim_time, obs.step)
        self.spent_s += time.perf_counter() - start

    def report(self) -> None:
        """At exit (before the sink drains): the last step if it was left out, then the cost."""
        if self.pending is not None:
            self._submit(*self.pending, camera=True, maps=True)
            self.pending = None
        if self.steps:
            log.info(
                "rerun: %s logged %d steps, %.2f ms per step on the event loop",
                self.rid,
                self.steps,
                1000 * self.spent_s / self.steps,
            )

    def close(self) -> None:
        self.sink.close()


Track = tuple[tuple[float, float, float], list[tuple[float, float]]]  # pose, path


def _step_job(
    rec: RecordingStream, rid: str, obs: Observation | None, snap: MapSnapshot | None, track: Track | None
) -> None:
    """Camera and maps when their caps let them through; the track (pose, path) otherwise,
    so that the robot moves and the timeline follows every step."""
    if obs is not None:
        log_camera(rec, rid, obs)
    if snap is not None:
        snap.log(rec, rid)
    elif track is not None:
        log_track(rec, rid, *track)


class Pacer:
    """At most ``hz`` events per wall second (``hz`` = 0: every one)."""

    def __init__(self, hz: float) -> None:
        self.interval = 1.0 / hz if hz > 0 else 0.0
        self.last = -math.inf

    def due(self, now: float) -> bool:
        if now - self.last < self.interval:
            return False
        self.last = now
        return True


def _text(rec: RecordingStream, path: str, text: str) -> None:
    import rerun as rr

    rec.log(path, rr.TextLog(text, level="INFO"))


def _comm(rec: RecordingStream, rid: str, texts: list[str], marks: _Marks) -> None:
    import rerun as rr

    for text in texts:
        rec.log(paths.robot(rid, "comm"), rr.TextLog(text, level="INFO"))
    if marks.xy:
        rec.log(
            paths.robot(rid, "map/messages"),
            rr.Points3D(
                [(x, y, MARK_Z) for x, y in marks.xy],
                radii=0.2,
                colors=marks.colors,
                labels=latest_label(marks.labels),
                show_labels=True,
            ),
        )
