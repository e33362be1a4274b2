"""The agent's map and where to go next: floor grids (+ an optional TSDF), value maps, frontier choice."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

from agents.mapping.floor_maps import FloorGrids, depth_points, explored_band
from agents.mapping.frontiers import Frontier, FrontierParams, detect_frontiers
from agents.mapping.selection import (
    Choice,
    FrontierRule,
    MapView,
    SelectionParams,
    check_rule,
    select_frontier,
)
from agents.mapping.values import ValueMaps
from agents.seeds import Streams
from commcp_runtime.geometry import Pose2D, camera_to_world, intrinsics, wrap_angle
from commcp_runtime.grid import GridSpec
from commcp_runtime.schema import CameraSpec, Observation

if TYPE_CHECKING:
    from agents.mapping.tsdf import TsdfVolume

TURN_STEP = math.pi / 2
DecisionKind = Literal["frontier", "turn", "exhausted"]  # a goal pose, a turn in place, nothing left


@dataclass(frozen=True)
class Decision:
    """The next action: a goal pose, or a turn in place, or nothing left to explore."""

    kind: DecisionKind
    goal: tuple[float, float]
    yaw: float
    reason: str
    choice: Choice | None = None
    # The frontier was chosen on a value map holding partners' messages (``with_messages``),
    # and the same draw on the map without them chose another frontier (``changed``).
    with_messages: bool = False
    changed: bool = False


@dataclass(frozen=True)
class Suspended:
    """A frontier given up at ``xy``, with the number of known cells around it then."""

    xy: tuple[float, float]
    known: int


class Explorer:
    """One robot's map state for a whole episode (see agents.mapping).

    ``frontier_rule``: ``"sample"`` (EUC's weighted sampling) or ``"best"`` (plain FBE's
    fixed rule: the best-scored frontier, no random draws). The sample at step k comes from
    its own generator, ``streams.rng("frontier", k)``: the same numbers for every method at
    the same step, however many draws came before.

    When the value map holds partners' messages, the step's draw is made again on the map
    without them (the same generator, so the same uniform): :class:`Decision` says whether
    messages changed the chosen frontier.

    A frontier's viewpoint backs off from it by at most the middle of the floor band the
    narrowed view explores (:func:`explored_band`; 0.2-1.5 m ahead with the default
    camera), so that standing there explores past the frontier. Backing off EUC's full
    1.5 m put the frontier at the band's far edge: it could never clear from its own
    viewpoint (docs/architecture.md, "Deviations from the paper").

    Both rules suspend a frontier the robot has stood at for ``give_up_steps`` steps
    without it clearing (its camera cannot resolve it from where it can stand): frontiers
    within ``give_up_radius_m`` of it are not chosen while the map around it
    (``give_up_radius_m`` + ``reopen_margin_m``) stays as it was, and come back once a
    cell there is newly explored or seen occupied. Without suspending, a deterministic
    explorer picks the same frontier forever, and the sampled rule does too whenever the
    value map makes one frontier dominate (measured: 727 consecutive steps standing still
    at p = 0.98, docs/architecture.md). The map only grows, so a robot gives up
    ("exhausted") only when every frontier left has been tried since the map near it last
    changed.
    """

    give_up_steps = 3
    give_up_radius_m = 1.0
    reopen_margin_m = 0.5

    def __init__(
        self,
        bounds: tuple[float, float, float, float],
        start: Pose2D,
        camera: CameraSpec,
        streams: Streams,
        voxel: float = 0.1,
        use_tsdf: bool = False,
        value_warmup_steps: int = 2,
        frontier_rule: FrontierRule = "sample",
    ) -> None:
        self.spec = GridSpec.from_bounds(*bounds, cell=voxel, margin=0.5)
        self.grids = FloorGrids(self.spec, (start.x, start.y))
        self.tsdf: TsdfVolume | None = None
        if use_tsdf:  # open3d is imported only when a volume is wanted
            from agents.mapping.tsdf import TsdfVolume

            self.tsdf = TsdfVolume(voxel_size=voxel, depth_max_m=camera.max_depth_m)
        self.values = ValueMaps(self.spec)
        self.camera = camera
        self.k = intrinsics(camera.width, camera.height, camera.hfov_deg)
        self.streams = streams
        self.selection = SelectionParams(value_free_steps=value_warmup_steps)
        self.frontier_rule: FrontierRule = check_rule(frontier_rule)
        self.frontiers: list[Frontier] = []
        self._turns = 0
        self._given_up: list[Suspended] = []
        near, far = explored_band(
            self.grids.params, camera.width, camera.height, camera.hfov_deg, camera.height_m, camera.tilt_deg
        )
        self.frontier_params = FrontierParams(backoff_m=min(FrontierParams.backoff_m, (near + far) / 2))
        self._last: tuple[tuple[float, float], tuple[float, float], int] | None = None  # goal, robot, repeats

    def c2w(self, pose: Pose2D) -> np.ndarray:
        return camera_to_world(pose, self.camera.height_m, self.camera.tilt_deg)

    def integrate(self, obs: Observation) -> None:
        pose = Pose2D(*obs.pose)
        c2w = self.c2w(pose)
        depth = np.ascontiguousarray(obs.depth)
        if self.tsdf is not None:
            self.tsdf.integrate(depth, self.k, c2w)
        self.grids.integrate(depth, self.k, c2w)

    def prompt_points(
        self, obs: Observation, count: int, min_m: float = 2.0, max_m: float = 10.0, merge_m: float = 1.0
    ) -> list[tuple[float, float]]:
        """Up to ``count`` floor points in view, 2–10 m away, farthest-point sampled (EUC)."""
        pose = Pose2D(*obs.pose)
        pts = depth_points(np.ascontiguousarray(obs.depth), self.k, self.c2w(pose), stride=4)
        floor = pts[np.abs(pts[:, 2]) < 0.1][:, :2]
        dist = np.hypot(floor[:, 0] - pose.x, floor[:, 1] - pose.y)
        cand = floor[(dist >= min_m) & (dist <= max_m)]
        if len(cand) == 0:
            return []
        chosen = [cand[int(np.argmax(np.hypot(cand[:, 0] - pose.x, cand[:, 1] - pose.y)))]]
        while len(chosen) < count:
            d = np.min([np.hypot(cand[:, 0] - c[0], cand[:, 1] - c[1]) for c in chosen], axis=0)
            best = int(np.argmax(d))
            if d[best] < merge_m:
                break
            chosen.append(cand[best])
        return [(round(float(c[0]), 2), round(float(c[1]), 2)) for c in chosen]

    def _known_near(self, xy: tuple[float, float]) -> int:
        """How many cells around ``xy`` are explored or seen occupied (what reopens a frontier)."""
        i, j = self.spec.index_xy(*xy)
        r = self.spec.whole_cells(self.give_up_radius_m + self.reopen_margin_m)
        window = (slice(max(0, i - r), i + r + 1), slice(max(0, j - r), j + r + 1))
        return int((self.grids.explored[window] | self.grids.occupied[window]).sum())

    def _reopen(self) -> None:
        """Forget the frontiers given up whose surroundings have changed since."""
        self._given_up = [g for g in self._given_up if self._known_near(g.xy) == g.known]

    def _suspended(self, xy: tuple[float, float]) -> bool:
        """Whether ``xy`` lies near a frontier given up (and not reopened)."""
        return any(math.hypot(xy[0] - g.xy[0], xy[1] - g.xy[1]) <= self.give_up_radius_m for g in self._given_up)

    def _track(self, goal: tuple[float, float], robot: tuple[float, float]) -> None:
        """Count the steps the same frontier is chosen with the robot standing still."""
        repeats = 0
        if self._last is not None:
            last_goal, last_robot, last_repeats = self._last
            same_goal = math.hypot(goal[0] - last_goal[0], goal[1] - last_goal[1]) <= 0.5
            still = math.hypot(robot[0] - last_robot[0], robot[1] - last_robot[1]) <= 0.3
            repeats = last_repeats + 1 if same_goal and still else 0
        self._last = (goal, robot, repeats)
        if repeats + 1 >= self.give_up_steps:
            self._given_up.append(Suspended(goal, self._known_near(goal)))
            self._last = None

    def _select(self, values: np.ndarray | None, pose: Pose2D, step: int) -> Choice | None:
        """This step's choice on ``values`` (a fresh generator for the step: one draw)."""
        view = MapView(self.spec, self.grids.unexplored(), self.grids.occupied, values)
        rng = self.streams.rng("frontier", step)
        return select_frontier(
            view, self.frontiers, (pose.x, pose.y), pose.yaw, step, rng, self.selection, rule=self.frontier_rule
        )

    def _without_messages(self, open_questions: list[str], pose: Pose2D, step: int) -> int | None:
        """The frontier the same draw picks on the value map without partners' messages."""
        alt = self._select(self.values.final_own(open_questions), pose, step)
        return alt.index if alt is not None else None

    def decide(self, pose: Pose2D, step: int, open_questions: list[str], use_values: bool) -> Decision:
        robot = (pose.x, pose.y)
        island = self.grids.island(robot)
        unexplored = self.grids.unexplored()
        found = detect_frontiers(self.spec, island, self.grids.explored, unexplored, robot, self.frontier_params)
        self._reopen()
        self.frontiers = [f for f in found if not self._suspended(f.xy)]
        values = self.values.final(open_questions) if use_values else None
        choice = self._select(values, pose, step)
        if choice is not None:
            self._turns = 0
            self._track(choice.frontier.xy, robot)
            with_messages = use_values and self.values.has_com(open_questions)
            changed = with_messages and self._without_messages(open_questions, pose, step) != choice.index
            return Decision(
                "frontier",
                choice.viewpoint,
                choice.heading,
                f"frontier {choice.index + 1}/{len(self.frontiers)} at "
                f"({choice.frontier.xy[0]:.1f}, {choice.frontier.xy[1]:.1f}), "
                f"p={choice.probabilities[choice.index]:.2f}",
                choice,
                with_messages,
                changed,
            )
        if self._turns < 3:
            self._turns += 1
            return Decision(
                "turn",
                robot,
                wrap_angle(pose.yaw + TURN_STEP),
                f"no frontier on the map: turning in place to look around ({self._turns}/3)",
            )
        return Decision("exhausted", robot, pose.yaw, "no frontier left after a full turn: map exhausted")
