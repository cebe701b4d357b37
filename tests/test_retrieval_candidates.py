"""Stage-1 candidate set (retrieval.candidates): the same results as fusing every entry, and work
bounded by the candidates, not by the database size (counted, never timed); on a large index
the exact 8-bit pre-scan (retrieval.prefilter) changes no result."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from retrieval.candidates import INITIAL_ROWS, stage1_candidates
from retrieval.database import load_gripper_db, load_impedance_db
from retrieval.hashing_embedder import HashingEmbedder
from retrieval.index import PREFILTER_MIN_ROWS, EntryIndex
from retrieval.knowledge_base import KnowledgeBase, build_knowledge_base
from retrieval.lexicon import action_class, lexical_text
from retrieval.result import RetrievalResult
from retrieval.retriever import N_CANDIDATES, RetrievalOptions, _named_categories, retrieve
from retrieval.schema import ImpedanceDatabase
from retrieval.text import mask_words, strip_distractors

DATA = Path(__file__).resolve().parent.parent / "retrieval" / "data"
EXHAUSTIVE = RetrievalOptions(candidate_rows=None)


def _texts(*names: str) -> list[str]:
    out = []
    for name in names:
        for line in (DATA / name).read_text().splitlines():
            if line.strip() and not line.lstrip().startswith("#"):
                out.append(json.loads(line)["text"])
    return out


def _nonsense(i: int) -> str:
    """A word of letters only, unique per ``i``, that no lexicon or query has."""
    word = ""
    while True:
        word = chr(ord("a") + i % 26) + word
        i //= 26
        if not i:
            return "zq" + word


def grow(kb: KnowledgeBase, size: int, seed: int = 0) -> KnowledgeBase:
    """``kb`` plus synthetic task entries up to ``size``: copies of the real entries (arms, gains)
    with their own alias word and a random unit vector as their one description row."""
    real = kb.impedance.entries
    extra = size - len(real)
    rows = kb.task_index.faiss_index.reconstruct_n(0, kb.task_index.faiss_index.ntotal)
    synth = np.random.default_rng(seed).standard_normal((extra, rows.shape[1])).astype(np.float32)
    synth /= np.linalg.norm(synth, axis=1, keepdims=True)
    entries = real + tuple(replace(real[i % len(real)], id=f"synthetic_{i}", aliases=(_nonsense(i),))
                           for i in range(extra))
    index = EntryIndex.build(np.vstack([rows, synth]), kb.task_index.row_entry.tolist() + list(range(len(real), size)))
    impedance = ImpedanceDatabase(entries=entries, content_sha256=kb.impedance.content_sha256, source="synthetic")
    return replace(kb, impedance=impedance, task_index=index)


@pytest.fixture(scope="module")
def embedder() -> HashingEmbedder:
    return HashingEmbedder()


@pytest.fixture(scope="module")
def base(embedder: HashingEmbedder) -> KnowledgeBase:
    return build_knowledge_base(load_impedance_db(), load_gripper_db(), embedder)


def test_lexical_hits_are_the_dense_scores(base: KnowledgeBase) -> None:
    for lex in (base.task_lexical, base.gripper_lexical, base.gripper_category_lexical):
        for text in _texts("paraphrases.jsonl", "generalisation_dev.jsonl"):
            dense = np.zeros(len(lex.phrases))
            for i, s in lex.hits(text).items():
                assert s > 0.0
                dense[i] = s
            assert np.array_equal(dense, lex.scores(text))


@pytest.mark.parametrize("options", [RetrievalOptions(), RetrievalOptions(interpolate=True, ood_floor=0.9)])
def test_candidates_give_the_results_of_fusing_every_entry(embedder: HashingEmbedder, base: KnowledgeBase,
                                                           options: RetrievalOptions) -> None:
    texts = _texts("paraphrases.jsonl", "generalisation_holdout.jsonl")
    for kb in (base, grow(base, 3000)):
        for text in texts:
            assert retrieve(text, embedder, kb, options=options) == retrieve(
                text, embedder, kb, options=replace(options, candidate_rows=None)), text


def _scored(embedder: HashingEmbedder, kb: KnowledgeBase, text: str) -> int:
    clean, _ = strip_distractors(" ".join(text.split()))
    masked = mask_words(clean, kb.object_vocabulary)  # both vectors, as retrieve() embeds them
    return stage1_candidates(embedder.embed([clean, masked] if masked != clean else [clean]), kb,
                             RetrievalOptions().scoring,
                             lex_hits=kb.task_lexical.hits(lexical_text(clean)), cls=action_class(clean),
                             named=_named_categories(clean, kb, RetrievalOptions()), n_best=N_CANDIDATES).n_scored


def test_entries_scored_per_query_stay_bounded_as_the_database_grows(embedder: HashingEmbedder,
                                                                      base: KnowledgeBase) -> None:
    texts = _texts("paraphrases.jsonl")
    worst = {}
    for size in (9, 1000, 10_000):
        kb = base if size == 9 else grow(base, size)
        worst[size] = max(_scored(embedder, kb, t) for t in texts)
    assert worst[9] == 9  # every entry of the real database
    # at most the entries of the rows fetched for the two vectors plus the 9 real entries the
    # lexicon can hit: the same bound at 1 000 and 10 000 entries (the synthetic ones never widen it)
    assert max(worst.values()) <= 2 * INITIAL_ROWS + 9, worst


def _scores_apart(r: RetrievalResult) -> tuple[RetrievalResult, list[float]]:
    """``r`` with its stage-1 scores taken out, and those scores."""
    scores = [r.task_score, r.action_score, *(s for _, s in r.candidates), *(w for _, w in r.sources)]
    bare = replace(r, task_score=0.0, action_score=0.0, candidates=tuple((i, 0.0) for i, _ in r.candidates),
                   sources=tuple((i, 0.0) for i, _ in r.sources))
    return bare, scores


def test_the_exact_prefilter_of_a_large_index_changes_no_result(embedder: HashingEmbedder, base: KnowledgeBase) -> None:
    kb = grow(base, PREFILTER_MIN_ROWS)
    assert kb.task_index.prefilter is not None  # rows searched through the 8-bit copy (retrieval.prefilter)
    plain_index = replace(kb.task_index)
    plain_index.prefilter = None
    plain = replace(kb, task_index=plain_index)
    for text in _texts("paraphrases.jsonl"):
        got = retrieve(text, embedder, kb)
        assert got == retrieve(text, embedder, kb, options=EXHAUSTIVE), text
        # against a flat search: the same entries, decisions and gains; the scores of the same rows,
        # up to float32 rounding (FAISS's flat kernel rounds a row's inner product by its position)
        bare, scores = _scores_apart(got)
        flat_bare, flat_scores = _scores_apart(retrieve(text, embedder, plain))
        assert bare == flat_bare, text
        np.testing.assert_allclose(scores, flat_scores, rtol=0, atol=1e-6)
