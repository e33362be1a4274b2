"""vLLM backend (``models.<role>.backend = "vllm"``): the engine runs under the worker process.

``choice``: the chat prompt is rendered and tokenised exactly as the transformers backend
does (:class:`~inference_worker.backends.option_tokens.OptionTokens`: the same option
tokens, the same refusal of multi-token options), sent as token ids, and vLLM returns the
next token's log-probs of the option tokens only
(``SamplingParams(max_tokens=1, temperature=0, logprobs=len(ids), logprob_token_ids=ids)``),
renormalised over the options. A batch is one ``LLM.generate`` call, so vLLM's scheduler
batches it; prefix caching reuses the shared prompt head (``block_size`` 32: vLLM's CPU
default of 128 gives no hit on prompts shorter than 128 tokens).

``generate``: seeded per item (``SamplingParams.seed``), greedy at temperature 0.

Image-text models (a ``vision_config`` in the directory's ``config.json``: Idefics3 / SmolVLM,
PaliGemma and the others vLLM serves): a query with an image goes as the processor's chat
text (the image first in the last user turn, as the transformers backend renders it) with
the image as vLLM's ``multi_modal_data``; vLLM's processor expands the image tokens. A query
without an image goes as token ids, as for a text model.

vLLM is imported when the backend is built, never at import time: the project's default
install has no vLLM, and ``create_backend("vllm")`` there is a one-line CommCPError. See
docs/vllm.md for installing the extra and converting the shipped GGUF.
"""

from __future__ import annotations

import atexit
import importlib.util
import logging
import math
import os
import shutil
import tempfile
import threading
from pathlib import Path
from typing import Any

import numpy as np

from commcp_runtime.errors import CommCPError
from inference_worker.backends.base import (
    ChoiceItem,
    GenerateItem,
    Message,
    register_backend,
    validate_choice_item,
    validate_generate_item,
)
from inference_worker.backends.option_tokens import OptionTokens
from inference_worker.backends.vllm_model import check_model_dir
from inference_worker.reaper import start_reaper, stop_reaper

UNIFORM_TOL = 1e-3  # option log-probs this close to -ln(vocab): an engine serving no weights
LOG = logging.getLogger(__name__)
UNIX_PATH_MAX = 107  # the longest path a Unix socket binds (sun_path's 108 bytes, NUL included)
SOCKET_NAME = 37  # what vLLM appends to VLLM_RPC_BASE_PATH: "/" and a uuid4 (multiprocessing's are shorter)


def require_vllm() -> None:
    """A one-line CommCPError saying how to install vLLM, where it is not installed."""
    if importlib.util.find_spec("vllm") is None:
        raise CommCPError(
            "backend vllm: vLLM is not installed; install the extra: pip install -e '.[vllm]' (docs/vllm.md)"
        )


def import_vllm() -> Any:
    """The ``vllm`` module, or a one-line CommCPError saying how to install it."""
    require_vllm()
    try:
        import vllm
    except ImportError as exc:
        raise CommCPError(f"backend vllm: vLLM does not import ({exc}); see docs/vllm.md") from None
    return vllm


def model_directory(model: str | None) -> Path:
    """The model directory to serve: ``model`` itself, or a ``.gguf`` file (None: the shipped
    SmolLM2) converted once into the model cache (``$COMMCP_MODEL_CACHE``)."""
    from inference_worker.backends.model_files import default_cache_root, default_model
    from inference_worker.backends.vllm_model import convert_gguf

    if model is not None and not model.endswith(".gguf"):
        path = Path(model).expanduser()
        check_model_dir(path)
        return path
    if model:
        gguf = Path(model).expanduser()
    else:
        folder, file = default_model()
        gguf = folder / file
    if not gguf.is_file():
        raise CommCPError(f"backend vllm: no GGUF file {gguf}")
    stat = gguf.stat()
    target = default_cache_root() / f"vllm-{gguf.stem}-{stat.st_size}-{stat.st_mtime_ns}"
    if not (target / "config.json").is_file():
        try:
            convert_gguf(target, gguf)
        except CommCPError:
            if not (target / "config.json").is_file():  # not a lost race with another replica
                raise
    check_model_dir(target)
    return target


