"""Seeds by purpose: every random choice of a build draws from a stream named for it.

A builder asks ``streams["hypotheses"]`` for the seed of its hypotheses, never "the fifth
seed", so adding a purpose never shifts another's seed. A name's seed is the first word of
``SeedSequence(seed, spawn_key=(key(name),))``, ``key`` being the first four bytes of the
name's SHA-256: stable across processes, versions and platforms.

The builds that existed before seeds had names drew them by position, the ``i``-th word of
``SeedSequence(seed).generate_state(n)``. Each builder keeps its list of those purposes in
order (``positional``), frozen, so every artifact built then is built again bit for bit; a
purpose added to a builder from now on is derived by name. (``generate_state`` is
prefix-stable, so a frozen list never needs its length.)
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence

import numpy as np


def name_key(name: str) -> int:
    """The 32-bit spawn key of a purpose: the first four bytes of its name's SHA-256."""
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:4], "little")


class SeedStreams:
    """The seeds of a build's purposes, derived from one seed (module docstring).

    Args:
        seed: the build's seed.
        positional: the purposes drawn by position before seeds had names, in their order
            (frozen: never reorder or insert into it; add new purposes anywhere else).

    Example:
        >>> streams = SeedStreams(0, positional=("train", "test"))
        >>> streams["train"] == int(np.random.SeedSequence(0).generate_state(1)[0])
        True
    """

    def __init__(self, seed: int, positional: Sequence[str] = ()) -> None:
        if len(set(positional)) != len(positional):
            raise ValueError(f"positional purposes must be distinct, got {tuple(positional)}.")
        self.seed = int(seed)
        self.positional = tuple(positional)
        words = np.random.SeedSequence(self.seed).generate_state(max(1, len(positional)))
        self._seeds = {name: int(words[i]) for i, name in enumerate(positional)}

    def __getitem__(self, name: str) -> int:
        """The seed of purpose ``name`` (a positional one's, or derived from the name)."""
        if name not in self._seeds:
            sequence = np.random.SeedSequence(self.seed, spawn_key=(name_key(name),))
            self._seeds[name] = int(sequence.generate_state(1)[0])
        return self._seeds[name]

    def rng(self, name: str) -> np.random.Generator:
        """A generator on purpose ``name``'s seed."""
        return np.random.default_rng(self[name])
