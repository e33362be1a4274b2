"""Hugging Face ``transformers`` backend: a local model directory or a GGUF file, no network.

Text models (``AutoModelForCausalLM``) are served batched: prompts are rendered with the
tokenizer's chat template (``add_generation_prompt=True``), left padded, and run with an
attention mask and mask-derived position ids, so a batch gives the same numbers as its
items run one by one (within float tolerance).

``choice``: the logits of the first generated token, restricted to each option's token
(the token the model would emit right after the generation prompt, e.g. ``"A"``), then
softmax over the options. An option that is not exactly one token there is refused.

``generate``: a KV-cached decoding loop of our own, so that every item samples from its
own ``torch.Generator`` seeded by the item's seed (inverse-CDF with one uniform draw per
step): batching does not change an item's result. Greedy when ``temperature == 0``.

Image-text models (``AutoModelForImageTextToText`` + ``AutoProcessor``, chosen when the
directory's ``config.json`` has a ``vision_config``) are served batched too, with the same
``choice`` and ``generate`` semantics and an optional image per query
(:mod:`inference_worker.backends.image_text`).

``device``: ``auto`` (CUDA when available, else CPU), ``cpu``, ``cuda``, ``cuda:N``;
``dtype``: ``float32`` (default), ``bfloat16`` or ``float16`` (half precision on a GPU).
"""

from __future__ import annotations

import inspect
import json
import logging
import os
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")

import numpy as np
import torch
from transformers import (
    AutoModelForCausalLM,
    AutoModelForImageTextToText,
    AutoProcessor,
    AutoTokenizer,
)

from commcp_runtime.errors import CommCPError
from inference_worker.backends.base import (
    ChoiceItem,
    GenerateItem,
    Message,
    register_backend,
    validate_choice_item,
    validate_generate_item,
)
from inference_worker.backends.image_text import ImageTextModel, pick_token, softmax_at
from inference_worker.backends.model_files import (
    convert_gguf_cached,
    default_cache_root,
    loading_line,
    quiet_loading,
    resolve_model,
)
from inference_worker.backends.option_tokens import OptionTokens
from inference_worker.backends.prefix_cache import PrefixCache, prefix_choice_logits

DTYPES = ("float32", "bfloat16", "float16")
log = logging.getLogger(__name__)


def is_image_text_model(directory: Path) -> bool:
    """True when the model directory's config describes an image-text model."""
    config = directory / "config.json"
    if not config.is_file():
        return False
    try:
        data = json.loads(config.read_text())
    except (OSError, ValueError) as exc:
        raise CommCPError(f"cannot read {config}: {exc}") from exc
    return isinstance(data, dict) and "vision_config" in data


def set_threads(threads: int = 0) -> int:
    """Set torch's intra-op thread count: ``threads`` when > 0, else ``$OMP_NUM_THREADS`` when
    set, else one less than the cores this process may run on (at least 1). Returns it.

    The spare core is for the worker's event loop and Zenoh threads and the processes beside
    it (sim, agents): OpenMP threads that wait at a barrier for a descheduled sibling make a
    forward pass on busy cores several times slower than one thread (docs/architecture.md).
    """
    if threads <= 0:
        env = os.environ.get("OMP_NUM_THREADS", "")
        threads = int(env) if env.isdigit() and int(env) > 0 else max(1, len(os.sched_getaffinity(0)) - 1)
    if torch.get_num_threads() != threads:
        torch.set_num_threads(threads)
    return threads


