"""Stable seeds derived from names and numbers (hashlib, not ``hash()``, which is salted),
and the episode's common random numbers (:class:`Streams`)."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np


def derive_seed(*parts: object) -> int:
    digest = hashlib.sha256("/".join(str(p) for p in parts).encode()).digest()
    return int.from_bytes(digest[:8], "little") >> 1


@dataclass(frozen=True)
class Streams:
    """One robot's random numbers, one generator per draw, keyed by (scene, seed, robot,
    purpose, step or object) and never by the method: two methods on the same scene and
    seed draw the same numbers wherever they are in the same state (common random numbers),
    and a draw never depends on how many draws came before it."""

    scene: str
    seed: int
    robot: str

    def seed_for(self, purpose: str, *key: object) -> int:
        return derive_seed(self.scene, self.seed, self.robot, purpose, *key)

    def rng(self, purpose: str, *key: object) -> np.random.Generator:
        """A fresh generator for one draw (the same one every time it is asked for)."""
        return np.random.default_rng(self.seed_for(purpose, *key))
