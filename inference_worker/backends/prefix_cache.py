"""Prefix KV-cache reuse for ``choice`` on a causal LM (the transformers text backend).

The relevance prompts of a step share a token prefix (the chat template's system turn and
the start of the user turn). :func:`prefix_choice_logits` finds the longest common token
prefix of a batch (every prompt keeps at least one token of its own), gets that prefix's
keys and values from a :class:`PrefixCache` (computing only what no cached prefix covers),
then runs only each prompt's differing suffix against it, batched.

The cached tensors are never handed to the model: every forward pass gets a fresh
``DynamicCache`` built from them (``DynamicLayer.update`` concatenates into new tensors), so
no forward pass mutates a cached entry. Entries are keyed by exact token ids and belong to
one backend instance (one model, dtype and device). The cache is an LRU bounded both in
entries and in bytes; a cached prefix that shares only part of a new prompt's prefix is
cropped (copied) to the shared part and stored as an entry of its own, so a prefix that
holds across batches and steps (the system turn) is computed once.
"""

from __future__ import annotations

import inspect
from collections import OrderedDict
from collections.abc import Sequence
from typing import Any

import torch
from transformers import DynamicCache

KV = tuple[tuple[torch.Tensor, torch.Tensor], ...]  # per layer (keys, values), batch 1: (1, H, P, D)

MIN_PREFIX_TOKENS = 8  # a shorter shared prefix is not worth a forward pass of its own
DEFAULT_MAX_ENTRIES = 16
DEFAULT_MAX_BYTES = 64 * 2**20  # SmolLM2-135M: 46 KB per token in float32, so about 1,400 tokens


def common_prefix_len(seqs: Sequence[Sequence[int]]) -> int:
    """Length of the longest token prefix shared by every sequence."""
    first, n = seqs[0], min(len(s) for s in seqs)
    for i in range(n):
        token = first[i]
        if any(s[i] != token for s in seqs):
            return i
    return n


def kv_bytes(kv: KV) -> int:
    return sum(k.numel() * k.element_size() + v.numel() * v.element_size() for k, v in kv)


def crop(kv: KV, length: int) -> KV:
    """The first ``length`` positions, copied (a view would keep the longer storage alive)."""
    return tuple((k[:, :, :length].clone(), v[:, :, :length].clone()) for k, v in kv)


class PrefixCache:
    """LRU of token prefix -> keys and values, bounded in entries and bytes.

    An entry is either a whole prompt (stored after a single prompt's forward pass, useful
    only for the part a later prompt shares with it) or a *shared* prefix (a batch's common
    prefix, or the part of a whole prompt a later prompt shared). Eviction takes the least
    recently used whole prompt first, and a shared prefix only when no whole prompt is left,
    so a step's prompts do not push out the prefix that the next step's prompts share."""

    def __init__(self, max_entries: int = DEFAULT_MAX_ENTRIES, max_bytes: int = DEFAULT_MAX_BYTES) -> None:
        self.max_entries, self.max_bytes = max_entries, max_bytes
        self._entries: OrderedDict[tuple[int, ...], KV] = OrderedDict()
        self._shared: set[tuple[int, ...]] = set()
        self.bytes = 0
        self.hits = self.partial_hits = self.misses = 0

    def __len__(self) -> int:
        return len(self._entries)

    def clear(self) -> None:
        self._entries.clear()
        self._shared.clear()
        self.bytes = 0

    def is_shared(self, key: tuple[int, ...]) -> bool:
        return key in self._shared

    def best(self, prefix: tuple[int, ...]) -> tuple[int, tuple[int, ...] | None]:
        """(shared length, key) of the entry sharing the longest prefix with ``prefix``; among
        equals the shortest key (the one needing no crop)."""
        best_len, best_key = 0, None
        for key in self._entries:
            n = common_prefix_len((key, prefix))
            if n > best_len or (n == best_len and best_key is not None and len(key) < len(best_key)):
                best_len, best_key = n, key
        return best_len, best_key

    def get(self, key: tuple[int, ...]) -> KV:
        self._entries.move_to_end(key)
        return self._entries[key]

    def put(self, key: tuple[int, ...], kv: KV, shared: bool = False) -> None:
        """Store ``key`` (most recently used); ``shared``: a prefix that prompts share."""
        size = kv_bytes(kv)
        if size > self.max_bytes:
            return
        if key in self._entries:
            self.bytes -= kv_bytes(self._entries.pop(key))
            shared = shared or key in self._shared
        self._entries[key] = kv
        self.bytes += size
        if shared:
            self._shared.add(key)
        while len(self._entries) > self.max_entries or self.bytes > self.max_bytes:
            victim = next((k for k in self._entries if k not in self._shared), next(iter(self._entries)))
            self.bytes -= kv_bytes(self._entries.pop(victim))
            self._shared.discard(victim)


