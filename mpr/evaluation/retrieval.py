"""Nearest-neighbour retrieval of query descriptors in a database, through FAISS.

Distances are squared L2 (what FAISS returns, and what the max-F1 thresholds sweep).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import MprError
from ..settings import INDEXES

__all__ = [
    "INDEXES",
    "Neighbours",
    "RetrievalError",
    "build_index",
    "checked_pair",
    "merge_copies",
    "ordered",
    "search",
]


class RetrievalError(MprError):
    """Descriptors that cannot be indexed or searched."""


@dataclass
class Neighbours:
    """The top-k database matches of every query, nearest first.

    ``indices`` are database rows (-1 where an approximate index found fewer than k);
    ``distances`` are squared L2 (``inf`` where the index is -1).
    """

    indices: np.ndarray  # Q x k int64
    distances: np.ndarray  # Q x k float32

    @property
    def k(self) -> int:
        return int(self.indices.shape[1])


def _as_matrix(name: str, x: np.ndarray) -> np.ndarray:
    x = np.ascontiguousarray(x, dtype=np.float32)
    if x.ndim != 2:
        raise RetrievalError(f"{name} descriptors must be N x D, got shape {x.shape}")
    if not np.isfinite(x).all():
        raise RetrievalError(f"{name} descriptors contain NaN or inf values")
    return x


def checked_pair(database: np.ndarray, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both as contiguous float32 matrices of one width, the database not empty."""
    queries = _as_matrix("query", queries)
    database = _as_matrix("database", database)
    if len(database) == 0:
        raise RetrievalError("the database is empty: nothing to retrieve from")
    if queries.shape[1] != database.shape[1]:
        raise RetrievalError(
            f"query descriptors have {queries.shape[1]} dimensions but the database has "
            f"{database.shape[1]}"
        )
    return database, queries


def build_index(database: np.ndarray, kind: str = "flat"):  # -> faiss.Index
    """A FAISS index over the database rows: ``flat`` (exact, the default), ``hnsw`` or
    ``ivf`` (approximate, for very large databases)."""
    import faiss

    database = _as_matrix("database", database)
    n, dim = database.shape
    if kind == "flat":
        index = faiss.IndexFlatL2(dim)
    elif kind == "hnsw":
        index = faiss.IndexHNSWFlat(dim, 32)
        index.hnsw.efConstruction = 80
        index.hnsw.efSearch = 128
    elif kind == "ivf":
        nlist = max(1, min(int(4 * math.sqrt(n)), n // 39 or 1))
        index = faiss.index_factory(dim, f"IVF{nlist},Flat", faiss.METRIC_L2)
        index.train(database)
        index.nprobe = max(1, nlist // 8)
    else:
        raise RetrievalError(f"unknown eval.index '{kind}'; valid: {', '.join(INDEXES)}")
    index.add(database)
    return index


def search(
    database: np.ndarray,
    queries: np.ndarray,
    k: int,
    kind: str = "flat",
    chunk: int = 4096,
) -> Neighbours:
    """The ``k`` nearest database rows of each query (k is capped at the database size).

    Rows with equal distances are ordered by database index, so results are deterministic.
    """
    database, queries = checked_pair(database, queries)
    k = max(1, min(int(k), len(database)))
    index = build_index(database, kind)
    dist_parts, idx_parts = [], []
    for start in range(0, len(queries), chunk):
        d, i = index.search(queries[start : start + chunk], k)
        dist_parts.append(d)
        idx_parts.append(i)
    dist = np.concatenate(dist_parts) if dist_parts else np.zeros((0, k), np.float32)
    idx = np.concatenate(idx_parts) if idx_parts else np.zeros((0, k), np.int64)
    return ordered(idx, dist)


def ordered(idx: np.ndarray, dist: np.ndarray) -> Neighbours:
    """Neighbours nearest first, equal distances by database row, missing entries (-1) last:
    the same order whichever search found them."""
    idx = idx.astype(np.int64)
    dist = np.where(idx < 0, np.inf, dist).astype(np.float32)
    order = np.lexsort((np.where(idx < 0, np.iinfo(np.int64).max, idx), dist), axis=1)
    idx = np.take_along_axis(idx, order, axis=1)
    dist = np.take_along_axis(dist, order, axis=1)
    return Neighbours(indices=idx, distances=dist)


def merge_copies(found: Neighbours, rows: int, k: int) -> Neighbours:
    """Neighbours searched in a database of several descriptors per row (copy ``c`` of row
    ``r`` at index ``c * rows + r``) as rows: each row once, at its nearest copy, the first
    ``k`` (-1 / inf where fewer)."""
    k = max(1, min(int(k), rows))
    idx = np.full((len(found.indices), k), -1, np.int64)
    dist = np.full((len(found.indices), k), np.inf, np.float32)
    for q, (got, d) in enumerate(zip(found.indices, found.distances, strict=True)):
        valid = got >= 0
        owner, first = np.unique(got[valid] % rows, return_index=True)
        order = np.argsort(first, kind="stable")[:k]  # nearest first, as searched
        idx[q, : len(order)] = owner[order]
        dist[q, : len(order)] = d[valid][first[order]]
    return Neighbours(indices=idx, distances=dist)