def pick_device(device: str) -> torch.device:
    """``"auto"``: CUDA when available, else CPU."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


@dataclass
class _Batch:
    ids: torch.Tensor  # (B, L) left padded
    mask: torch.Tensor  # (B, L) 1 for tokens, 0 for padding
    positions: torch.Tensor  # (B, L)


@register_backend("transformers")
class TransformersBackend:
    """A local Hugging Face causal LM or image-text model, served in batches."""

    is_oracle = False

    def __init__(
        self,
        model: str | None = None,
        gguf_file: str | None = None,
        device: str = "auto",
        dtype: str = "float32",
        name: str | None = None,
        cache_converted: bool = True,
        prefix_cache: bool = True,
        threads: int = 0,
    ) -> None:
        set_threads(threads)
        directory, gguf = resolve_model(model, gguf_file)
        self.name = name or (Path(gguf).stem if gguf else directory.name)
        if dtype not in DTYPES:
            raise CommCPError(f"unknown dtype {dtype!r}; one of {', '.join(DTYPES)}")
        cache_root = default_cache_root() if gguf is not None and cache_converted else None
        log.info("%s", loading_line(self.name, directory, gguf, cache_root))
        with quiet_loading():
            if gguf is not None and cache_root is not None:
                directory, gguf = convert_gguf_cached(directory, gguf, cache_root), None
            self.device = pick_device(device)
            self.vision = gguf is None and is_image_text_model(directory)
            self._load(directory, gguf, getattr(torch, dtype))
        self.pad_id = self._pad_id()
        self.stop_ids = self._stop_ids()
        self.image_text = (
            ImageTextModel(self.processor, self.model, self.device, self.stop_ids, self.pad_id) if self.vision else None
        )
        params = inspect.signature(self.model.forward).parameters
        self._cache_kwarg = "cache" if "cache" in params else "past_key_values"
        self._keep_kwarg: dict[str, int] = {"logits_to_keep": 1} if "logits_to_keep" in params else {}
        reuse = prefix_cache and not self.vision and bool(self._keep_kwarg)
        self.prefix_cache: PrefixCache | None = PrefixCache() if reuse else None
        self._lock = threading.Lock()  # one forward pass at a time
        self.options = OptionTokens(self.tokenizer, self.name)

    def _load(self, directory: Path, gguf: str | None, dtype: torch.dtype) -> None:
        kwargs: dict[str, Any] = {"gguf_file": gguf} if gguf else {}
        auto_model: Any = AutoModelForImageTextToText if self.vision else AutoModelForCausalLM
        processor: Any = AutoProcessor if self.vision else None
        self.processor: Any = processor.from_pretrained(directory) if processor else None
        self.tokenizer: Any = (
            self.processor.tokenizer
            if self.processor is not None
            else AutoTokenizer.from_pretrained(directory, **kwargs)
        )
        self.model: Any = auto_model.from_pretrained(directory, dtype=dtype, **kwargs)
        self.model.to(self.device)
        self.model.eval()

    def _pad_id(self) -> int:
        pad = self.tokenizer.pad_token_id
        pad = self.tokenizer.eos_token_id if pad is None else pad
        return int(pad or 0)

    def _stop_ids(self) -> frozenset[int]:
        ids = {self.tokenizer.eos_token_id}
        eos = getattr(self.model.generation_config, "eos_token_id", None)
        ids |= set(eos) if isinstance(eos, list) else {eos}
        return frozenset(int(i) for i in ids if i is not None)

    # ---- prompts and option tokens -------------------------------------------------

    def prompt_text(self, messages: tuple[Message, ...], with_image: bool = False) -> str:
        """The chat prompt ending with the assistant's generation prompt."""
        if self.image_text is not None:
            return self.image_text.prompt_text(messages, with_image)
        chat = [{"role": r, "content": c} for r, c in messages]
        text = self.tokenizer.apply_chat_template(chat, add_generation_prompt=True, tokenize=False)
        return str(text)

    def _encode(self, text: str) -> list[int]:
        return self.options.encode(text)

    def option_token_ids(self, prompt: str, options: tuple[str, ...]) -> list[int]:
        """Each option's token as generated right after ``prompt``; refuse multi-token ones."""
        return self.options.ids(prompt, options)

    def _left_pad(self, sequences: list[list[int]]) -> _Batch:
        width = max(len(s) for s in sequences)
        ids = torch.full((len(sequences), width), self.pad_id, dtype=torch.long)
        mask = torch.zeros((len(sequences), width), dtype=torch.long)
        for row, seq in enumerate(sequences):
            ids[row, width - len(seq) :] = torch.tensor(seq, dtype=torch.long)
            mask[row, width - len(seq) :] = 1
        positions = (mask.cumsum(dim=1) - 1).clamp(min=0)
        return _Batch(ids.to(self.device), mask.to(self.device), positions.to(self.device))

    def _check_image(self, image: np.ndarray | None) -> None:
        if image is not None and not self.vision:
            raise CommCPError(
                f"model {self.name} is text-only; it cannot answer a query with an image "
                "(configure an image-text model for VLM prompts)"
            )

    # ---- choice --------------------------------------------------------------------

    def choice_batch(self, items: list[ChoiceItem]) -> list[list[float]]:
        """Softmax over each item's option tokens at the first generated position."""
        for item in items:
            validate_choice_item(item)
            self._check_image(item.image)
        if self.image_text is not None:
            with self._lock, torch.inference_mode():
                return self.image_text.choice(items, self.option_token_ids)
        prompts = [self.prompt_text(item.messages) for item in items]
        seqs = [self._encode(p) for p in prompts]
        option_ids = [self.options.ids(p, it.options, s) for p, s, it in zip(prompts, seqs, items, strict=True)]
        with self._lock, torch.inference_mode():
            last = self._last_logits(seqs).float().cpu()
        return [softmax_at(last[row], ids) for row, ids in enumerate(option_ids)]

    def _last_logits(self, seqs: list[list[int]]) -> torch.Tensor:
        """(B, V) logits after each sequence: through the prefix cache where it applies."""
        if self.prefix_cache is not None:
            reused = prefix_choice_logits(self.model, self.prefix_cache, seqs, self.pad_id, self.device)
            if reused is not None:
                return reused
        batch = self._left_pad(seqs)
        out = self.model(
            input_ids=batch.ids,
            attention_mask=batch.mask,
            position_ids=batch.positions,
            use_cache=False,
            **self._keep_kwarg,
        )
        logits: torch.Tensor = out.logits[:, -1, :]
        return logits

    # ---- generate ------------------------------------------------------------------

    def generate_batch(self, items: list[GenerateItem]) -> list[str]:
        """Decode each item with its own seed, batched."""
        for item in items:
            validate_generate_item(item)
            self._check_image(item.image)
        if self.image_text is not None:
            with self._lock, torch.inference_mode():
                return self.image_text.generate(items)
        batch = self._left_pad([self._encode(self.prompt_text(it.messages)) for it in items])
        with self._lock, torch.inference_mode():
            tokens = self._decode_loop(batch, items)
        return [self.tokenizer.decode(t, skip_special_tokens=True).strip() for t in tokens]

    def _decode_loop(self, batch: _Batch, items: list[GenerateItem]) -> list[list[int]]:
        state = _DecodeState(items)
        mask, positions = batch.mask, batch.positions
        out = self.model(input_ids=batch.ids, attention_mask=mask, position_ids=positions)
        for step in range(max(state.limits)):
            chosen = state.advance(out.logits[:, -1, :].float().cpu(), step, self)
            if all(state.done):
                break
            mask = torch.cat([mask, torch.ones_like(mask[:, :1])], dim=1)
            positions = positions[:, -1:] + 1
            next_ids = torch.tensor(chosen, dtype=torch.long, device=self.device)[:, None]
            cache = out.cache if hasattr(out, "cache") else out.past_key_values
            out = self.model(
                input_ids=next_ids,
                attention_mask=mask,
                position_ids=positions,
                **{self._cache_kwarg: cache},
            )
        return state.produced


class _DecodeState:
    """Per-row generators, limits, produced tokens and stop flags of one decoding batch."""

    def __init__(self, items: list[GenerateItem]) -> None:
        self.items = items
        self.generators = [torch.Generator().manual_seed(item.seed) for item in items]
        self.limits = [item.max_new_tokens for item in items]
        self.produced: list[list[int]] = [[] for _ in items]
        self.done = [False] * len(items)

    def advance(self, logits: torch.Tensor, step: int, backend: TransformersBackend) -> list[int]:
        """Pick each row's next token (every row draws, so RNG use is batch-independent)."""
        chosen = []
        for row, item in enumerate(self.items):
            token = pick_token(logits[row], item.temperature, self.generators[row])
            if not self.done[row]:
                stop = token in backend.stop_ids
                if not stop:
                    self.produced[row].append(token)
                self.done[row] = stop or step + 1 >= self.limits[row]
            chosen.append(backend.pad_id if self.done[row] else token)
        return chosen
