"""The sim host's record of how much reachable floor each robot has seen, and why it stopped."""

from __future__ import annotations

import dataclasses
import math

from commcp_runtime.geometry import Pose2D
from commcp_runtime.schema import AnswerRecord, GroundedQuestion
from sim_host.coverage import FloorCoverage
from sim_host.episode import Episode, results_table
from sim_host.render import Camera
from sim_host.sources import Renderer, box_world
from tests.agents.helpers import question

from .conftest import two_rooms

CAMERA = Camera(160, 120, 120.0)


def _coverage(starts: dict[str, Pose2D]) -> tuple[FloorCoverage, Renderer]:
    world = box_world("test", two_rooms())
    return FloorCoverage(world.nav, CAMERA, starts), world.renderer


def test_a_frame_sees_part_of_the_room_and_turning_around_sees_more() -> None:
    start = Pose2D(2.5, 2.0, 0.0)
    cov, renderer = _coverage({"r0": start})
    assert cov.robot("r0") == 0.0
    cov.observe("r0", start, renderer.render(start, CAMERA).depth)
    one = cov.robot("r0")
    assert 0.0 < one < 0.5  # one room of two, and only what is in front
    for k in (1, 2, 3):
        pose = Pose2D(2.5, 2.0, k * math.pi / 2)
        cov.observe("r0", pose, renderer.render(pose, CAMERA).depth)
    assert one < cov.robot("r0") < 0.75  # the other room stays unseen behind the wall
    assert cov.unseen("r0").sum() > 0 and cov.team() == cov.robot("r0")


def test_the_team_is_the_union_of_the_robots() -> None:
    a, b = Pose2D(2.5, 2.0, math.pi), Pose2D(7.5, 2.0, 0.0)
    cov, renderer = _coverage({"r0": a, "r1": b})
    cov.observe("r0", a, renderer.render(a, CAMERA).depth)
    cov.observe("r1", b, renderer.render(b, CAMERA).depth)
    # back to back in different rooms: nothing seen twice, both reach the same floor
    assert cov.robot("r0") > 0.0 and cov.robot("r1") > 0.0
    assert math.isclose(cov.team(), cov.robot("r0") + cov.robot("r1"))


def test_stop_reasons_follow_forced_answers_and_the_time_budget() -> None:
    starts = {"r0": Pose2D(0.0, 0.0, 0.0), "r1": Pose2D(1.0, 0.0, 0.0)}
    grounded = [
        GroundedQuestion(**dataclasses.asdict(question(q, r)), evidence_ids=(1,))
        for q, r in (("q0", "r0"), ("q1", "r1"))
    ]
    ep = Episode([(g, "A") for g in grounded], starts, 10.0)
    forced = AnswerRecord(qid="q0", letter="A", answered_by="r0", confidence=1.0, forced=True)
    assert ep.record_answers("r0", (forced,), 3.0) == []
    ep.robots["r0"].time = 3.0
    ep.retire("r0", False, 0.25)
    assert ep.robots["r0"].stop_reason == "gave_up" and ep.robots["r0"].coverage == 0.25
    ep.robots["r1"].time = 10.0
    ep.retire("r1", False, 0.5)
    assert ep.robots["r1"].stop_reason == "time_out"
    result = ep.result("t", 1, "s", 40.0, "mmfbe", 0, 1.0, "b", team_coverage=0.6)
    assert [(r.stop_reason, r.coverage) for r in result.robots] == [("gave_up", 0.25), ("time_out", 0.5)]
    assert result.team_coverage == 0.6


def test_the_results_table_says_which_forced_answers_came_from_giving_up() -> None:
    """``+``: forced when the robot gave up exploring; ``*``: forced at T_max; the legend
    names only the marks the table uses."""
    starts = {"r0": Pose2D(0.0, 0.0, 0.0), "r1": Pose2D(1.0, 0.0, 0.0)}
    grounded = [
        GroundedQuestion(**dataclasses.asdict(question(q, r)), evidence_ids=(1,))
        for q, r in (("q0", "r0"), ("q1", "r1"))
    ]
    ep = Episode([(g, "A") for g in grounded], starts, 10.0)
    for rid, qid, t in (("r0", "q0", 3.0), ("r1", "q1", 10.0)):
        ep.record_answers(rid, (AnswerRecord(qid=qid, letter="B", answered_by=rid, confidence=0.1, forced=True),), t)
    table = results_table(ep.result("t", 1, "s", 40.0, "mmfbe", 0, 1.0, "b"))
    rows = {ln.split()[0]: ln.split()[3] for ln in table.splitlines()[2:] if ln.startswith("q")}
    assert rows == {"q0": "B+", "q1": "B*"}
    assert "+ forced answer when its robot gave up exploring" in table and "* forced answer at T_max" in table
    only_early = Episode([(grounded[0], "A")], {"r0": starts["r0"]}, 10.0)
    only_early.record_answers(
        "r0", (AnswerRecord(qid="q0", letter="B", answered_by="r0", confidence=0.1, forced=True),), 3.0
    )
    assert "T_max)" not in results_table(only_early.result("t", 1, "s", 40.0, "mmfbe", 0, 1.0, "b"))
