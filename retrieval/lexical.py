"""Lexical signal of retrieval: which entries' alias phrases occur in the query, IDF-weighted.

Each entry has alias phrases (the database's ``aliases``: action verbs for a task, names,
materials and categories for an object). A phrase *occurs* when all of its word stems are in the
query (:func:`retrieval.text.phrase_matches`). An entry's score is the sum over its occurring
phrases of the IDF weight ``log(1 + N / df)`` (df = entries that have that phrase) times the
phrase's number of words, divided by ``log(1 + N)`` and capped at :data:`CAP`: a one-word phrase
only one entry has counts 1, one shared by four grasp entries ("pick up") about half, a two-word
phrase ("both hands") twice as much as a single verb, so the more specific words decide. Pure, no model.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
import numpy.typing as npt

from retrieval.text import phrase_matches, tokens

__all__ = ["CAP", "LexicalIndex"]

CAP: Final = 2.0  # largest score: a two-word phrase unique to one entry ("both hands")


@dataclass(frozen=True)
class LexicalIndex:
    """Alias phrases of every entry, as stems, with their IDF weights.

    Attributes:
        phrases: per entry, its alias phrases as tuples of stems.
        weights: per entry, the weight of each phrase (same shape as ``phrases``).
        norm: ``log(1 + N)``, the weight of a phrase unique to one entry.
    """

    phrases: tuple[tuple[tuple[str, ...], ...], ...]
    weights: tuple[tuple[float, ...], ...]
    norm: float

    @classmethod
    def build(cls, aliases: Sequence[Sequence[str]]) -> LexicalIndex:
        """Index ``aliases[i]`` = the alias phrases of entry ``i``."""
        stems = tuple(tuple(dict.fromkeys(t for t in (tuple(tokens(a)) for a in entry) if t)) for entry in aliases)
        df = Counter(p for entry in stems for p in set(entry))
        n = max(1, len(stems))
        weights = tuple(tuple(math.log(1.0 + n / df[p]) for p in entry) for entry in stems)
        return cls(phrases=stems, weights=weights, norm=math.log(1.0 + n))

    def scores(self, query: str) -> npt.NDArray[np.float64]:
        """Per entry, the normalised weight of its phrases that occur in ``query``, in [0, CAP]."""
        q = frozenset(tokens(query))
        out = np.zeros(len(self.phrases))
        for i, (entry, weights) in enumerate(zip(self.phrases, self.weights, strict=True)):
            hit = sum(w * len(p) for p, w in zip(entry, weights, strict=True) if phrase_matches(p, q))
            out[i] = min(CAP, hit / self.norm)
        return out

    def matched(self, query: str, entry: int) -> list[str]:
        """The phrases of ``entry`` that occur in ``query`` (space-joined stems), for explanations."""
        q = frozenset(tokens(query))
        return [" ".join(p) for p in self.phrases[entry] if phrase_matches(p, q)]
