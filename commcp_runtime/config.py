"""Typed run configuration: TOML file + dotted overrides, checked on load.

One :class:`RunConfig` describes a run: scene, robots, camera, time model, method switches,
models, conformal calibration, bus and visualisation. Every section is a dataclass whose
``__post_init__`` checks its values; :func:`load_config` rejects unknown keys and bad values
with a :class:`~commcp_runtime.errors.ConfigError` that names the key.

Overrides are ``section.key=value`` strings (the CLI accepts ``--agent.tau2=10``).
"""

from __future__ import annotations

import dataclasses
import difflib
import fnmatch
import math
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from commcp_runtime.errors import CommCPError, ConfigError
from commcp_runtime.inputs import read_text_file


def _need(ok: bool, key: str, reason: str) -> None:
    if not ok:
        raise ConfigError(f"{key}: {reason}")


@dataclass
class SceneConfig:
    """Where the world comes from: a procedural household, a scene JSON file or a mesh."""

    source: str = "procedural"
    path: str = ""
    seed: int = 0
    size: str = "small"

    def __post_init__(self) -> None:
        _need(
            self.source in ("procedural", "file", "mesh"),
            "scene.source",
            f"one of procedural, file, mesh; got {self.source!r}",
        )
        _need(
            self.size in ("small", "medium", "large"),
            "scene.size",
            f"one of small (<150 m²), medium, large (>=250 m²); got {self.size!r}",
        )
        _need(
            self.source == "procedural" or bool(self.path),
            "scene.path",
            f"required when scene.source = {self.source!r}",
        )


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
        _need(1 <= self.count <= 64, "robots.count", f"between 1 and 64, got {self.count}")
        _need(
            1 <= self.questions_per_robot <= 16,
            "robots.questions_per_robot",
            f"between 1 and 16, got {self.questions_per_robot}",
        )
        _need(self.rejoin_grace_s >= 0, "robots.rejoin_grace_s", f">= 0 s, got {self.rejoin_grace_s}")
        _need(self.join_timeout_s > 0, "robots.join_timeout_s", f"> 0 s, got {self.join_timeout_s}")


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
        _need(
            16 <= self.width <= 4096 and 16 <= self.height <= 4096,
            "camera.width/height",
            f"between 16 and 4096 pixels, got {self.width}x{self.height}",
        )
        _need(10.0 <= self.hfov_deg <= 170.0, "camera.hfov_deg", f"10..170, got {self.hfov_deg}")
        _need(-90.0 <= self.tilt_deg <= 90.0, "camera.tilt_deg", f"-90..90, got {self.tilt_deg}")
        _need(0.1 <= self.height_m <= 3.0, "camera.height_m", f"0.1..3 m, got {self.height_m}")
        _need(self.max_depth_m > 0.5, "camera.max_depth_m", f"> 0.5 m, got {self.max_depth_m}")


@dataclass
class TimeConfig:
    """The time model (docs/architecture.md, "Time"). ``t_max`` = 0 means ``t_max_per_sqrt_m2 * sqrt(area)``."""

    mode: str = "sim"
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
        _need(self.mode in ("sim", "realtime"), "time.mode", f"sim or realtime, got {self.mode!r}")
        _need(self.speed > 0, "time.speed", f"> 0 m/s, got {self.speed}")
        _need(self.message_rate > 0, "time.message_rate", f"> 0 messages/s, got {self.message_rate}")
        _need(self.t_max >= 0, "time.t_max", f">= 0 s, got {self.t_max}")
        _need(self.t_max_per_sqrt_m2 > 0, "time.t_max_per_sqrt_m2", "must be > 0")
        _need(0.1 <= self.step_length <= 50, "time.step_length", f"0.1..50 m, got {self.step_length}")
        _need(self.barrier_timeout_s > 0, "time.barrier_timeout_s", "must be > 0")
        _need(self.publication_timeout_s > 0, "time.publication_timeout_s", "must be > 0")
        _need(0 <= self.sim_grace_s <= 60, "time.sim_grace_s", f"0..60, got {self.sim_grace_s}")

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

    def __post_init__(self) -> None:
        _need(0.0 < self.eps2 < 1.0, "agent.eps2", f"in (0, 1), got {self.eps2}")
        _need(self.tau1 >= 0 and self.tau2 >= 0, "agent.tau1/tau2", "must be >= 0")
        _need(self.value_warmup_steps >= 0, "agent.value_warmup_steps", "must be >= 0")
        _need(1 <= self.max_prompt_points <= 4, "agent.max_prompt_points", "1..4")


