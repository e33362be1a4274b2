"""The default layout: one column per robot (a grid beyond three), each a large top-down
map of what that robot knows (floor plan, its grid, detections, frontiers, path, messages;
the ground truth one tab away) over two equal panels, its value map and its camera (RGB /
instances / depth tabs); on the right, a quarter of the width, the questions table and the
text log of messages, answers and question states. The time panel follows the ``sim``
timeline, so a live viewer and a loaded file both show the newest step.

Every view is first described as a :class:`ViewSpec` (kind, origin, contents), so that a
test can check that each view of the default blueprint gets data in a recording."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from commcp_runtime.viz import paths

if TYPE_CHECKING:
    import rerun.blueprint as rrb

Bounds = tuple[float, float, float, float] | None  # None: the viewer frames the scene itself
FLOOR = (paths.ROOMS, paths.WALLS, paths.DOORS)
MAP_BACKGROUND = (40, 42, 46)  # dark grey: white free cells and grey-green unknown ones both stand out
MAP_ROWS = (3, 2)  # height shares in a robot's column: its map, then its value map and camera


@dataclass(frozen=True)
class ViewSpec:
    """One view: ``kind`` is map | values | image | table | log; ``entities`` the paths it
    draws (``path/**`` for a subtree), ``hidden`` those it holds but does not show."""

    name: str
    kind: str
    origin: str
    entities: tuple[str, ...] = ()
    hidden: tuple[str, ...] = ()
    excluded: tuple[str, ...] = ()


def robot_specs(rid: str) -> list[ViewSpec]:
    cam = paths.robot(rid, "camera")
    own = f"{paths.robot(rid, 'map')}/**"
    return [
        ViewSpec(f"{rid} map", "map", "/", (*FLOOR, own, paths.GROUND_TRUTH), hidden=(paths.GROUND_TRUTH,)),
        ViewSpec(f"{rid} map + truth", "map", "/", (*FLOOR, own, paths.GROUND_TRUTH)),
        ViewSpec(
            f"{rid} value map", "values", "/", (paths.WALLS, paths.robot(rid, "values"), paths.robot(rid, "map/pose"))
        ),
        ViewSpec(f"{rid} rgb", "image", f"{cam}/rgb"),
        ViewSpec(f"{rid} instances", "image", f"{cam}/instance"),
        ViewSpec(f"{rid} depth", "image", f"{cam}/depth"),
    ]


def side_specs(robots: list[str]) -> list[ViewSpec]:
    logs = tuple(paths.robot(rid, leaf) for rid in robots for leaf in ("comm", "status"))
    return [
        ViewSpec("questions", "table", paths.QUESTION_TABLE),
        ViewSpec(
            "messages, answers, questions",
            "log",
            "/",
            (*logs, f"{paths.QUESTIONS}/**"),
            excluded=(paths.QUESTION_TABLE,),
        ),
    ]


def all_specs(robots: list[str]) -> list[ViewSpec]:
    return [s for rid in robots for s in robot_specs(rid)] + side_specs(robots)


def top_down(bounds: Bounds) -> rrb.EyeControls3D | None:
    import rerun.blueprint as rrb

    if bounds is None:
        return None
    x0, y0, x1, y1 = bounds
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    height = 1.1 * max(x1 - x0, y1 - y0)
    return rrb.EyeControls3D(
        position=(cx, cy - 0.01 * height, height), look_target=(cx, cy, 0.0), eye_up=(0.0, 1.0, 0.0)
    )


def view(spec: ViewSpec, bounds: Bounds) -> rrb.View:
    """The Rerun view of a spec (3D views look straight down on the floor plan)."""
    import rerun.blueprint as rrb

    contents = [f"+ {p}" for p in spec.entities] + [f"- {p}" for p in spec.excluded]
    if spec.kind in ("map", "values"):
        return rrb.Spatial3DView(
            name=spec.name,
            origin=spec.origin,
            contents=contents,
            eye_controls=top_down(bounds),
            background=MAP_BACKGROUND,
            line_grid=rrb.LineGrid3D(visible=False),
            overrides={p: rrb.EntityBehavior(visible=False) for p in spec.hidden},
        )
    if spec.kind == "image":
        return rrb.Spatial2DView(name=spec.name, origin=spec.origin)
    if spec.kind == "table":
        return rrb.TextDocumentView(name=spec.name, origin=spec.origin)
    return rrb.TextLogView(name=spec.name, origin=spec.origin, contents=contents)


def robot_column(rid: str, bounds: Bounds) -> rrb.Vertical:
    import rerun.blueprint as rrb

    own, truth, values, rgb, instances, depth = (view(s, bounds) for s in robot_specs(rid))
    return rrb.Vertical(
        rrb.Tabs(own, truth, active_tab=0),
        rrb.Horizontal(values, rrb.Tabs(rgb, instances, depth, active_tab=0), column_shares=[1, 1]),
        row_shares=list(MAP_ROWS),
    )


def side_column(robots: list[str]) -> rrb.Vertical:
    import rerun.blueprint as rrb

    table, logs = (view(s, None) for s in side_specs(robots))
    return rrb.Vertical(table, logs, row_shares=[1, 1])


def build(robots: list[str], bounds: Bounds) -> rrb.Blueprint:
    """The team's maps side by side (a grid beyond three robots), text on the right."""
    import rerun.blueprint as rrb

    columns = [robot_column(rid, bounds) for rid in robots]
    team = rrb.Horizontal(*columns) if len(columns) <= 3 else rrb.Grid(*columns)
    layout = rrb.Horizontal(team, side_column(robots), column_shares=list(side_shares(len(robots))))
    return rrb.Blueprint(
        layout,
        rrb.BlueprintPanel(state="hidden"),
        rrb.SelectionPanel(state="hidden"),
        rrb.TimePanel(state="collapsed", timeline="sim", play_state="following"),
    )


def side_shares(robots: int) -> tuple[int, int]:
    """Width shares of the robots' columns and of the text column: text takes a third of
    the width beside one robot, a quarter beside two or more."""
    return (2, 1) if robots <= 1 else (3, 1)
