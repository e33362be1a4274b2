"""A one-line progress report (done / total, failures, ETA), redrawn at most once a second."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from typing import TextIO


def fmt_duration(seconds: float) -> str:
    seconds = max(0, int(seconds))
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}h{m:02d}m{s:02d}s" if h else f"{m}m{s:02d}s"


@dataclass
class Progress:
    total: int
    done: int = 0  # including episodes finished by earlier invocations
    failed: int = 0
    running: int = 0
    stream: TextIO = field(default_factory=lambda: sys.stderr)
    _start: float = field(default_factory=time.monotonic)
    _base: int = -1
    _last: float = 0.0
    _last_text: str = ""

    def __post_init__(self) -> None:
        self._base = self.done

    def line(self) -> str:
        elapsed = time.monotonic() - self._start
        finished_here = self.done + self.failed - self._base
        left = self.total - self.done - self.failed
        eta = fmt_duration(elapsed / finished_here * left) if finished_here else "?"
        return (
            f"[bench] {self.done}/{self.total} done, {self.failed} failed, {self.running} running, "
            f"elapsed {fmt_duration(elapsed)}, ETA {eta}"
        )

    def show(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last < 1.0:
            return
        text = self.line()
        tty = self.stream.isatty()
        if (
            not tty
            and not force
            and text.split(", elapsed")[0] == self._last_text.split(", elapsed")[0]
            and now - self._last < 60.0
        ):
            return  # a log file gets a line when something changed, or once a minute
        self.stream.write(("\r" + text + "\x1b[K") if tty else text + "\n")
        self.stream.flush()
        self._last, self._last_text = now, text

    def close(self) -> None:
        self.show(force=True)
        if self.stream.isatty():
            self.stream.write("\n")