@dataclass
class ModelConfig:
    """One model role served by inference workers."""

    name: str = "oracle"
    backend: str = "oracle"
    path: str = ""
    timeout_s: float = 120.0
    send_image: bool = False
    replica_wait_s: float = 60.0  # how long a query waits for a live replica (e.g. one restarting)

    def __post_init__(self) -> None:
        _need(bool(self.name), "models.*.name", "must not be empty")
        _need(self.timeout_s > 0, "models.*.timeout_s", f"> 0, got {self.timeout_s}")
        _need(self.replica_wait_s >= 0, "models.*.replica_wait_s", f">= 0, got {self.replica_wait_s}")


@dataclass
class ModelsConfig:
    """``llm``: relevance reasoning (CommCP messages); ``vlm``: answers, relevance, values."""

    llm: ModelConfig = field(default_factory=ModelConfig)
    vlm: ModelConfig = field(default_factory=ModelConfig)
    replicas: int = 1

    def __post_init__(self) -> None:
        _need(1 <= self.replicas <= 32, "models.replicas", f"1..32, got {self.replicas}")


@dataclass
class ConformalConfig:
    """Miscoverage of each option's calibration (paper: option A kept at the 0.6 quantile,
    option B at the 0.82 quantile) and an explicit thresholds file (else the model's own)."""

    eps1_a: float = 0.4
    eps1_b: float = 0.18
    thresholds: str = ""

    def __post_init__(self) -> None:
        _need(0.0 < self.eps1_a < 1.0, "conformal.eps1_a", f"in (0, 1), got {self.eps1_a}")
        _need(0.0 < self.eps1_b < 1.0, "conformal.eps1_b", f"in (0, 1), got {self.eps1_b}")


@dataclass
class BusSection:
    """The process's Zenoh session (``commcp_runtime.bus.BusConfig``). ``connect_timeout_s``:
    how long a peer or client waits at start for its ``connect`` endpoints before it fails
    (0: no limit)."""

    mode: str = "peer"
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)
    connect: tuple[str, ...] = ()
    connect_timeout_s: float = 10.0

    def __post_init__(self) -> None:
        _need(self.mode in ("peer", "client", "router"), "bus.mode", f"peer, client or router, got {self.mode!r}")
        _need(
            math.isfinite(self.connect_timeout_s) and self.connect_timeout_s >= 0,
            "bus.connect_timeout_s",
            f">= 0 s (0: no limit), got {self.connect_timeout_s}",
        )


@dataclass
class RerunConfig:
    """``serve``: the viewer process listens on ``grpc_port`` and ``web_port`` (Rerun's own
    defaults; choose others when those are taken, the viewer says so)."""

    mode: str = "off"
    target: str = ""
    grpc_port: int = 9876
    web_port: int = 9090

    def __post_init__(self) -> None:
        for name in ("grpc_port", "web_port"):
            _need(1 <= getattr(self, name) <= 65535, f"rerun.{name}", f"1..65535, got {getattr(self, name)}")
        _need(
            self.mode in ("off", "serve", "save", "connect"),
            "rerun.mode",
            f"off, serve, save or connect; got {self.mode!r}",
        )
        _need(
            self.mode in ("off", "serve") or bool(self.target),
            "rerun.target",
            f"a path (save) or URL (connect) is required for rerun.mode = {self.mode!r}",
        )


