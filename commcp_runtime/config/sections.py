"""The sections of a run's configuration of one kind each (``[bus]`` is
:mod:`commcp_runtime.config.bus`; ``[scene]`` and ``[models.*]``, which come in registered
kinds, are :mod:`commcp_runtime.config.variants`), and the ``Literal`` types of their modes.

Every section is a dataclass whose ``__post_init__`` checks its values and raises a
:class:`~commcp_runtime.errors.ConfigError` naming the key (:func:`need`). A field whose
metadata is :data:`SESSION_ONLY` is no config key: the loader neither reads nor writes it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal, get_args

from commcp_runtime.errors import ConfigError

# The states and modes a section's string keys take (their ``Literal`` types).
PerceptionMode = Literal["sim", "vlm"]
PERCEPTION_MODES: tuple[str, ...] = get_args(PerceptionMode)
# Orders of the relevance choice prompt (agents/prompts.py relevance_choice_user).
RelevancePrompt = Literal["paper", "request-first"]
RELEVANCE_PROMPTS: tuple[str, ...] = get_args(RelevancePrompt)
Renderer = Literal["raster", "raycast"]
TimeMode = Literal["sim", "realtime"]
RerunMode = Literal["off", "serve", "save", "connect"]
RestartMode = Literal["never", "on-failure"]
RESTART_MODES: tuple[str, ...] = get_args(RestartMode)

# Field metadata of a section's option that the code sets, not the run's configuration.
SESSION_ONLY: Mapping[str, bool] = {"config_key": False}


def config_fields(section: Any) -> tuple[dataclasses.Field[Any], ...]:
    """The fields of a section (class or instance) that are config keys."""
    return tuple(f for f in dataclasses.fields(section) if f.metadata.get("config_key", True))


def need(ok: bool, key: str, reason: str) -> None:
    """ConfigError ``"<key>: <reason>"`` unless ``ok``."""
    if not ok:
        raise ConfigError(f"{key}: {reason}")


@dataclass
class RobotsConfig:
    """``rejoin_grace_s``: how long the sim keeps a vanished robot's place for it to come
    back (restarted) before retiring it as lost; ``join_timeout_s``: how long it waits for a
    robot's first action before retiring it as lost (docs/architecture.md, Faults)."""

    count: int = 2
    questions_per_robot: int = 3
    rejoin_grace_s: float = 30.0
    join_timeout_s: float = 600.0

    def __post_init__(self) -> None:
        need(1 <= self.count <= 64, "robots.count", f"between 1 and 64, got {self.count}")
        need(
            1 <= self.questions_per_robot <= 16,
            "robots.questions_per_robot",
            f"between 1 and 16, got {self.questions_per_robot}",
        )
        need(self.rejoin_grace_s >= 0, "robots.rejoin_grace_s", f">= 0 s, got {self.rejoin_grace_s}")
        need(self.join_timeout_s > 0, "robots.join_timeout_s", f"> 0 s, got {self.join_timeout_s}")


@dataclass
class CameraConfig:
    """Defaults are a CPU-friendly 320x240; EUC used 640x480 (same hfov, height, tilt)."""

    width: int = 320
    height: int = 240
    hfov_deg: float = 120.0
    height_m: float = 1.5
    tilt_deg: float = -30.0
    max_depth_m: float = 10.0

    def __post_init__(self) -> None:
        need(
            16 <= self.width <= 4096 and 16 <= self.height <= 4096,
            "camera.width/height",
            f"between 16 and 4096 pixels, got {self.width}x{self.height}",
        )
        need(10.0 <= self.hfov_deg <= 170.0, "camera.hfov_deg", f"10..170, got {self.hfov_deg}")
        need(-90.0 <= self.tilt_deg <= 90.0, "camera.tilt_deg", f"-90..90, got {self.tilt_deg}")
        need(0.1 <= self.height_m <= 3.0, "camera.height_m", f"0.1..3 m, got {self.height_m}")
        need(self.max_depth_m > 0.5, "camera.max_depth_m", f"> 0.5 m, got {self.max_depth_m}")


