"""What the sim host logs to Rerun: the floor plan, the ground-truth objects, the questions'
state (open, answered by whom, and at the end correct or not). See docs/rerun.md."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from commcp_runtime.config import RunConfig
from commcp_runtime.schema import EpisodeResult, QuestionSpec
from commcp_runtime.viz import Sink, open_sink, paths
from commcp_runtime.viz import blueprint as viz_blueprint
from sim_host.episode import Episode
from sim_host.sources import WorldModel
from sim_host.triangles import Triangles
from sim_host.world.model import Scene

if TYPE_CHECKING:
    from rerun import RecordingStream

WALL_Z = 0.05
ROOM_Z = 0.02


def _xyz(xy: tuple[float, float], z: float) -> tuple[float, float, float]:
    return (xy[0], xy[1], z)


def log_scene(rec: RecordingStream, scene: Scene) -> None:
    import rerun as rr

    rooms = [[_xyz(p, ROOM_Z) for p in (*r.polygon, r.polygon[0])] for r in scene.rooms]
    rec.log(
        paths.ROOMS,
        rr.LineStrips3D(
            rooms, labels=[r.name for r in scene.rooms], colors=(90, 140, 200), radii=0.02, show_labels=True
        ),
        static=True,
    )
    walls = [[_xyz(a, WALL_Z), _xyz(b, WALL_Z)] for w in scene.walls for a, b in w.solid_pieces()]
    rec.log(paths.WALLS, rr.LineStrips3D(walls, colors=(230, 230, 230), radii=0.05), static=True)
    if scene.doors:
        rec.log(
            paths.DOORS,
            rr.Points3D([_xyz(d.center, WALL_Z) for d in scene.doors], colors=(120, 220, 120), radii=0.08),
            static=True,
        )
    objs = scene.objects
    if objs:
        rec.log(
            paths.GROUND_TRUTH,
            rr.Boxes3D(
                centers=[o.position for o in objs],
                half_sizes=[tuple(s / 2 for s in o.size) for o in objs],
                rotation_axis_angles=[rr.RotationAxisAngle(axis=(0, 0, 1), radians=o.yaw) for o in objs],
                colors=[o.rgb for o in objs],
                labels=[f"{o.colour} {o.category} #{o.instance_id}" for o in objs],
                show_labels=False,
            ),
            static=True,
        )


def question_table(questions: list[QuestionSpec], state: dict[str, str]) -> str:
    """A narrow table (id, owner, type, state) that fits the side panel, then each
    question's text as a list item (list items wrap; table cells do not)."""
    rows = ["| q | owner | type | state |", "|---|---|---|---|"]
    rows += [f"| {q.qid} | {q.owner} | {q.qtype} | {state.get(q.qid, 'open')} |" for q in questions]
    rows += ["", *(f"* **{q.qid}** {q.text}" for q in questions)]
    return "\n".join(rows)


def log_mesh(rec: RecordingStream, mesh: Triangles) -> None:
    """A mesh world's triangles with their colours (each face its own three vertices, since
    Rerun colours vertices and the world colours faces)."""
    import rerun as rr

    positions = mesh.vertices[mesh.triangles.reshape(-1)]
    colours = np.repeat(mesh.rgb, 3, axis=0)
    indices = np.arange(len(positions), dtype=np.uint32).reshape(-1, 3)
    rec.log(
        paths.MESH,
        rr.Mesh3D(vertex_positions=positions, triangle_indices=indices, vertex_colors=colours),
        static=True,
    )


class SimViz:
    """Owned by the sim host; every method only queues work for the sink's thread."""

    def __init__(
        self,
        cfg: RunConfig,
        world: WorldModel,
        robots: list[str],
        questions: list[QuestionSpec],
        sink: Sink | None = None,
    ) -> None:
        scene = world.scene
        bounds = scene.bounds
        self.sink = (
            sink
            if sink is not None
            else open_sink(cfg.rerun, cfg.run, "sim", lambda: viz_blueprint.build(robots, bounds))
        )
        self.questions = questions
        self.state: dict[str, str] = {}
        if self.sink.enabled:
            self.sink.submit(lambda rec: log_scene(rec, scene))
            if world.source == "mesh":  # box worlds are their boxes, logged by log_scene
                self.sink.submit(lambda rec: log_mesh(rec, world.mesh))
            self.sink.submit(self._open_questions, t=0.0)

    def _open_questions(self, rec: RecordingStream) -> None:
        import rerun as rr

        for q in self.questions:
            rec.log(paths.question(q.qid), rr.TextLog(f"{q.qid} ({q.owner}, {q.qtype}) open: {q.text}", level="INFO"))
        self._table(rec, dict(self.state))

    def _table(self, rec: RecordingStream, state: dict[str, str]) -> None:
        import rerun as rr

        rec.log(
            paths.QUESTION_TABLE,
            rr.TextDocument(question_table(self.questions, state), media_type=rr.MediaType.MARKDOWN),
        )

    def answers(self, episode: Episode, rid: str, t: float, step: int) -> None:
        """After the sim committed ``rid``'s answers: log the questions newly answered."""
        if not self.sink.enabled:
            return
        new = {qid: a for qid, a in episode.answers.items() if qid not in self.state}
        if not new:
            return
        lines = []
        for qid, a in new.items():
            how = "forced at T_max" if a.forced else f"confidence {a.confidence:.2f}"
            self.state[qid] = f"{a.letter} by {a.answered_by}, {a.time:.0f} s"
            lines.append(f"{qid} answered {a.letter} by {a.answered_by} ({how}), committed by {rid}")
        state = dict(self.state)
        self.sink.submit(lambda rec: self._log_lines(rec, lines, state), t=t)

    def _log_lines(self, rec: RecordingStream, lines: list[str], state: dict[str, str]) -> None:
        import rerun as rr

        for line in lines:
            rec.log(paths.question(line.split(" ", 1)[0]), rr.TextLog(line, level="INFO"))
        self._table(rec, state)

    def result(self, result: EpisodeResult) -> None:
        """The episode's score: each question correct or not, and the success rate."""
        if not self.sink.enabled:
            return
        lines = []
        for q in result.questions:
            mark = "correct" if q.correct else "wrong"
            got = f"{q.letter or '-'}{' (forced)' if q.forced else ''} by {q.answered_by or '-'}"
            self.state[q.qid] = f"{mark}: {got}, truth {q.correct_letter}"
            lines.append(f"{q.qid} {mark}: answer {got}, truth {q.correct_letter}")
        lines.append(
            f"episode: SR {result.success_rate:.2f}, completion {result.completion_time:.1f} s, NTC {result.ntc:.2f}"
        )
        state = dict(self.state)
        t = result.completion_time if math.isfinite(result.completion_time) else None
        self.sink.submit(lambda rec: self._result_lines(rec, lines, state), t=t)

    def _result_lines(self, rec: RecordingStream, lines: list[str], state: dict[str, str]) -> None:
        import rerun as rr

        for line in lines[:-1]:
            level = "INFO" if " correct:" in line else "WARN"
            rec.log(paths.question(line.split(" ", 1)[0]), rr.TextLog(line, level=level))
        rec.log(paths.QUESTIONS, rr.TextLog(lines[-1], level="INFO"))
        self._table(rec, state)

    def close(self) -> None:
        self.sink.close()
