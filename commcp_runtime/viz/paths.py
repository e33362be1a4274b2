"""The entity tree of a run's recording (documented in docs/rerun.md)."""

from __future__ import annotations

WORLD = "world"
ROOMS = "world/rooms"
WALLS = "world/walls"
DOORS = "world/doors"
GROUND_TRUTH = "world/ground_truth"  # every object as its box: hidden by the default blueprint
MESH = "world/mesh"  # a mesh scene's triangles
QUESTIONS = "questions"
QUESTION_TABLE = "questions/table"

# Per robot, under robots/<rid>/ (logged by the robot's own agent process).
ROBOT_LEAVES = (
    "camera/rgb",
    "camera/depth",
    "camera/instance",
    "map/grid",
    "map/detections",
    "map/frontiers",
    "map/goal",
    "map/pose",
    "map/path",
    "map/messages",
    "values",
    "comm",
    "status",
)
# On the sim timeline only when something happens (a message sent or received): optional.
EVENT_LEAVES = ("map/messages", "comm")


def robot(rid: str, leaf: str = "") -> str:
    return f"robots/{rid}/{leaf}" if leaf else f"robots/{rid}"


def question(qid: str) -> str:
    return f"{QUESTIONS}/{qid}"


def robot_paths(rid: str, events: bool = True) -> list[str]:
    return [robot(rid, leaf) for leaf in ROBOT_LEAVES if events or leaf not in EVENT_LEAVES]