@dataclass
class SimConfig:
    """The sim host's rendering: ``renderer`` finds the triangle each pixel sees, by OpenGL
    rasterization (``raster``: headless EGL, Mesa's llvmpipe on a CPU) or by open3d's ray
    caster (``raycast``); depth, colour and instance ids then come from that triangle the
    same way (docs/architecture.md, Rendering)."""

    renderer: Renderer = "raster"

    def __post_init__(self) -> None:
        need(self.renderer in get_args(Renderer), "sim.renderer", f"raster or raycast, got {self.renderer!r}")


@dataclass
class TimeConfig:
    """The time model (docs/architecture.md, Time). ``t_max`` = 0 means ``t_max_per_sqrt_m2 * sqrt(area)``."""

    mode: TimeMode = "sim"
    speed: float = 1.0
    message_rate: float = 1.0
    t_max: float = 0.0
    t_max_per_sqrt_m2: float = 75.0
    step_length: float = 3.0
    barrier_timeout_s: float = 120.0
    # sim mode: how long an agent waits for the publications an observation's marks name
    # (asking their senders' histories meanwhile) before it fails (exit 2).
    publication_timeout_s: float = 600.0
    # How long an agent waits for the sim host's vanished liveliness token to come back (a
    # router restart, a brief partition) before it stops: within 15 s of a sim's death.
    sim_grace_s: float = 8.0

    def __post_init__(self) -> None:
        need(self.mode in get_args(TimeMode), "time.mode", f"sim or realtime, got {self.mode!r}")
        need(self.speed > 0, "time.speed", f"> 0 m/s, got {self.speed}")
        need(self.message_rate > 0, "time.message_rate", f"> 0 messages/s, got {self.message_rate}")
        need(self.t_max >= 0, "time.t_max", f">= 0 s, got {self.t_max}")
        need(self.t_max_per_sqrt_m2 > 0, "time.t_max_per_sqrt_m2", "must be > 0")
        need(0.1 <= self.step_length <= 50, "time.step_length", f"0.1..50 m, got {self.step_length}")
        need(self.barrier_timeout_s > 0, "time.barrier_timeout_s", "must be > 0")
        need(self.publication_timeout_s > 0, "time.publication_timeout_s", "must be > 0")
        need(0 <= self.sim_grace_s <= 60, "time.sim_grace_s", f"0..60, got {self.sim_grace_s}")

    def horizon(self, area_m2: float) -> float:
        return self.t_max if self.t_max > 0 else self.t_max_per_sqrt_m2 * area_m2**0.5


@dataclass
class AgentConfig:
    """The method and its switches; ``method`` names an entry of the agents' method table
    (checked by the agent process and by the launchers before anything starts)."""

    method: str = "commcp"
    eps2: float = 0.1
    tau1: float = 1.0
    tau2: float = 10.0
    skip_analysis: bool = False
    judge_once: bool = True
    new_objects_only: bool = True
    value_warmup_steps: int = 2
    max_prompt_points: int = 3
    log_decisions: bool = True
    # Also fuse every depth frame into a 3D TSDF volume (open3d). Nothing in planning reads
    # it (the floor grids come from the depth points directly), so it is off by default:
    # it costs about 3 ms per step and open3d's 1 s import in every agent.
    fuse_tsdf: bool = False
    # Where a robot's object list comes from: "sim" (the sim's semantic sensor, ground
    # truth) or "vlm" (the VLM's answer to the paper's PERCEIVE prompt on the RGB frame,
    # placed with depth and the instance mask; docs/vlm.md).
    perception: PerceptionMode = "sim"
    # The relevance choice prompt's order: "paper" (the paper's template) or "request-first"
    # (the same sentences, the part a step's prompts share first, so that prefix KV reuse
    # covers most of it; a deviation that needs its own calibration, docs/architecture.md).
    relevance_prompt: RelevancePrompt = "paper"
    # The LLM's temperature (the paper's 0.7): the analysis is decoded at it, the choice's
    # option probabilities are tempered by it (p^(1/T), renormalised) before calibration,
    # the conformal filter and No-CP's sampled choice see them (docs/architecture.md).
    llm_temperature: float = 0.7

    def __post_init__(self) -> None:
        need(
            self.relevance_prompt in RELEVANCE_PROMPTS,
            "agent.relevance_prompt",
            f"one of {', '.join(RELEVANCE_PROMPTS)}; got {self.relevance_prompt!r}",
        )
        need(
            self.perception in PERCEPTION_MODES,
            "agent.perception",
            f"sim or vlm, got {self.perception!r}",
        )
        need(0.0 < self.llm_temperature <= 10.0, "agent.llm_temperature", f"in (0, 10], got {self.llm_temperature}")
        need(0.0 < self.eps2 < 1.0, "agent.eps2", f"in (0, 1), got {self.eps2}")
        need(self.tau1 >= 0 and self.tau2 >= 0, "agent.tau1/tau2", "must be >= 0")
        need(self.value_warmup_steps >= 0, "agent.value_warmup_steps", "must be >= 0")
        need(1 <= self.max_prompt_points <= 4, "agent.max_prompt_points", "1..4")