def sockets_fit(directory: Path) -> bool:
    """Whether the sockets vLLM makes in ``directory`` have paths a Unix socket can bind."""
    return len(os.fsencode(directory)) + SOCKET_NAME <= UNIX_PATH_MAX


def sockets_dir(state: Path, fallback: Path = Path("/tmp")) -> Path:
    """The directory for vLLM's sockets, made here: ``state/sockets`` where its sockets' paths
    fit in 107 bytes, else a new short directory under ``fallback`` (said in the log). A deep
    run directory would otherwise fail the engine's start, or hang its processes."""
    inside = state / "sockets"
    if sockets_fit(inside):
        inside.mkdir(parents=True, exist_ok=True)
        return inside
    if fallback.is_dir() and sockets_fit(fallback / "commcp-vllm-xxxxxxxx"):
        short = Path(tempfile.mkdtemp(prefix="commcp-vllm-", dir=fallback))
        LOG.warning("vLLM's sockets go to %s: under %s their paths would pass %d bytes", short, state, UNIX_PATH_MAX)
        return short
    raise CommCPError(
        f"backend vllm: the sockets under {inside} would pass the {UNIX_PATH_MAX}-byte limit of a Unix "
        f"socket's path, and {fallback} is no short directory to use instead; set models.<role>.state_dir "
        "to a shorter path"
    )


def engine_environment(state: Path, sockets: Path, threads: int, reserved_cpus: int, kv_gib: int) -> dict[str, str]:
    """The environment vLLM reads: its caches under ``state``, its sockets (and its processes'
    temporary files) in ``sockets``, no usage report, the CPU threads it binds and the cores it
    keeps for its scheduler."""
    env = {
        "VLLM_NO_USAGE_STATS": "1",
        "DO_NOT_TRACK": "1",
        "VLLM_CACHE_ROOT": str(state / "cache"),
        "TORCHINDUCTOR_CACHE_DIR": str(state / "inductor"),
        "VLLM_RPC_BASE_PATH": str(sockets),
        "TMPDIR": str(sockets),
        "VLLM_CPU_NUM_OF_RESERVED_CPU": str(reserved_cpus),
        "VLLM_CPU_KVCACHE_SPACE": str(kv_gib),
    }
    if threads > 0:
        cores = sorted(os.sched_getaffinity(0))[:threads]
        env["VLLM_CPU_OMP_THREADS_BIND"] = ",".join(str(c) for c in cores)
    return env


def renormalise(logprobs: list[float]) -> list[float]:
    """Softmax of the option tokens' log-probs (what they are given that one of them comes)."""
    top = max(logprobs)
    weights = [math.exp(lp - top) for lp in logprobs]
    total = sum(weights)
    return [w / total for w in weights]


def check_not_uniform(logprobs: list[float], vocab: int, model: str) -> None:
    """Refuse log-probs that are all ``-ln(vocab)``: vLLM loaded a directory whose weights it
    did not find (e.g. a tied embedding saved as ``lm_head`` only) and computes nothing."""
    uniform = -math.log(vocab)
    if all(abs(lp - uniform) < UNIFORM_TOL for lp in logprobs):
        raise CommCPError(
            f"backend vllm: model {model} gives every token log-prob {uniform:.2f} = -ln({vocab}) "
            "(a uniform distribution: its weights were not loaded); convert it with `commcp models convert`"
        )


