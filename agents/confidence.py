"""The confidence check (paper §IV-D) and the best answer so far (EUC's weighted rule)."""

from __future__ import annotations

from dataclasses import dataclass, field


def confident_letter(answer_probs: dict[str, float], relevance: float, eps2: float) -> str | None:
    """The unique letter L with Ans(L) x Rel > 1 - eps2, or None (none or several pass)."""
    passing = [letter for letter, p in answer_probs.items() if p * relevance > 1.0 - eps2]
    return passing[0] if len(passing) == 1 else None


@dataclass
class QuestionTracker:
    """Per question: the letter maximising Ans x Rel over the episode, for a forced answer."""

    best_letter: str = ""
    best_score: float = -1.0
    history: list[tuple[float, str, float]] = field(default_factory=list)

    def update(self, answer_probs: dict[str, float], relevance: float, sim_time: float) -> None:
        letter, p = max(answer_probs.items(), key=lambda kv: (kv[1], -ord(kv[0][0])))
        score = p * relevance
        self.history.append((sim_time, letter, score))
        if score > self.best_score:
            self.best_letter, self.best_score = letter, score
