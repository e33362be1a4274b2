"""Every configuration key with its type, default and one line of meaning.

Names, types and defaults come from the config dataclasses themselves (:class:`RunConfig`
and its sections); :data:`MEANING` holds one line per key, and ``tests`` check that every
key has one and that no line names a key that does not exist, so the list a command's
``--help`` prints (:func:`keys_epilog`) cannot drift from the code.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass
from typing import Any

from commcp_runtime.config import RunConfig
from commcp_runtime.config.registry import variants_of
from commcp_runtime.config.sections import config_fields

MEANING: dict[str, str] = {
    "run": "run id: every key of the run lives under commcp/<run>/",
    "seed": "master seed of the run (every random choice derives from it)",
    "plugins": "modules every process imports first: a package registering scene sources or model backends",
    "scene.source": "procedural (generated from scene.seed), file (a scene JSON), mesh (an HM3D-style mesh)",
    "scene.seed": "seed of the procedural household (and of the questions of a scene without a questions file)",
    "scene.size": "procedural: house size small (<150 m²), medium, large (>=250 m²)",
    "scene.path": "file / mesh: the scene file or mesh scene (directory or .semantic.glb)",
    "robots.count": "number of robots (one agent process each)",
    "robots.questions_per_robot": "questions each robot owns",
    "robots.rejoin_grace_s": "how long the sim keeps a vanished robot's place for its restart",
    "robots.join_timeout_s": "how long the sim waits for a robot's first action before it is lost",
    "sim.renderer": "raster (OpenGL via EGL, the default) or raycast (open3d): what finds each pixel's triangle",
    "camera.width": "image width in pixels (EUC used 640)",
    "camera.height": "image height in pixels (EUC used 480)",
    "camera.hfov_deg": "horizontal field of view (degrees)",
    "camera.height_m": "camera height above the floor (m)",
    "camera.tilt_deg": "camera pitch (degrees, negative looks down)",
    "camera.max_depth_m": "depth beyond this is no return (m)",
    "time.mode": "sim (simulated clock, deterministic) or realtime (wall clock x speed)",
    "time.speed": "robot speed (m/s)",
    "time.message_rate": "messages a robot may send per simulated second",
    "time.t_max": "episode time budget (s); 0: t_max_per_sqrt_m2 x sqrt(floor area)",
    "time.t_max_per_sqrt_m2": "budget per square root of the floor area (s/m)",
    "time.step_length": "longest move of one step (m)",
    "time.barrier_timeout_s": "how long the sim waits for the robots' steps at a time barrier (s)",
    "time.publication_timeout_s": "how long an agent waits for the publications an observation names (s)",
    "time.sim_grace_s": "how long an agent waits for a vanished sim host to come back (s)",
    "agent.method": "commcp | no-cp | com-control | no-answer-sharing | mmeuc | mmfbe",
    "agent.eps2": "answer confidence: answer when Ans(L) x Rel > 1 - eps2 for one letter L",
    "agent.tau1": "weight of relevant objects in the message value log(tau1 #relevant + tau2 #target)",
    "agent.tau2": "weight of target objects in the message value",
    "agent.skip_analysis": "ask the relevance question without the LLM's analysis step first",
    "agent.judge_once": "judge each (object, request) pair once per episode",
    "agent.new_objects_only": "never send the same (object, request) pair twice",
    "agent.value_warmup_steps": "steps before semantic values steer exploration",
    "agent.max_prompt_points": "frontier points marked on a semantic-value prompt (1..4)",
    "agent.log_decisions": "log every message and answer decision",
    "agent.fuse_tsdf": "also fuse depth into a 3D TSDF volume (nothing reads it; costs ~3 ms/step)",
    "agent.llm_temperature": "LLM temperature: analysis decoding and the tempering of option probabilities (0.7)",
    "agent.relevance_prompt": "paper (the paper's relevance prompt) | request-first (shared part first; recalibrate)",
    "agent.perception": "sim (the sim's object list) or vlm (the VLM's PERCEIVE answer on the RGB frame)",
    "models.llm.name": "model name of the LLM role (relevance reasoning); key infer/<name>/...",
    "models.llm.backend": "oracle (a simulated model), transformers (a local model) or vllm (a vLLM engine)",
    "models.llm.path": "transformers: model directory or GGUF file (default SmolLM2-135M); oracle: a parameter file",
    "models.llm.timeout_s": "per-query timeout before the query is retried on another replica (s)",
    "models.llm.send_image": "send the camera image with the LLM's prompts (image-text models)",
    "models.llm.replica_wait_s": "how long an agent waits for a live replica, at its start and per query (s)",
    "models.llm.device": "transformers, vllm: auto (CUDA when present), cpu, mps (transformers), cuda or cuda:N",
    "models.llm.dtype": "transformers, vllm: float32, bfloat16 or float16",
    "models.llm.threads": "torch (transformers) or OpenMP (vllm) threads; transformers 0: $OMP_NUM_THREADS or cores-1",
    "models.llm.prefix_cache": "transformers (text models), vllm: reuse the KV cache of prompts' shared prefix",
    "models.llm.block_size": "vllm: the KV block (prefix caching reuses whole blocks; 32)",
    "models.llm.cpu_kv_cache_gib": "vllm on a CPU: the KV cache size (GiB; vLLM's own default takes most free memory)",
    "models.llm.enforce_eager": "vllm: no torch.compile (starts in ~20 s instead of 100-120 s on 2 cores)",
    "models.llm.gpu_memory_utilization": "vllm on a GPU: the share of its memory the engine takes",
    "models.llm.max_model_len": "vllm: the longest prompt plus generation (tokens)",
    "models.llm.reserved_cpus": "vllm on a CPU: cores kept for its scheduler (0: none)",
    "models.llm.single_process": "vllm: yes (engine in the worker process), no (vLLM processes), auto (yes on a CPU)",
    "models.llm.state_dir": "vllm: caches and sockets ('' : a directory of the worker's own, removed at shutdown)",
    "models.llm.tensor_parallel_size": "vllm: GPUs a model is split over",
    "models.vlm.name": "model name of the VLM role (answers, view relevance, semantic values)",
    "models.vlm.backend": "oracle (a simulated VLM from ground truth), transformers or vllm",
    "models.vlm.path": "transformers: model directory; oracle: a stand-in parameter file",
    "models.vlm.timeout_s": "per-query timeout before the query is retried on another replica (s)",
    "models.vlm.send_image": "send the camera image with the VLM's prompts (image-text models)",
    "models.vlm.replica_wait_s": "how long an agent waits for a live replica, at its start and per query (s)",
    "models.vlm.device": "transformers, vllm: auto (CUDA when present), cpu, mps (transformers), cuda or cuda:N",
    "models.vlm.dtype": "transformers, vllm: float32, bfloat16 or float16",
    "models.vlm.threads": "torch (transformers) or OpenMP (vllm) threads; transformers 0: $OMP_NUM_THREADS or cores-1",
    "models.vlm.prefix_cache": "transformers (text models), vllm: reuse the KV cache of prompts' shared prefix",
    "models.vlm.block_size": "vllm: the KV block (prefix caching reuses whole blocks; 32)",
    "models.vlm.cpu_kv_cache_gib": "vllm on a CPU: the KV cache size (GiB; vLLM's own default takes most free memory)",
    "models.vlm.enforce_eager": "vllm: no torch.compile (starts in ~20 s instead of 100-120 s on 2 cores)",
    "models.vlm.gpu_memory_utilization": "vllm on a GPU: the share of its memory the engine takes",
    "models.vlm.max_model_len": "vllm: the longest prompt plus generation (tokens)",
    "models.vlm.reserved_cpus": "vllm on a CPU: cores kept for its scheduler (0: none)",
    "models.vlm.single_process": "vllm: yes (engine in the worker process), no (vLLM processes), auto (yes on a CPU)",
    "models.vlm.state_dir": "vllm: caches and sockets ('' : a directory of the worker's own, removed at shutdown)",
    "models.vlm.tensor_parallel_size": "vllm: GPUs a model is split over",
    "models.replicas": "worker replicas per model that up / eval start",
    "conformal.eps1_a": "miscoverage of option A's calibration (paper: the 0.6 quantile)",
    "conformal.eps1_b": "miscoverage of option B's calibration (paper: the 0.82 quantile)",
    "conformal.thresholds": "thresholds file (default: the model's own under the calibration directory)",
    "bus.mode": "Zenoh session mode: peer, client or router",
    "bus.listen": "Zenoh endpoints to listen on (comma-separated)",
    "bus.connect": "Zenoh endpoints to connect to (comma-separated)",
    "bus.connect_timeout_s": "how long opening the bus waits for every connect endpoint (s; 0: no limit)",
    "bus.zenoh_config": "a Zenoh JSON5 file (TLS, auth, access control) the [bus] settings are merged over",
    "rerun.mode": "off | serve (a viewer on this machine) | save (an .rrd file) | connect (a viewer's URL)",
    "rerun.target": "the .rrd path (save) or viewer URL (connect)",
    "rerun.grpc_port": "gRPC port of the served viewer",
    "rerun.web_port": "web port of the served viewer",
    "rerun.camera_hz": "live (serve/connect): camera frames a robot sends per wall second at most (0: every step)",
    "rerun.map_hz": "live (serve/connect): map updates a robot sends per wall second at most (0: every step)",
    "rerun.pace": "live (serve/connect): sim seconds per wall second at most, so the viewer keeps up (0: unpaced)",
    "rerun.warmup_s": "live, paced: wall seconds the clock holds after the first frames (the viewer builds its views)",
    "supervise.workers": "restart policy of inference workers: never | on-failure",
    "supervise.agents": "restart policy of agents: never | on-failure (a restarted robot rejoins)",
    "supervise.max_restarts": "at most this many restarts per process in any 60 s",
    "supervise.backoff_s": "first restart delay, doubling up to 8 s",
    "output.results": "where the sim host writes the episode result (JSON); empty: nowhere",
}


@dataclass(frozen=True)
class KeyDoc:
    key: str
    type: str
    default: str  # as --help shows it
    meaning: str
    value: Any = None  # the default itself


def key_docs(sections: tuple[str, ...] | None = None) -> list[KeyDoc]:
    """The config keys of ``sections`` (top-level names such as ``"agent"``; None: all),
    the top-level keys (``run``, ``seed``, ``plugins``) always included. A section of
    registered kinds lists its default kind's keys, then every other kind's own keys."""
    out: list[KeyDoc] = []

    def walk(obj: Any, prefix: str) -> None:
        hints = typing.get_type_hints(type(obj))
        for f in config_fields(obj):
            value, key = getattr(obj, f.name), prefix + f.name
            if dataclasses.is_dataclass(value):
                if prefix or sections is None or f.name in sections:
                    walk(value, key + ".")
                    out.extend(_other_kinds(value, key + ".", {d.key for d in out}))
            else:
                out.append(KeyDoc(key, _type_name(hints[f.name]), _shown(value), MEANING.get(key, ""), value))

    walk(RunConfig(), "")
    return out


def _other_kinds(section: Any, prefix: str, listed: set[str]) -> list[KeyDoc]:
    """The keys of the registered kinds of ``section``'s family that are not ``listed``."""
    family = variants_of(type(section))
    out: list[KeyDoc] = []
    for cls in family.classes() if family else ():
        hints = typing.get_type_hints(cls)
        for f in config_fields(cls):
            key = prefix + f.name
            if key not in listed:
                listed.add(key)
                default = f.default if f.default_factory is dataclasses.MISSING else f.default_factory()
                out.append(KeyDoc(key, _type_name(hints[f.name]), _shown(default), MEANING.get(key, ""), default))
    return out


def _type_name(hint: Any) -> str:
    if typing.get_origin(hint) is tuple:
        return "list"
    if typing.get_origin(hint) is typing.Literal:
        return "str"
    return getattr(hint, "__name__", str(hint))


def _shown(value: Any) -> str:
    if isinstance(value, tuple):
        return ",".join(value) or '""'
    if isinstance(value, str):
        return value or '""'
    return str(value).lower() if isinstance(value, bool) else str(value)


def keys_epilog(sections: tuple[str, ...] | None = None) -> str:
    """The ``--help`` text listing every key of ``sections``: key, type, default, meaning."""
    docs = key_docs(sections)
    width = max(len(d.key) for d in docs) + 2
    kind = max(len(d.type) for d in docs) + 2
    default = min(max(len(d.default) for d in docs), 18) + 2
    lines = [
        "configuration keys (set as --KEY=VALUE, or in the [section] of a --config FILE.toml;",
        "`commcp config show` prints them all as TOML):",
    ]
    for d in docs:
        lines.append(f"  {d.key:<{width}}{d.type:<{kind}}{d.default:<{default}}{d.meaning}")
    return "\n".join(lines)
