"""The exact 8-bit pre-scan of a large flat index (retrieval/prefilter.py) and the per-entry scores of EntryIndex.

* the answer is an exact top k (against float64 scores of every row) and agrees with
  ``IndexFlatIP.search`` (scores within float32 rounding, the same rows away from ties), for k from
  1 to more rows than the index has, on random rows, on queries near a row, with tied (duplicate)
  rows;
* rows packed so close that the 8-bit error exceeds their spread force the pre-scan to grow, and
  the answer is still the flat one;
* the bound holds: every row's 8-bit score is within ``eps`` of its exact score;
* ``EntryIndex.entry_scores`` (entries a row search did not reach, scored in stacks by row count)
  gives each entry's best row with the bits of a per-entry product;
* an ``EntryIndex`` from ``PREFILTER_MIN_ROWS`` rows uses it, and its row and entry searches agree
  with those of the same index without it.
"""

from __future__ import annotations

import faiss
import numpy as np
import numpy.typing as npt
import pytest

from retrieval.index import PREFILTER_MIN_ROWS, EntryIndex
from retrieval.prefilter import FIRST_FACTOR, ExactPrefilter


def _unit(a: npt.NDArray[np.float64]) -> npt.NDArray[np.float32]:
    a = np.asarray(a, dtype=np.float32)
    return np.ascontiguousarray(a / np.linalg.norm(a, axis=1, keepdims=True), dtype=np.float32)


def _flat(rows: npt.NDArray[np.float32]) -> faiss.IndexFlatIP:
    index = faiss.IndexFlatIP(rows.shape[1])
    index.add(rows)
    return index


def _assert_exact_top_k(flat: faiss.IndexFlatIP, pre: ExactPrefilter, queries: npt.NDArray[np.float32],
                        ks: tuple[int, ...]) -> None:
    """The prefilter's answer is an exact top k: its rows' scores are theirs (float32 rounding),
    best first, no row left out scores above the last one kept, and it agrees with the flat search."""
    rows_all = flat.reconstruct_n(0, flat.ntotal).astype(np.float64)
    for q in queries:
        truth = rows_all @ q.astype(np.float64)
        for k in ks:
            got_scores, got_rows = pre.search(q, k)
            n = min(k, flat.ntotal)
            assert len(got_rows) == len(set(got_rows.tolist())) == n, k
            np.testing.assert_allclose(got_scores, truth[got_rows], atol=1e-6)
            assert np.all(np.diff(got_scores) <= 0), k
            left_out = np.setdiff1d(np.arange(flat.ntotal), got_rows)
            assert len(left_out) == 0 or truth[left_out].max() <= got_scores[-1] + 1e-6, k
            scores, rows = flat.search(q[None], k)
            np.testing.assert_allclose(got_scores, scores[0][:n], atol=1e-6)
            clear = got_scores > got_scores[-1] + 1e-6  # away from the last score a tie cannot swap rows
            assert set(got_rows[clear]) == set(rows[0][:n][clear]), k


@pytest.fixture(scope="module")
def tied_rows() -> npt.NDArray[np.float32]:
    rng = np.random.default_rng(1)
    rows = _unit(rng.standard_normal((3000, 64)))
    rows[100:110] = rows[5]  # ties
    rows[2000:2040] = rows[7]
    return rows


def test_prefilter_answer_is_the_exact_top_k_ties_included(tied_rows: npt.NDArray[np.float32]) -> None:
    rng = np.random.default_rng(2)
    flat = _flat(tied_rows)
    pre = ExactPrefilter(flat)
    queries = np.vstack([tied_rows[[5, 7, 9]], _unit(tied_rows[:6] + 0.3 * rng.standard_normal((6, 64))),
                         _unit(rng.standard_normal((3, 64)))])
    _assert_exact_top_k(flat, pre, queries, (1, 3, 11, 256, 3000, 5000))


def test_prefilter_bound_holds_for_every_row(tied_rows: npt.NDArray[np.float32]) -> None:
    flat = _flat(tied_rows)
    pre = ExactPrefilter(flat)
    sq = pre._sq
    q = _unit(np.random.default_rng(3).standard_normal((1, 64)))
    approx, rows = sq.search(q, flat.ntotal)
    exact = tied_rows[rows[0]] @ q[0]
    assert np.max(np.abs(exact - approx[0])) < pre.eps


def test_prefilter_grows_until_the_bound_proves_the_answer() -> None:
    rng = np.random.default_rng(4)
    centre = rng.standard_normal(64)
    rows = _unit(centre + 0.002 * rng.standard_normal((4000, 64)))  # spread far below the 8-bit error
    flat = _flat(rows)
    pre = ExactPrefilter(flat)
    sq_searches: list[int] = []
    search = pre._sq.search
    pre._sq.search = lambda q, m: (sq_searches.append(m), search(q, m))[1]  # type: ignore[method-assign]
    _assert_exact_top_k(flat, pre, _unit(centre[None] + 0.001 * rng.standard_normal((5, 64))), (10,))
    assert max(sq_searches) > 10 * FIRST_FACTOR  # it had to fetch more than the first pre-scan


def test_entry_index_uses_the_prefilter_from_its_threshold() -> None:
    rng = np.random.default_rng(5)
    rows = _unit(rng.standard_normal((PREFILTER_MIN_ROWS, 32)))
    owners = [i // 3 for i in range(PREFILTER_MIN_ROWS)]
    big = EntryIndex.build(rows, owners)
    assert big.prefilter is not None
    plain = EntryIndex(faiss_index=big.faiss_index, row_entry=big.row_entry, n_entries=big.n_entries)
    plain.prefilter = None
    assert EntryIndex.build(rows[:1000], owners[:1000]).prefilter is None
    for q in _unit(rows[:5] + 0.5 * rng.standard_normal((5, 32))):
        for k in (1, 256):
            a, b = big.search_rows(q, k), plain.search_rows(q, k)
            np.testing.assert_allclose(a[0], b[0], atol=1e-6)
            assert np.array_equal(a[1][:-1], b[1][:-1])  # random rows: no ties
        assert [e for e, _ in big.search(q, 3)] == [e for e, _ in plain.search(q, 3)]


def test_entry_scores_are_each_entrys_best_row_as_a_per_entry_product() -> None:
    rng = np.random.default_rng(6)
    owners = np.unique(np.sort(rng.integers(0, 400, size=1500)), return_inverse=True)[1]  # 1 to ~10 rows each
    rows = _unit(rng.standard_normal((1500, 48)))
    index = EntryIndex.build(rows, owners.tolist())
    q = _unit(rng.standard_normal((1, 48)))[0]
    entries = rng.choice(index.n_entries, size=150, replace=False)
    expected = [float(np.max(rows[owners == e] @ q)) for e in entries]  # one product per entry, as before
    assert index.entry_scores(q, entries).tolist() == expected
    assert index.entry_scores(q, np.array([], dtype=np.int64)).shape == (0,)