@register_backend("vllm")
class VllmBackend:
    """A causal LM or image-text model served by a vLLM engine in (or, with ``single_process``
    no, under) this process."""

    is_oracle = False

    def __init__(
        self,
        model: str | None = None,
        name: str | None = None,
        device: str = "auto",
        dtype: str = "float32",
        threads: int = 0,
        reserved_cpus: int = 0,
        tensor_parallel_size: int = 1,
        gpu_memory_utilization: float = 0.9,
        cpu_kv_cache_gib: int = 1,
        block_size: int = 32,
        prefix_cache: bool = True,
        enforce_eager: bool = True,
        single_process: str = "auto",
        max_model_len: int = 2048,
        state_dir: str = "",
    ) -> None:
        require_vllm()  # before the environment is changed for it
        directory = model_directory(model)
        self.name = name or directory.name
        self.vision = "vision_config" in check_model_dir(directory)
        self._state, self._own_state = _state_dir(state_dir)
        vllm = self._prepare(device, threads, reserved_cpus, cpu_kv_cache_gib, single_process)
        self._sampling = vllm.SamplingParams
        self.llm: Any = vllm.LLM(
            model=str(directory),
            dtype=dtype,
            tensor_parallel_size=tensor_parallel_size,
            gpu_memory_utilization=gpu_memory_utilization,
            block_size=block_size,
            enable_prefix_caching=prefix_cache,
            enforce_eager=enforce_eager,
            max_model_len=max_model_len,
            seed=0,
            **({"limit_mm_per_prompt": {"image": 1}} if self.vision else {}),
        )
        self._load_tokens(directory)
        self._lock, self._closed = threading.Lock(), False  # the engine serves one call at a time
        self._at_exit()

    def _load_tokens(self, directory: Path) -> None:
        """The engine's tokenizer and vocabulary, the option-token rule, an image-text model's processor."""
        self.tokenizer: Any = self.llm.get_tokenizer()
        self.processor: Any = _processor(directory) if self.vision else None
        self.vocab = int(self.llm.llm_engine.model_config.get_vocab_size())
        self.options = OptionTokens(self.tokenizer, self.name)

    def _at_exit(self) -> None:
        """Close at the interpreter's exit, then remove the directories (atexit runs last-in
        first): torch and vLLM keep paths under them for the process's life (inductor's
        precompiled headers under TMPDIR), which a later engine in this process would miss."""
        atexit.register(_remove, self._sockets, *([self._state] if self._own_state else []))
        atexit.register(self.close)

    def _prepare(self, device: str, threads: int, reserved_cpus: int, kv_gib: int, single_process: str) -> Any:
        """Set vLLM's environment (it reads it when it uses it, not at import); the module."""
        self._sockets = sockets_dir(self._state)
        env = engine_environment(self._state, self._sockets, threads, reserved_cpus, kv_gib)
        env["VLLM_ENABLE_V1_MULTIPROCESSING"] = ""  # set below, once the platform is known
        self._saved_env = {k: os.environ.get(k) for k in env}  # put back on close
        os.environ.update(env)
        os.environ.setdefault("VLLM_LOGGING_LEVEL", "WARNING")  # a worker's log: no engine banner per start
        tempfile.tempdir = None  # re-read TMPDIR
        vllm = import_vllm()
        logging.getLogger("vllm.v1.worker.cpu_worker").addFilter(_quiet_thread_warning)
        platform = self._check_device(vllm, device)
        one = single_process == "yes" or (single_process == "auto" and platform == "cpu")
        os.environ["VLLM_ENABLE_V1_MULTIPROCESSING"] = "0" if one else "1"
        # vLLM's engine processes outlive a worker killed with SIGKILL: the reaper kills them then.
        self._reaper = None if one else start_reaper()
        from vllm.inputs import TokensPrompt

        self._tokens_prompt = TokensPrompt
        return vllm

    @staticmethod
    def _check_device(vllm: Any, device: str) -> str:
        """The platform vLLM runs on (``cpu``, ``cuda``); CommCPError when ``device`` names another."""
        from vllm.platforms import current_platform

        platform = str(current_platform.device_type)
        if device.split(":")[0] not in ("auto", platform):
            raise CommCPError(f"backend vllm: device {device!r}, but this vLLM build runs on {platform!r}")
        return platform

    def prompt_text(self, messages: tuple[Message, ...], with_image: bool = False) -> str:
        """The chat prompt ending with the assistant's generation prompt (as transformers'):
        an image-text model's through its processor (the image placeholder unexpanded)."""
        if self.processor is not None:
            from inference_worker.backends.image_text import chat_parts

            parts = chat_parts(messages, with_image)
            return str(self.processor.apply_chat_template(parts, add_generation_prompt=True))
        chat = [{"role": r, "content": c} for r, c in messages]
        return str(self.tokenizer.apply_chat_template(chat, add_generation_prompt=True, tokenize=False))

    def _request(self, messages: tuple[Message, ...], image: np.ndarray | None) -> tuple[Any, str, list[int] | None]:
        """(what vLLM is sent, the prompt text, its token ids): token ids, or for a query with
        an image the text and the image (vLLM expands the image tokens itself; the option
        tokens' rule tokenises the text only when its memo misses)."""
        if image is not None and not self.vision:
            raise CommCPError(f"backend vllm: model {self.name} is text-only; it cannot answer a query with an image")
        text = self.prompt_text(messages, image is not None)
        if image is None:
            seq = self.options.encode(text)
            return self._tokens_prompt(prompt_token_ids=seq), text, seq
        from PIL import Image

        return {"prompt": text, "multi_modal_data": {"image": Image.fromarray(image)}}, text, None

    def choice_batch(self, items: list[ChoiceItem]) -> list[list[float]]:
        """The option tokens' next-token probabilities, renormalised, in one engine call."""
        for item in items:
            validate_choice_item(item)
        requests = [self._request(item.messages, item.image) for item in items]
        option_ids = [
            self.options.ids(text, it.options, seq) for (_, text, seq), it in zip(requests, items, strict=True)
        ]
        params = [
            self._sampling(max_tokens=1, temperature=0.0, logprobs=len(ids), logprob_token_ids=ids)
            for ids in option_ids
        ]
        outputs = self._generate([r[0] for r in requests], params)
        rows = []
        for out, ids in zip(outputs, option_ids, strict=True):
            found = out.outputs[0].logprobs[0]
            logprobs = [float(found[i].logprob) for i in ids]
            check_not_uniform(logprobs, self.vocab, self.name)
            rows.append(renormalise(logprobs))
        return rows

    def generate_batch(self, items: list[GenerateItem]) -> list[str]:
        """Each item decoded with its own seed (greedy at temperature 0), in one engine call."""
        for item in items:
            validate_generate_item(item)
        prompts = [self._request(it.messages, it.image)[0] for it in items]
        params = [
            self._sampling(max_tokens=it.max_new_tokens, temperature=it.temperature, seed=it.seed) for it in items
        ]
        return [str(out.outputs[0].text).strip() for out in self._generate(prompts, params)]

    def _generate(self, prompts: list[Any], params: list[Any]) -> list[Any]:
        with self._lock:
            if self._closed:
                raise CommCPError(f"backend vllm: model {self.name} is shut down")
            return list(self.llm.generate(prompts, params, use_tqdm=False))

    def close(self) -> None:
        """Shut the engine (and its processes, if any) down and put the environment back; its
        directories are removed at the interpreter's exit."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            core = getattr(getattr(self.llm, "llm_engine", None), "engine_core", None)
            if core is not None:
                core.shutdown()
            self.llm = None
            stop_reaper(self._reaper)
        for key, value in self._saved_env.items():  # TMPDIR above all: its directory goes now
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
        tempfile.tempdir = None


def _quiet_thread_warning(record: logging.LogRecord) -> bool:
    """Drop vLLM's CPU warning that it ignores ``torch.set_num_threads`` (its binding replaces
    that function with one that warns: a line per call of anything that sets threads)."""
    return "set_num_threads" not in record.getMessage()


def _state_dir(state_dir: str) -> tuple[Path, bool]:
    """(the directory for vLLM's caches and sockets, whether it is ours to remove)."""
    if state_dir:
        return Path(state_dir).expanduser(), False
    return Path(tempfile.mkdtemp(prefix="commcp-vllm-")), True


def _remove(*directories: Path) -> None:
    for directory in directories:
        shutil.rmtree(directory, ignore_errors=True)


def _processor(directory: Path) -> Any:
    """The image-text model's Hugging Face processor (its chat template renders image parts)."""
    from transformers import AutoProcessor

    return AutoProcessor.from_pretrained(str(directory))  # type: ignore[no-untyped-call]
