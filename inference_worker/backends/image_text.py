"""The image-text half of the ``transformers`` backend: a processor and an image-text model.

Chosen when a model directory's ``config.json`` has a ``vision_config`` (LLaVA-style models,
Idefics3 / SmolVLM, Qwen2-VL and others whose ``AutoProcessor`` renders a chat template with
an image part and expands the image token itself).

Batched like the text path: a batch's prompts are rendered with the processor's chat
template (the image, when the query has one, goes first in the last user message), run
through the processor together with their images, left padded with an attention mask.
Position ids are left to the model (RoPE depends on position differences only, so a
left-padded row gives the row's own numbers within float tolerance; models with their own
multimodal positions, such as Qwen2-VL, compute them from the mask). Prompts with and
without an image are run as separate sub-batches, so a processor never sees a mixed batch.

``choice``: the logits of the first generated token (``logits_to_keep=1`` where the model
takes it), restricted to each option's token, softmax over the options.

``generate``: ``model.generate`` with a fresh greedy generation config (the model's own
sampling defaults, repetition penalties and the like are not applied) and a logits
processor that picks each row's token itself: greedy at temperature 0, else one
inverse-CDF draw per step from the row's own ``torch.Generator`` seeded by the item's
seed. Every row draws at every step, so an item gives the same text in any batch. Rows
are decoded to the batch's largest ``max_new_tokens`` and cut at their own.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from transformers import GenerationConfig, LogitsProcessor, LogitsProcessorList

from inference_worker.backends.base import ChoiceItem, GenerateItem, Message

OptionIds = Callable[[str, tuple[str, ...]], list[int]]


def chat_parts(messages: tuple[Message, ...], with_image: bool) -> list[dict[str, Any]]:
    """Messages as a processor's chat: typed content parts, the image first in the last user turn."""
    chat: list[dict[str, Any]] = [{"role": r, "content": [{"type": "text", "text": c}]} for r, c in messages]
    if with_image:
        last_user = max(i for i, (r, _) in enumerate(messages) if r == "user")
        chat[last_user]["content"].insert(0, {"type": "image"})
    return chat


class SeededPick(LogitsProcessor):  # type: ignore[misc]
    """Chooses each row's next token with the row's own generator; every other token gets -inf."""

    def __init__(self, temperatures: Sequence[float], seeds: Sequence[int]) -> None:
        self.temperatures = list(temperatures)
        self.generators = [torch.Generator().manual_seed(int(s)) for s in seeds]

    def __call__(self, input_ids: torch.Tensor, scores: torch.Tensor) -> torch.Tensor:
        out = torch.full_like(scores, float("-inf"))
        cpu = scores.float().cpu()
        for row, (temperature, generator) in enumerate(zip(self.temperatures, self.generators, strict=True)):
            out[row, pick_token(cpu[row], temperature, generator)] = 0.0
        return out


def pick_token(logits: torch.Tensor, temperature: float, generator: torch.Generator) -> int:
    """Greedy at temperature 0, else one inverse-CDF draw from ``generator``."""
    if temperature == 0:
        return int(torch.argmax(logits))
    probs = torch.softmax(logits.double() / temperature, dim=0)
    u = torch.rand((), generator=generator, dtype=torch.float64)
    index = int(torch.searchsorted(torch.cumsum(probs, dim=0), u))
    return min(index, probs.numel() - 1)


def softmax_at(logits: torch.Tensor, ids: list[int]) -> list[float]:
    picked = logits[torch.tensor(ids, dtype=torch.long)].double()
    return [float(p) for p in torch.softmax(picked, dim=0)]


class ImageTextModel:
    """A processor and an image-text model, served in batches (one forward pass at a time)."""

    def __init__(self, processor: Any, model: Any, device: torch.device, stop_ids: frozenset[int], pad_id: int) -> None:
        self.processor, self.model, self.device = processor, model, device
        self.tokenizer: Any = processor.tokenizer
        self.tokenizer.padding_side = "left"
        if hasattr(processor, "padding_side"):
            processor.padding_side = "left"
        self.stop_ids, self.pad_id = stop_ids, pad_id
        self._keep_one = "logits_to_keep" in inspect.signature(model.forward).parameters

    def prompt_text(self, messages: tuple[Message, ...], with_image: bool) -> str:
        """The chat prompt (image placeholder unexpanded) ending with the generation prompt."""
        return str(self.processor.apply_chat_template(chat_parts(messages, with_image), add_generation_prompt=True))

    def _inputs(self, texts: list[str], images: list[np.ndarray | None]) -> Any:
        with_images = [[image] for image in images if image is not None]
        inputs = self.processor(text=texts, images=with_images or None, padding=True, return_tensors="pt")
        return inputs.to(device=self.device, dtype=self.model.dtype)

    def choice(self, items: list[ChoiceItem], option_ids: OptionIds) -> list[list[float]]:
        """Per item, softmax over its option tokens at the first generated position."""
        out: list[list[float]] = [[] for _ in items]
        for group in _by_image(items):
            texts = [self.prompt_text(items[i].messages, items[i].image is not None) for i in group]
            ids = [option_ids(text, items[i].options) for text, i in zip(texts, group, strict=True)]
            inputs = self._inputs(texts, [items[i].image for i in group])
            extra = {"logits_to_keep": 1} if self._keep_one else {}
            last = self.model(**inputs, **extra).logits[:, -1, :].float().cpu()
            for row, (i, option) in enumerate(zip(group, ids, strict=True)):
                out[i] = softmax_at(last[row], option)
        return out

    def generate(self, items: list[GenerateItem]) -> list[str]:
        """Per item, its text decoded with its own seed."""
        out = [""] * len(items)
        for group in _by_image(items):
            batch = [items[i] for i in group]
            texts = [self.prompt_text(it.messages, it.image is not None) for it in batch]
            inputs = self._inputs(texts, [it.image for it in batch])
            config = GenerationConfig(  # type: ignore[no-untyped-call]
                max_new_tokens=max(it.max_new_tokens for it in batch),
                do_sample=False,
                eos_token_id=sorted(self.stop_ids),
                pad_token_id=self.pad_id,
            )
            picker = SeededPick([it.temperature for it in batch], [it.seed for it in batch])
            tokens = self.model.generate(
                **inputs, generation_config=config, logits_processor=LogitsProcessorList([picker])
            )
            new = tokens[:, inputs["input_ids"].shape[1] :].cpu()
            for row, (i, item) in enumerate(zip(group, batch, strict=True)):
                out[i] = self._decode(new[row].tolist()[: item.max_new_tokens])
        return out

    def _decode(self, tokens: list[int]) -> str:
        kept: list[int] = []
        for token in tokens:
            if token in self.stop_ids:
                break
            kept.append(token)
        return str(self.tokenizer.decode(kept, skip_special_tokens=True)).strip()


def _by_image(items: Sequence[ChoiceItem | GenerateItem]) -> list[list[int]]:
    """Item indices split into (with an image, without one), each in order, empty groups dropped."""
    groups = [
        [i for i, it in enumerate(items) if it.image is not None],
        [i for i, it in enumerate(items) if it.image is None],
    ]
    return [g for g in groups if g]
