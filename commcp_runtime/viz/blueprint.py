"""The default layout: per robot a top-down map (floor plan, its grid, frontiers, path,
messages) and its value map over its camera (RGB / instances, depth); on the right the
questions table and the text log of messages, answers and question states."""

from __future__ import annotations

from typing import TYPE_CHECKING

from commcp_runtime.viz import paths

if TYPE_CHECKING:
    import rerun.blueprint as rrb

Bounds = tuple[float, float, float, float] | None  # None: the viewer frames the scene itself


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


def map_view(rid: str, bounds: Bounds) -> rrb.Spatial3DView:
    import rerun.blueprint as rrb

    contents = [
        f"+ {paths.ROOMS}",
        f"+ {paths.WALLS}",
        f"+ {paths.DOORS}",
        f"+ {paths.OBJECTS}",
        f"+ {paths.robot(rid, 'map')}/**",
    ]
    return rrb.Spatial3DView(
        name=f"{rid} map",
        origin="/",
        contents=contents,
        eye_controls=top_down(bounds),
        line_grid=rrb.LineGrid3D(visible=False),
    )


def value_view(rid: str, bounds: Bounds) -> rrb.Spatial3DView:
    import rerun.blueprint as rrb

    contents = [f"+ {paths.WALLS}", f"+ {paths.robot(rid, 'values')}", f"+ {paths.robot(rid, 'map/pose')}"]
    return rrb.Spatial3DView(
        name=f"{rid} value map",
        origin="/",
        contents=contents,
        eye_controls=top_down(bounds),
        line_grid=rrb.LineGrid3D(visible=False),
    )


def robot_column(rid: str, bounds: Bounds) -> rrb.Vertical:
    import rerun.blueprint as rrb

    cam = paths.robot(rid, "camera")
    camera = rrb.Tabs(
        rrb.Spatial2DView(name=f"{rid} rgb", origin=f"{cam}/rgb"),
        rrb.Spatial2DView(name=f"{rid} instances", origin=f"{cam}/instance"),
    )
    depth = rrb.Spatial2DView(name=f"{rid} depth", origin=f"{cam}/depth")
    return rrb.Vertical(
        map_view(rid, bounds), rrb.Horizontal(value_view(rid, bounds), camera, depth), row_shares=[2, 1]
    )


def side_column(robots: list[str]) -> rrb.Vertical:
    import rerun.blueprint as rrb

    logs = [f"+ {paths.robot(rid, leaf)}" for rid in robots for leaf in ("comm", "status")]
    return rrb.Vertical(
        rrb.TextDocumentView(name="questions", origin=paths.QUESTION_TABLE),
        rrb.TextLogView(
            name="messages, answers, questions",
            origin="/",
            contents=[*logs, f"+ {paths.QUESTIONS}/**", f"- {paths.QUESTION_TABLE}"],
        ),
        row_shares=[1, 2],
    )


def build(robots: list[str], bounds: Bounds) -> rrb.Blueprint:
    """The team's maps side by side (a grid beyond three robots), text on the right."""
    import rerun.blueprint as rrb

    columns = [robot_column(rid, bounds) for rid in robots]
    team = rrb.Horizontal(*columns) if len(columns) <= 3 else rrb.Grid(*columns)
    layout = rrb.Horizontal(team, side_column(robots), column_shares=[3 * max(1, min(3, len(robots))), 2])
    return rrb.Blueprint(
        layout, rrb.BlueprintPanel(state="hidden"), rrb.SelectionPanel(state="hidden"), rrb.TimePanel(state="collapsed")
    )