def _fresh_cache(kv: KV, batch: int, config: Any) -> DynamicCache:
    """A new DynamicCache holding ``kv`` repeated over ``batch`` rows (the entry stays untouched)."""
    data = [(k.expand(batch, -1, -1, -1), v.expand(batch, -1, -1, -1)) for k, v in kv]
    return DynamicCache(ddp_cache_data=data, config=config)


def cache_kwarg(model: Any) -> str:
    """The forward pass's cache argument: ``cache`` (transformers 5.x) or ``past_key_values``."""
    return "cache" if "cache" in inspect.signature(model.forward).parameters else "past_key_values"


def _forward(model: Any, cache: DynamicCache, **inputs: torch.Tensor) -> Any:
    return model(**inputs, **{cache_kwarg(model): cache}, use_cache=True, logits_to_keep=1)


def _as_kv(out: Any) -> KV:
    cache = out.cache if hasattr(out, "cache") else out.past_key_values
    return tuple((layer.keys, layer.values) for layer in cache.layers)


def extend(model: Any, base: KV | None, start: int, tokens: Sequence[int], device: torch.device) -> KV:
    """Keys and values of ``tokens`` at positions ``start``.. after ``base`` (batch 1, no padding)."""
    ids = torch.tensor([list(tokens)], dtype=torch.long, device=device)
    positions = torch.arange(start, start + len(tokens), device=device)[None, :]
    mask = torch.ones((1, start + len(tokens)), dtype=torch.long, device=device)
    cache = _fresh_cache(base, 1, model.config) if base is not None else DynamicCache(config=model.config)
    return _as_kv(_forward(model, cache, input_ids=ids, attention_mask=mask, position_ids=positions))


def cached_base(cache: PrefixCache, prefix: tuple[int, ...]) -> tuple[int, KV | None]:
    """(length, keys and values) of the longest cached prefix of ``prefix`` (0, None if under
    ``MIN_PREFIX_TOKENS``); a longer entry sharing only part is cropped and that part stored."""
    shared, key = cache.best(prefix)
    if key is None or shared < MIN_PREFIX_TOKENS:
        cache.misses += 1
        return 0, None
    base = cache.get(key)
    if shared < len(key):  # keep the shorter shared part: it is what holds across batches
        base = crop(base, shared)
        cache.put(prefix[:shared], base, shared=True)
    if shared == len(prefix) == len(key):
        cache.hits += 1
    else:
        cache.partial_hits += 1
    return shared, base


def prefix_kv(model: Any, cache: PrefixCache, prefix: tuple[int, ...], device: torch.device) -> KV:
    """The prefix's keys and values, from the cache where it covers them, stored back."""
    shared, base = cached_base(cache, prefix)
    if base is not None and shared == len(prefix):
        return base
    kv = extend(model, base, shared, prefix[shared:], device)
    cache.put(prefix, kv, shared=True)
    return kv


def suffix_logits(
    model: Any, kv: KV | None, start: int, suffixes: list[list[int]], pad_id: int, device: torch.device
) -> tuple[torch.Tensor, KV]:
    """Next-token logits (B, V) after each suffix, every suffix following the same cached prefix.

    Suffixes are left padded; the mask covers prefix + padded suffix, so a pad sits between
    the prefix and a short suffix and is masked out; positions continue from ``start``.
    Also returns the keys and values after the forward pass (prefix + suffixes)."""
    rows, width = len(suffixes), max(len(s) for s in suffixes)
    ids = torch.full((rows, width), pad_id, dtype=torch.long)
    own = torch.zeros((rows, width), dtype=torch.long)
    for row, seq in enumerate(suffixes):
        ids[row, width - len(seq) :] = torch.tensor(seq, dtype=torch.long)
        own[row, width - len(seq) :] = 1
    positions = (start + own.cumsum(dim=1) - 1).clamp(min=start)
    mask = torch.cat([torch.ones((rows, start), dtype=torch.long), own], dim=1)
    cache = _fresh_cache(kv, rows, model.config) if kv is not None else DynamicCache(config=model.config)
    out = _forward(
        model, cache, input_ids=ids.to(device), attention_mask=mask.to(device), position_ids=positions.to(device)
    )
    return out.logits[:, -1, :], _as_kv(out)


