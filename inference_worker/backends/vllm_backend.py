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


def engine_environment(state: Path, threads: int, reserved_cpus: int, kv_gib: int) -> dict[str, str]:
    """The environment vLLM reads: its caches and sockets under ``state``, no usage report,
    the CPU threads it binds and the cores it keeps for its scheduler."""
    env = {
        "VLLM_NO_USAGE_STATS": "1",
        "DO_NOT_TRACK": "1",
        "VLLM_CACHE_ROOT": str(state / "cache"),
        "TORCHINDUCTOR_CACHE_DIR": str(state / "inductor"),
        "VLLM_RPC_BASE_PATH": str(state / "sockets"),
        "TMPDIR": str(state / "sockets"),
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
    """A causal LM served by a vLLM engine in (or, with ``single_process`` no, under) this process."""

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
        )
        self.tokenizer: Any = self.llm.get_tokenizer()
        self.vocab = int(self.llm.llm_engine.model_config.get_vocab_size())
        self.options = OptionTokens(self.tokenizer, self.name)
        self._lock, self._closed = threading.Lock(), False  # the engine serves one call at a time
        atexit.register(self.close)

    def _prepare(self, device: str, threads: int, reserved_cpus: int, kv_gib: int, single_process: str) -> Any:
        """Set vLLM's environment (it reads it when it uses it, not at import); the module."""
        env = engine_environment(self._state, threads, reserved_cpus, kv_gib)
        env["VLLM_ENABLE_V1_MULTIPROCESSING"] = ""  # set below, once the platform is known
        self._saved_env = {k: os.environ.get(k) for k in env}  # put back on close
        os.environ.update(env)
        os.environ.setdefault("VLLM_LOGGING_LEVEL", "WARNING")  # a worker's log: no engine banner per start
        (self._state / "sockets").mkdir(parents=True, exist_ok=True)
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

    def prompt_text(self, messages: tuple[Message, ...]) -> str:
        """The chat prompt ending with the assistant's generation prompt (as transformers')."""
        chat = [{"role": r, "content": c} for r, c in messages]
        return str(self.tokenizer.apply_chat_template(chat, add_generation_prompt=True, tokenize=False))

    def choice_batch(self, items: list[ChoiceItem]) -> list[list[float]]:
        """The option tokens' next-token probabilities, renormalised, in one engine call."""
        for item in items:
            validate_choice_item(item)
            _no_image(item.image, self.name)
        prompts = [self.prompt_text(item.messages) for item in items]
        seqs = [self.options.encode(p) for p in prompts]
        option_ids = [self.options.ids(p, it.options, s) for p, s, it in zip(prompts, seqs, items, strict=True)]
        params = [
            self._sampling(max_tokens=1, temperature=0.0, logprobs=len(ids), logprob_token_ids=ids)
            for ids in option_ids
        ]
        outputs = self._generate(seqs, params)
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
            _no_image(item.image, self.name)
        seqs = [self.options.encode(self.prompt_text(it.messages)) for it in items]
        params = [
            self._sampling(max_tokens=it.max_new_tokens, temperature=it.temperature, seed=it.seed) for it in items
        ]
        return [str(out.outputs[0].text).strip() for out in self._generate(seqs, params)]

    def _generate(self, seqs: list[list[int]], params: list[Any]) -> list[Any]:
        prompts = [self._tokens_prompt(prompt_token_ids=s) for s in seqs]
        with self._lock:
            if self._closed:
                raise CommCPError(f"backend vllm: model {self.name} is shut down")
            return list(self.llm.generate(prompts, params, use_tqdm=False))

    def close(self) -> None:
        """Shut the engine (and its processes, if any) down; remove the sockets directory."""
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
        shutil.rmtree(self._state / "sockets", ignore_errors=True)
        if self._own_state:
            shutil.rmtree(self._state, ignore_errors=True)


def _quiet_thread_warning(record: logging.LogRecord) -> bool:
    """Drop vLLM's CPU warning that it ignores ``torch.set_num_threads`` (its binding replaces
    that function with one that warns: a line per call of anything that sets threads)."""
    return "set_num_threads" not in record.getMessage()


def _state_dir(state_dir: str) -> tuple[Path, bool]:
    """(the directory for vLLM's caches and sockets, whether it is ours to remove)."""
    if state_dir:
        return Path(state_dir).expanduser(), False
    return Path(tempfile.mkdtemp(prefix="commcp-vllm-")), True


def _no_image(image: object, name: str) -> None:
    if image is not None:
        raise CommCPError(f"backend vllm: model {name} is served text-only; it cannot answer a query with an image")
