"""The sections that come in registered kinds (:mod:`commcp_runtime.config.registry`): the scene's
sources (``scene.source``) and a model role's backends (``models.<role>.backend``).

Each base class holds the keys every kind has; each registered subclass only its own. A
user's package adds a kind by subclassing the base and registering it
(``@SceneConfig.variants.register("maze")``), then registers what serves it: a world
source (:func:`sim_host.loading.register_source`) or a backend
(:func:`inference_worker.backends.register_backend`).
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal, get_args

from commcp_runtime.config.registry import Variants
from commcp_runtime.config.sections import need

SceneSize = Literal["small", "medium", "large"]
ModelDtype = Literal["float32", "bfloat16", "float16"]
MODEL_DTYPES: tuple[str, ...] = get_args(ModelDtype)


@dataclass
class SceneConfig:
    """Where the world comes from: ``source`` names a registered kind (a procedural
    household, a scene JSON file, a mesh); ``seed`` seeds the procedural household and the
    questions generated for a scene that has no questions file beside it."""

    variants: ClassVar[Variants] = Variants("scene", "source", default="procedural")

    source: str = ""  # the variant's registered name (filled in)
    seed: int = 0

    def __post_init__(self) -> None:
        self.source = self.variants.settle(self)

    def source_path(self) -> str:
        """The file or directory the world is read from ("" for a generated one); its
        questions file, if any, lies beside it (``x.json`` -> ``x.questions.json``)."""
        return ""


@SceneConfig.variants.register("procedural")
@dataclass
class ProceduralScene(SceneConfig):
    """A household generated from ``seed``, of ``size`` small (<150 m²), medium or large (>=250 m²)."""

    size: SceneSize = "small"

    def __post_init__(self) -> None:
        super().__post_init__()
        need(
            self.size in get_args(SceneSize),
            "scene.size",
            f"one of small (<150 m²), medium, large (>=250 m²); got {self.size!r}",
        )


@dataclass
class _SceneFromPath(SceneConfig):
    path: str = ""

    def __post_init__(self) -> None:
        super().__post_init__()
        need(bool(self.path), "scene.path", f"required when scene.source = {self.source!r}")

    def source_path(self) -> str:
        return self.path


@SceneConfig.variants.register("file")
@dataclass
class FileScene(_SceneFromPath):
    """A ``commcp-scene/1`` scene file (``path``), box-rendered."""


@SceneConfig.variants.register("mesh")
@dataclass
class MeshScene(_SceneFromPath):
    """A mesh scene (``path``: a directory or ``.semantic.glb``), rendered from its triangles."""


@dataclass
class ModelConfig:
    """One model role served by inference workers; ``backend`` names a registered kind.
    ``path``: what the backend loads (a model directory or GGUF file; the oracle's profile file)."""

    variants: ClassVar[Variants] = Variants("models.*", "backend", default="oracle")

    name: str = "oracle"
    backend: str = ""  # the variant's registered name (filled in)
    path: str = ""
    timeout_s: float = 120.0
    send_image: bool = False
    # how long an agent waits for a live replica: at its start (a model loading) and per query (one restarting)
    replica_wait_s: float = 60.0

    def __post_init__(self) -> None:
        self.backend = self.variants.settle(self)
        need(bool(self.name), "models.*.name", "must not be empty")
        need(self.timeout_s > 0, "models.*.timeout_s", f"> 0, got {self.timeout_s}")
        need(self.replica_wait_s >= 0, "models.*.replica_wait_s", f">= 0, got {self.replica_wait_s}")

    def backend_options(self) -> dict[str, Any]:
        """The keyword options the worker builds this backend with
        (:func:`inference_worker.backends.create_backend`)."""
        return {"model": self.path} if self.path else {}

    def local_options(self) -> dict[str, Any]:
        """A local model's options: what to load (``path``, None for the shipped model), its
        ``name``, and every key of its own kind, under the key's name."""
        shared = {f.name for f in dataclasses.fields(ModelConfig)}
        own = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in shared}
        return {"model": self.path or None, "name": self.name, **own}


@ModelConfig.variants.register("oracle")
@dataclass
class OracleModel(ModelConfig):
    """The simulated model (:mod:`inference_worker.backends.oracle`): its profile is ``name``'s,
    or the file at ``path``."""

    def backend_options(self) -> dict[str, Any]:
        return {"name": self.name, "path": self.path or None}


