"""Stage-1 candidate set: the task entries worth fusing for one query, and why the others are not.

Fusing every entry (dense, lexical, object and action-class signals, :mod:`retrieval.scoring`)
costs O(n) Python work per query: minutes at 100 000 entries. Only a few entries can be ranked
first, be among the ``n_best`` shown, set the best action evidence or reach the interpolation floor:

* the entries of the best ``k_rows`` rows of a FAISS search of each query vector (dense top-K);
* the entries one of the request's alias phrases hits (the lexical index's inverted index,
  :meth:`retrieval.lexical.LexicalIndex.hits`, built once with the knowledge base).

Any other entry ``e`` has ``lex(e) = 0`` and every row below the last row fetched (``tau``), so
``fused(e) <= tau + |w_obj| [an object is named] + w_act [e is of the request's action class]``
and ``action(e) <= tau_0`` (the label as written). When that bound is below the ``n_best``-th
fused candidate (and ``tau_0`` below the interpolation floor when blending is on), ranking the
candidates ranks all entries; otherwise ``k_rows`` grows eightfold until it holds or every row
was fetched. The result is therefore exactly that of fusing every entry (at the 9-entry database
every row is fetched at once), and the work per query is the candidates, not the database. On an
approximate index (HNSW, above :data:`retrieval.index.EXACT_MAX_ROWS` rows) the rows it returns
are not provably the best, so there is one search and no bound: approximate, as the index is.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np
import numpy.typing as npt

from retrieval.knowledge_base import KnowledgeBase, TaskArrays
from retrieval.scoring import ScoringParams, action_scores, stage1_scores

__all__ = ["GROWTH", "INITIAL_ROWS", "Stage1", "stage1_candidates"]

INITIAL_ROWS: Final = 256  # rows fetched per query vector at first (>= rows of any one entry)
GROWTH: Final = 8  # factor on the rows fetched when the bound does not yet hold


@dataclass(frozen=True)
class Stage1:
    """The fused stage-1 scores of the candidates, best first.

    Attributes:
        entries: candidate entry indices, shape (c,), ranked by fused score (ties: lower index first).
        fused: their fused stage-1 scores, shape (c,).
        action: their action evidence (:func:`retrieval.scoring.action_scores`), shape (c,).
        rows_fetched: rows fetched per query vector in the last search.
        complete: every row was fetched (the candidates are all entries a search reaches).
    """

    entries: npt.NDArray[np.int64]
    fused: npt.NDArray[np.float64]
    action: npt.NDArray[np.float64]
    rows_fetched: int
    complete: bool

    @property
    def n_scored(self) -> int:
        """Entries fused for this query (the work, as opposed to the database size)."""
        return len(self.entries)


def _fold(scores: npt.NDArray[np.float64], rows: npt.NDArray[np.int64],
          row_entry: npt.NDArray[np.int64]) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
    """``(entries ascending, best fetched row score of each)``; rows come best first, so an
    entry's first row is its best (ties: the first, as a dict fold keeps it)."""
    entries, first = np.unique(row_entry[rows], return_index=True)
    return entries, scores[first]


def _column(cand: npt.NDArray[np.int64], entries: npt.NDArray[np.int64],
            values: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """``values`` of ``entries`` (ascending) at ``cand`` (ascending, a superset), NaN elsewhere."""
    col = np.full(len(cand), np.nan)
    at = np.searchsorted(cand, entries)
    col[at] = values
    return col


def _object(cand: npt.NDArray[np.int64], arrays: TaskArrays, named: frozenset[str]) -> npt.NDArray[np.float64]:
    """:func:`retrieval.scoring.object_signal` of the candidates, from the knowledge base's arrays."""
    if not named:
        return np.zeros(len(cand))
    fit = arrays.any_category[cand].copy()
    for c in named:
        if c in arrays.fits:
            fit |= arrays.fits[c][cand]
    return np.where(arrays.holds[cand], np.where(fit, 1.0, -1.0), 0.0)


def stage1_candidates(vectors: npt.NDArray[np.float32], kb: KnowledgeBase, p: ScoringParams, *,
                      lex_hits: dict[int, float], cls: str | None, named: frozenset[str], n_best: int,
                      interp_floor: float | None = None, k_rows: int | None = INITIAL_ROWS) -> Stage1:
    """Fuse the candidates of one query (module doc).

    Args:
        vectors: query vectors, shape (m, dim): row 0 the label as written (the floor's), others
            variants whose dense score may rank (the label with its objects masked).
        kb: the knowledge base.
        p: fusion weights.
        lex_hits: :meth:`retrieval.lexical.LexicalIndex.hits` of the request on ``kb.task_lexical``.
        cls: the request's action class (``None``: none).
        named: categories of the objects the request names.
        n_best: how many of the best entries must be exactly those of all entries.
        interp_floor: the interpolation floor when blending is on (every entry with action
            evidence at or above it must be a candidate), else ``None``.
        k_rows: rows fetched per vector at first; ``None``: all rows (the exhaustive reference).

    Returns:
        The ranked candidates.
    """
    index = kb.task_index
    total = index.faiss_index.ntotal
    n = len(kb.impedance.entries)
    k = total if k_rows is None else min(total, k_rows)
    arrays = kb.task_arrays
    cls_id = arrays.class_names.index(cls) if cls in arrays.class_names else -1
    while True:
        hits = index.search_rows_many(vectors, k)
        complete = k >= total
        per_vector = [_fold(scores, rows, index.row_entry) for scores, rows in hits]
        lex_entries = np.array(sorted(lex_hits), dtype=np.int64)
        cand = np.unique(np.concatenate([lex_entries, *(e for e, _ in per_vector)]))
        dense_v: list[npt.NDArray[np.float64]] = []
        for entries, best in per_vector:
            col = _column(cand, entries, best)
            missing = np.flatnonzero(np.isnan(col))
            if len(missing):  # an entry that only another vector or the lexicon reached
                col[missing] = -1.0 if complete else index.entry_scores(vectors[len(dense_v)], cand[missing])
            dense_v.append(col)
        dense, dense_as_written = np.max(dense_v, axis=0), dense_v[0]
        lex = np.zeros(len(cand))
        if len(lex_entries):
            lex[np.searchsorted(cand, lex_entries)] = [lex_hits[int(e)] for e in lex_entries]
        obj = _object(cand, arrays, named)
        act = (arrays.class_ids[cand] == cls_id).astype(np.float64) if cls_id >= 0 else np.zeros(len(cand))
        fused = stage1_scores(dense, lex, obj, p) + p.w_act * act
        action = action_scores(dense_as_written, lex, p)
        order = np.argsort(-fused, kind="stable")  # cand ascending: ties go to the lower index
        if complete or len(cand) == n or not index.exact:  # an approximate index: its best rows, once
            break
        tau = [float(scores[-1]) if len(scores) else -1.0 for scores, _ in hits]
        outside_of_class = cls is not None and kb.task_class_sizes.get(cls, 0) > int(act.sum())
        bound = max(tau) + (abs(p.w_obj) if named else 0.0) + (p.w_act if outside_of_class else 0.0)
        nth = float(fused[order[n_best - 1]]) if len(cand) >= n_best else -np.inf
        if bound < nth and (interp_floor is None or tau[0] < interp_floor):
            break
        k = min(total, k * GROWTH)
    return Stage1(entries=cand[order], fused=fused[order], action=action[order], rows_fetched=k, complete=complete)
