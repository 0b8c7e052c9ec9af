"""FAISS retrieval: exact order, ties, k capping, approximate indexes, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from mpr.evaluation.retrieval import RetrievalError, search


def test_exact_neighbours_and_squared_distances() -> None:
    db = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]], dtype=np.float32)
    q = np.array([[0.9, 0.0], [2.9, 0.0]], dtype=np.float32)
    res = search(db, q, k=2)
    assert res.indices.tolist() == [[1, 0], [2, 1]]
    np.testing.assert_allclose(res.distances, [[0.01, 0.81], [0.01, 3.61]], rtol=1e-5)


def test_ties_ordered_by_database_index_and_k_capped() -> None:
    db = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]], dtype=np.float32)
    res = search(db, np.zeros((1, 2), np.float32), k=50)
    assert res.k == 4
    assert res.indices.tolist() == [[0, 1, 2, 3]]


@pytest.mark.parametrize("kind", ["hnsw", "ivf"])
def test_approximate_indexes_find_near_duplicates(kind: str) -> None:
    rng = np.random.default_rng(0)
    db = rng.normal(size=(3000, 32)).astype(np.float32)
    q = db[:100] + 0.001
    res = search(db, q, k=5, kind=kind)
    assert (res.indices[:, 0] == np.arange(100)).mean() >= 0.95


def test_bad_input() -> None:
    db = np.zeros((3, 4), np.float32)
    with pytest.raises(RetrievalError, match="dimensions"):
        search(db, np.zeros((1, 5), np.float32), 1)
    with pytest.raises(RetrievalError, match="empty"):
        search(np.zeros((0, 4), np.float32), np.zeros((1, 4), np.float32), 1)
    with pytest.raises(RetrievalError, match="NaN"):
        search(db, np.full((1, 4), np.nan, np.float32), 1)
    with pytest.raises(RetrievalError, match="valid: flat, hnsw, ivf"):
        search(db, np.zeros((1, 4), np.float32), 1, kind="lsh")


def test_copies_of_a_database_row_count_once_at_the_nearest() -> None:
    from mpr.evaluation.retrieval import Neighbours, merge_copies

    # 3 rows x 2 copies: index c * 3 + r; query 0 finds row 1 twice, then rows 2 and 0
    found = Neighbours(
        indices=np.array([[4, 1, 2, 3, 0, 5], [5, 2, -1, -1, -1, -1]]),
        distances=np.array([[0.1, 0.2, 0.3, 0.4, 0.5, 0.6], [0.1, 0.2] + [np.inf] * 4],
                           np.float32),
    )  # fmt: skip
    merged = merge_copies(found, rows=3, k=3)
    assert merged.indices.tolist() == [[1, 2, 0], [2, -1, -1]]
    np.testing.assert_allclose(merged.distances[0], [0.1, 0.3, 0.4])
    assert np.isinf(merged.distances[1, 1:]).all()