@dataclass
class ConformalConfig:
    """Miscoverage of each option's calibration (paper: option A kept at the 0.6 quantile,
    option B at the 0.82 quantile) and an explicit thresholds file (else the model's own)."""

    eps1_a: float = 0.4
    eps1_b: float = 0.18
    thresholds: str = ""

    def __post_init__(self) -> None:
        need(0.0 < self.eps1_a < 1.0, "conformal.eps1_a", f"in (0, 1), got {self.eps1_a}")
        need(0.0 < self.eps1_b < 1.0, "conformal.eps1_b", f"in (0, 1), got {self.eps1_b}")


@dataclass
class RerunConfig:
    """``serve``: the viewer process listens on ``grpc_port`` and ``web_port`` (Rerun's own
    defaults; choose others when those are taken, the viewer says so). Live (``serve``,
    ``connect``) a robot sends at most ``camera_hz`` camera frames and ``map_hz`` map
    updates per wall second (0: every step), its last state at exit; ``save`` keeps every step.
    Live, the sim also runs at most ``pace`` sim seconds per wall second (0: unpaced), so a
    viewer keeps up and a person can follow, after holding the clock ``warmup_s`` once the
    robots' first observations are out (the viewer builds its views); results do not depend
    on either."""

    mode: RerunMode = "off"
    target: str = ""
    grpc_port: int = 9876
    web_port: int = 9090
    camera_hz: float = 1.0
    map_hz: float = 1.0
    pace: float = 2.5
    warmup_s: float = 30.0

    @property
    def live_pace(self) -> float:
        """The pace the sim keeps: ``pace`` when a viewer watches live, else 0 (unpaced)."""
        return self.pace if self.mode in ("serve", "connect") else 0.0

    @property
    def live_warmup_s(self) -> float:
        """The clock's hold after the first observations: ``warmup_s`` when paced, else 0."""
        return self.warmup_s if self.live_pace > 0 else 0.0

    def __post_init__(self) -> None:
        for name in ("grpc_port", "web_port"):
            need(1 <= getattr(self, name) <= 65535, f"rerun.{name}", f"1..65535, got {getattr(self, name)}")
        for name in ("camera_hz", "map_hz", "pace", "warmup_s"):
            need(getattr(self, name) >= 0, f"rerun.{name}", f">= 0, got {getattr(self, name)}")
        need(
            self.mode in get_args(RerunMode),
            "rerun.mode",
            f"off, serve, save or connect; got {self.mode!r}",
        )
        need(
            self.mode in ("off", "serve") or bool(self.target),
            "rerun.target",
            f"a path (save) or URL (connect) is required for rerun.mode = {self.mode!r}",
        )


@dataclass
class SuperviseConfig:
    """Restart policies of ``commcp up`` and the bench: ``never`` or ``on-failure`` (with a
    backoff doubling from ``backoff_s`` up to 8 s, at most ``max_restarts`` per process in
    any 60 s; exit code 2 is never restarted)."""

    workers: RestartMode = "on-failure"
    agents: RestartMode = "never"
    max_restarts: int = 5
    backoff_s: float = 0.5

    def __post_init__(self) -> None:
        for name in ("workers", "agents"):
            value = getattr(self, name)
            need(value in RESTART_MODES, f"supervise.{name}", f"never or on-failure, got {value!r}")
        need(0 <= self.max_restarts <= 100, "supervise.max_restarts", f"0..100, got {self.max_restarts}")
        need(0 <= self.backoff_s <= 8, "supervise.backoff_s", f"0..8, got {self.backoff_s}")


@dataclass
class OutputConfig:
    """Where the sim host writes the episode result (JSON), if anywhere."""

    results: str = ""