def prefix_choice_logits(
    model: Any, cache: PrefixCache, seqs: list[list[int]], pad_id: int, device: torch.device
) -> torch.Tensor | None:
    """Last-position logits (B, V) of ``seqs`` through a shared cached prefix, or None when
    the shared prefix is shorter than ``MIN_PREFIX_TOKENS`` (the caller runs the plain path).

    A single prompt runs from its longest cached prefix, and its own keys and values (free
    after the forward pass) are stored, so the next prompt finds the part they share; a
    batch computes its common prefix once (from the longest cached part) and stores it,
    and is split into groups with longer prefixes of their own where that saves enough
    (:func:`batch_logits`)."""
    shared = min(common_prefix_len(seqs), min(len(s) for s in seqs) - 1)  # each keeps >= 1 token
    if len(seqs) == 1:
        start, base = cached_base(cache, tuple(seqs[0][:shared]))
        logits, kv = suffix_logits(model, base, start, [seqs[0][start:]], pad_id, device)
        cache.put(tuple(seqs[0]), kv)
        return logits
    if shared < MIN_PREFIX_TOKENS:
        return None
    return batch_logits(model, cache, seqs, pad_id, device)


SPLIT_GAIN = 0.25  # split a batch when its groups' own prefixes skip this share of its suffix tokens


def groups_at(seqs: Sequence[Sequence[int]], position: int) -> list[list[int]]:
    """Row indices grouped by their token at ``position`` (in order of first appearance)."""
    groups: dict[int, list[int]] = {}
    for row, seq in enumerate(seqs):
        groups.setdefault(seq[position], []).append(row)
    return list(groups.values())


def own_prefix_len(seqs: Sequence[Sequence[int]]) -> int:
    """The common prefix length of ``seqs``, each keeping at least one token of its own."""
    return min(common_prefix_len(seqs), min(len(s) for s in seqs) - 1)


def split_pays(seqs: Sequence[Sequence[int]], shared: int, groups: list[list[int]]) -> bool:
    """Whether running each group of two or more from its own common prefix skips at least
    ``SPLIT_GAIN`` of the suffix tokens the batch would run after its ``shared`` prefix."""
    total = sum(len(s) - shared for s in seqs)
    saved = sum((len(g) - 1) * (own_prefix_len([seqs[r] for r in g]) - shared) for g in groups if len(g) > 1)
    return len(groups) > 1 and saved >= SPLIT_GAIN * total


def batch_logits(
    model: Any, cache: PrefixCache, seqs: list[list[int]], pad_id: int, device: torch.device
) -> torch.Tensor:
    """(B, V) logits of a batch after its common prefix (cached): as one batch of suffixes,
    or, where :func:`split_pays`, each group that shares a longer prefix (the prompts of one
    partner request in the request-first order) recursively from that prefix (extended from
    this one) and the prompts alone in their group as one batch after this prefix."""
    shared = own_prefix_len(seqs)
    kv = prefix_kv(model, cache, tuple(seqs[0][:shared]), device)
    groups = groups_at(seqs, shared)
    if not split_pays(seqs, shared, groups):
        return suffix_logits(model, kv, shared, [s[shared:] for s in seqs], pad_id, device)[0]
    parts = [(g, batch_logits(model, cache, [seqs[r] for r in g], pad_id, device)) for g in groups if len(g) > 1]
    alone = [g[0] for g in groups if len(g) == 1]
    if alone:
        parts.append((alone, suffix_logits(model, kv, shared, [seqs[r][shared:] for r in alone], pad_id, device)[0]))
    out = torch.empty((len(seqs), parts[0][1].shape[-1]), dtype=parts[0][1].dtype, device=parts[0][1].device)
    for rows, logits in parts:
        out[rows] = logits
    return out