@ModelConfig.variants.register("transformers")
@dataclass
class TransformersModel(ModelConfig):
    """A local Hugging Face model. ``device`` ``auto`` is CUDA when the worker's host has it,
    else the CPU; ``threads`` 0 is the worker's default ($OMP_NUM_THREADS, else the cores less one)."""

    device: str = "auto"
    dtype: ModelDtype = "float32"
    threads: int = 0
    prefix_cache: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        need(0 <= self.threads <= 1024, "models.*.threads", f"0..1024 (0: the worker's default), got {self.threads}")
        need(
            re.fullmatch(r"auto|cpu|mps|cuda(:\d+)?", self.device) is not None,
            "models.*.device",
            f"auto, cpu, mps, cuda or cuda:N; got {self.device!r}",
        )
        need(
            self.dtype in MODEL_DTYPES,
            "models.*.dtype",
            f"one of {', '.join(MODEL_DTYPES)}; got {self.dtype!r}",
        )

    def backend_options(self) -> dict[str, Any]:
        return self.local_options()


VLLM_DEVICE = r"auto|cpu|cuda(:\d+)?"
SingleProcess = Literal["auto", "yes", "no"]


@ModelConfig.variants.register("vllm")
@dataclass
class VllmModel(ModelConfig):
    """A model served by vLLM in the worker process (docs/vllm.md). ``path``: a model
    directory (``commcp models convert``), a ``.gguf`` file converted once into the model
    cache, or "" for the shipped SmolLM2. ``threads`` 0: vLLM's default; ``reserved_cpus``:
    the cores vLLM keeps for its scheduler on a CPU (``VLLM_CPU_NUM_OF_RESERVED_CPU``);
    ``single_process`` (default on a CPU): the engine in the worker's own process
    (``VLLM_ENABLE_V1_MULTIPROCESSING=0``, no engine processes to orphan); ``state_dir``:
    where vLLM's caches and sockets go ("": a directory of the worker's own under the
    system's temporary directory)."""

    device: str = "auto"
    dtype: ModelDtype = "float32"
    threads: int = 0
    reserved_cpus: int = 0
    tensor_parallel_size: int = 1
    gpu_memory_utilization: float = 0.9
    cpu_kv_cache_gib: int = 1  # on a CPU: the KV cache's size (vLLM's own default takes most of the memory)
    block_size: int = 32
    prefix_cache: bool = True
    enforce_eager: bool = True
    single_process: SingleProcess = "auto"  # auto: on a CPU
    max_model_len: int = 2048
    state_dir: str = ""

    def __post_init__(self) -> None:
        super().__post_init__()
        need(
            re.fullmatch(VLLM_DEVICE, self.device) is not None,
            "models.*.device",
            f"auto, cpu, cuda or cuda:N; got {self.device!r}",
        )
        need(self.dtype in MODEL_DTYPES, "models.*.dtype", f"one of {', '.join(MODEL_DTYPES)}; got {self.dtype!r}")
        need(0 <= self.threads <= 1024, "models.*.threads", f"0..1024 (0: vLLM's default), got {self.threads}")
        need(0 <= self.reserved_cpus <= 64, "models.*.reserved_cpus", f"0..64, got {self.reserved_cpus}")
        need(
            1 <= self.tensor_parallel_size <= 64,
            "models.*.tensor_parallel_size",
            f"1..64, got {self.tensor_parallel_size}",
        )
        need(
            0.0 < self.gpu_memory_utilization <= 1.0,
            "models.*.gpu_memory_utilization",
            f"in (0, 1], got {self.gpu_memory_utilization}",
        )
        need(1 <= self.cpu_kv_cache_gib <= 1024, "models.*.cpu_kv_cache_gib", f"1..1024, got {self.cpu_kv_cache_gib}")
        need(self.block_size in (16, 32, 64, 128), "models.*.block_size", f"16, 32, 64 or 128; got {self.block_size}")
        need(
            self.single_process in get_args(SingleProcess),
            "models.*.single_process",
            f"auto, yes or no; got {self.single_process!r}",
        )
        need(self.max_model_len >= 64, "models.*.max_model_len", f">= 64, got {self.max_model_len}")

    def backend_options(self) -> dict[str, Any]:
        return self.local_options()


ModelRole = Literal["llm", "vlm"]
MODEL_ROLES: tuple[str, ...] = get_args(ModelRole)


@dataclass
class ModelsConfig:
    """``llm``: relevance reasoning (CommCP messages); ``vlm``: answers, relevance, values."""

    llm: ModelConfig = field(default_factory=OracleModel)
    vlm: ModelConfig = field(default_factory=OracleModel)
    replicas: int = 1

    def __post_init__(self) -> None:
        need(1 <= self.replicas <= 32, "models.replicas", f"1..32, got {self.replicas}")

    def role(self, role: str) -> ModelConfig:
        """The model of ``role`` (``llm`` or ``vlm``)."""
        need(role in MODEL_ROLES, "role", f"llm or vlm, got {role!r}")
        model: ModelConfig = getattr(self, role)
        return model
