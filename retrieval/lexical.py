"""Lexical signal of retrieval: which entries' alias phrases occur in the query, IDF-weighted.

Each entry has alias phrases (the database's ``aliases``: action verbs for a task, names,
materials and categories for an object). A phrase *occurs* when all of its word stems are in the
query (:func:`retrieval.text.phrase_matches`). An entry's score is the sum over its occurring
phrases of the IDF weight ``log(1 + N / df)`` (df = entries that have that phrase) times the
phrase's number of words, divided by ``log(1 + N)`` and capped at :data:`CAP`: a one-word phrase
only one entry has counts 1, one shared by four grasp entries ("pick up") about half, a two-word
phrase ("both hands") twice as much as a single verb, so the more specific words decide. Pure, no model.

The phrases are also indexed by their first stem (built once, with the index), so a query looks
only at the phrases that start with one of its own stems: :meth:`LexicalIndex.hits` costs the
number of such phrases, not the number of entries (the stage-1 candidate set,
:mod:`retrieval.candidates`, needs the entries a query hits out of 100 000).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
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

    @cached_property
    def by_first_stem(self) -> dict[str, tuple[tuple[int, int], ...]]:
        """``first stem -> ((entry, phrase position), ...)`` over every phrase (the inverted index)."""
        inverted: dict[str, list[tuple[int, int]]] = {}
        for i, entry in enumerate(self.phrases):
            for j, phrase in enumerate(entry):
                inverted.setdefault(phrase[0], []).append((i, j))
        return {k: tuple(v) for k, v in inverted.items()}

    def hits(self, query: str) -> dict[int, float]:
        """The entries with a phrase in ``query`` and their scores (> 0), as :meth:`scores` gives them.

        Only the phrases whose first stem is in the query are checked; an entry's matched phrases
        are summed in their own order, so the score is bit for bit the dense one.
        """
        q = frozenset(tokens(query))
        matched: dict[int, list[int]] = {}
        for s in q:
            for i, j in self.by_first_stem.get(s, ()):
                if phrase_matches(self.phrases[i][j], q):
                    matched.setdefault(i, []).append(j)
        out: dict[int, float] = {}
        for i in sorted(matched):
            entry, weights = self.phrases[i], self.weights[i]
            hit = sum(weights[j] * len(entry[j]) for j in sorted(matched[i]))
            out[i] = min(CAP, hit / self.norm)
        return out

    def scores(self, query: str) -> npt.NDArray[np.float64]:
        """Per entry, the normalised weight of its phrases that occur in ``query``, in [0, CAP]."""
        out = np.zeros(len(self.phrases))
        for i, score in self.hits(query).items():
            out[i] = score
        return out

    def matched(self, query: str, entry: int) -> list[str]:
        """The phrases of ``entry`` that occur in ``query`` (space-joined stems), for explanations."""
        q = frozenset(tokens(query))
        return [" ".join(p) for p in self.phrases[entry] if phrase_matches(p, q)]
