"""Each option's token right after a chat prompt (the transformers backend's ``choice``)."""

from __future__ import annotations

from typing import Any

from commcp_runtime.errors import CommCPError

MEMO_SIZE = 256  # (prompt tail, options) -> option token ids


class OptionTokens:
    """The token each option would be generated as right after a prompt, refusing options
    that are not exactly one token there.

    Remembered by the text after the prompt's last special token (for a chat prompt, the
    generation prompt, the same for every prompt): a Hugging Face tokenizer splits its input
    at special (added) tokens before normalising and pre-tokenising each piece, so what an
    option encodes as after ``prompt`` depends on that text alone. This saves four
    tokenisations of the whole prompt per query."""

    def __init__(self, tokenizer: Any, model_name: str) -> None:
        self.tokenizer, self.model_name = tokenizer, model_name
        self._specials = tuple(str(t) for t in tokenizer.all_special_tokens if t)
        self._memo: dict[tuple[str, tuple[str, ...]], list[int]] = {}

    def encode(self, text: str) -> list[int]:
        return list(self.tokenizer(text, add_special_tokens=False)["input_ids"])

    def tail(self, prompt: str) -> str | None:
        """The text after the last special token in ``prompt`` (None: it holds none)."""
        cut = max((prompt.rfind(t) + len(t) for t in self._specials if t in prompt), default=-1)
        return None if cut < 0 else prompt[cut:]

    def ids(self, prompt: str, options: tuple[str, ...], base: list[int] | None = None) -> list[int]:
        """Each option's token after ``prompt`` (``base``: its tokens, when already known)."""
        tail = self.tail(prompt)
        if tail is not None and (tail, options) in self._memo:
            return self._memo[(tail, options)]
        base = self.encode(prompt) if base is None else base
        ids = []
        for option in options:
            full = self.encode(prompt + option)
            extra = full[len(base) :]
            if full[: len(base)] != base or len(extra) != 1:
                raise CommCPError(
                    f"option {option!r} is not a single token for model {self.model_name} "
                    f"(it encodes as {len(extra)} tokens after the prompt); "
                    "use short option labels such as 'A', 'B' or 'Yes'"
                )
            ids.append(extra[0])
        if tail is not None and len(self._memo) < MEMO_SIZE:
            self._memo[(tail, options)] = ids
        return ids