@dataclass
class SuperviseConfig:
    """Restart policies of ``commcp up`` and the bench: ``never`` or ``on-failure`` (with a
    backoff doubling from ``backoff_s`` up to 8 s, at most ``max_restarts`` per process in
    any 60 s; exit code 2 is never restarted)."""

    workers: str = "on-failure"
    agents: str = "never"
    max_restarts: int = 5
    backoff_s: float = 0.5

    def __post_init__(self) -> None:
        for name in ("workers", "agents"):
            value = getattr(self, name)
            _need(value in ("never", "on-failure"), f"supervise.{name}", f"never or on-failure, got {value!r}")
        _need(0 <= self.max_restarts <= 100, "supervise.max_restarts", f"0..100, got {self.max_restarts}")
        _need(0 <= self.backoff_s <= 8, "supervise.backoff_s", f"0..8, got {self.backoff_s}")


@dataclass
class OutputConfig:
    """Where the sim host writes the episode result (JSON), if anywhere."""

    results: str = ""


@dataclass
class RunConfig:
    run: str = "run0"
    seed: int = 0
    scene: SceneConfig = field(default_factory=SceneConfig)
    robots: RobotsConfig = field(default_factory=RobotsConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    time: TimeConfig = field(default_factory=TimeConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    models: ModelsConfig = field(default_factory=ModelsConfig)
    conformal: ConformalConfig = field(default_factory=ConformalConfig)
    bus: BusSection = field(default_factory=BusSection)
    rerun: RerunConfig = field(default_factory=RerunConfig)
    supervise: SuperviseConfig = field(default_factory=SuperviseConfig)
    output: OutputConfig = field(default_factory=OutputConfig)

    def __post_init__(self) -> None:
        from commcp_runtime.keys import check_chunk

        try:
            check_chunk(self.run, "run id")
        except Exception as exc:
            raise ConfigError(f"run: {exc}") from None
        _need(0 <= self.seed < 2**63, "seed", f"0..2^63, got {self.seed}")


# --- loading ------------------------------------------------------------------------------

# Keys that existed once, with what replaced them (a targeted hint beats a close match).
RETIRED_KEYS: dict[str, str] = {
    "conformal.eps1": "replaced by conformal.eps1_a (option A, default 0.4) and conformal.eps1_b "
    "(option B, default 0.18): each option has its own miscoverage",
}


def load_config(path: str | Path | None = None, overrides: list[str] | tuple[str, ...] = ()) -> RunConfig:
    """Read a TOML file (optional), apply ``key.sub=value`` overrides, check everything.

    Errors are ConfigErrors of one line; a problem in the file names it, as
    ``"<path>: <key>: <problem>"`` (missing, unreadable, invalid TOML, unknown keys, wrong
    types or values), a problem in an override names the key alone.
    """
    data: dict[str, Any] = {}
    if path is not None:
        data = read_config_file(path)
    set_by_overrides = [_apply_override(data, item, path) for item in overrides]
    try:
        config: RunConfig = build(RunConfig, data)
    except ConfigError as exc:
        if path is None or _names_any(str(exc), set_by_overrides):
            raise
        raise ConfigError(f"{path}: {exc}") from None
    return config


def read_config_file(path: str | Path) -> dict[str, Any]:
    """The TOML table of a configuration file; ConfigError "<path>: <problem>"."""
    try:
        text = read_text_file(path, "config")
    except CommCPError as exc:
        raise ConfigError(str(exc)) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not a config file (invalid TOML: {exc})") from None


def _names_any(message: str, keys: list[str]) -> bool:
    """Whether an error message is about one of ``keys``, a key inside one of them or a
    section holding one ("camera.width/height" and "models.*.name" name several keys)."""
    subject = message.partition(": ")[0]
    section, _, names = subject.rpartition(".")
    subjects = [f"{section}.{n}" if section else n for n in names.split("/")]
    return any(
        fnmatch.fnmatchcase(key, s) or key.startswith(s + ".") or s.startswith(key + ".")
        for key in keys
        for s in subjects
    )


def _apply_override(data: dict[str, Any], item: str, path: str | Path | None = None) -> str:
    """Set ``item`` (``key.sub=value``) in ``data`` (read from ``path``, if any); returns
    the dotted key."""
    text = item[2:] if item.startswith("--") else item
    key, sep, raw = text.partition("=")
    if not sep or not key:
        raise ConfigError(f"override {item!r}: expected section.key=value")
    parts = key.split(".")
    target = data
    for i, part in enumerate(parts[:-1]):
        nxt = target.setdefault(part, {})
        if not isinstance(nxt, dict):
            where = ".".join(parts[: i + 1])
            if path is not None and not isinstance(nxt, _RawOverride):
                raise ConfigError(
                    f"{path}: {where}: is a section; set its keys as {where}.<key>=... (override {item!r} sets one)"
                )
            raise ConfigError(f"override {item!r}: {part} is not a section")
        target = nxt
    target[parts[-1]] = _RawOverride(raw)
    return key


@dataclass(frozen=True)
class _RawOverride:
    """A command-line string, converted by the field's type when the config is built."""

    text: str


def build(cls: type[Any], data: dict[str, Any], prefix: str = "") -> Any:
    """Build dataclass ``cls`` from nested ``data``, rejecting unknown keys."""
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    for key in data:
        if f"{prefix}{key}" in RETIRED_KEYS:
            raise ConfigError(f"{prefix}{key}: {RETIRED_KEYS[prefix + key]}")
        if key not in names:
            close = difflib.get_close_matches(key, names, n=1)
            hint = f" (did you mean {prefix}{close[0]}?)" if close else ""
            raise ConfigError(f"{prefix}{key}: unknown key{hint}; known: {', '.join(names)}")
    kwargs = {k: _convert(v, hints[k], f"{prefix}{k}") for k, v in data.items()}
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ConfigError(f"{prefix or 'config'}: {exc}") from None


def _convert(value: Any, tp: Any, key: str) -> Any:
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: is a section; set its keys as {key}.<key>=...")
        return build(tp, value, f"{key}.")  # type: ignore[arg-type]
    if isinstance(value, _RawOverride):
        return _parse_text(value.text, tp, key)
    return _check_type(value, tp, key)


def _parse_text(text: str, tp: Any, key: str) -> Any:
    try:
        if tp is bool:
            lowered = text.strip().lower()
            if lowered not in ("true", "false", "1", "0", "yes", "no", "on", "off"):
                raise ValueError(text)
            return lowered in ("true", "1", "yes", "on")
        if tp is int:
            return int(text)
        if tp is float:
            return float(text)
        if typing.get_origin(tp) is tuple:
            return tuple(s.strip() for s in text.split(",") if s.strip())
        return text
    except ValueError:
        raise ConfigError(f"{key}: cannot read {text!r} as {getattr(tp, '__name__', tp)}") from None


def _check_type(value: Any, tp: Any, key: str) -> Any:
    if typing.get_origin(tp) is tuple:
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
            raise ConfigError(f"{key}: expected a list of strings, got {value!r}")
        return tuple(value)
    if tp is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if tp in (bool, int, float, str) and (type(value) is not tp):
        raise ConfigError(f"{key}: expected {tp.__name__}, got {type(value).__name__} {value!r}")
    return value


def to_dict(config: Any) -> dict[str, Any]:
    """A plain nested dict (for results records and logs)."""
    return dataclasses.asdict(config)


def to_overrides(config: RunConfig) -> list[str]:
    """``key=value`` strings that rebuild ``config`` (to hand a config to a child process)."""
    out: list[str] = []

    def walk(obj: Any, prefix: str) -> None:
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if dataclasses.is_dataclass(value):
                walk(value, f"{prefix}{f.name}.")
            elif isinstance(value, tuple):
                out.append(f"{prefix}{f.name}={','.join(value)}")
            else:
                out.append(f"{prefix}{f.name}={value}")

    walk(config, "")
    return out
