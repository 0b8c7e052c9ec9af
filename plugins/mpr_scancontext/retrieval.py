"""Scan Context's two-stage search: ring-key candidates, then the column-shift distance."""

from __future__ import annotations

import numpy as np

from mpr.errors import MprError
from mpr.evaluation.retrieval import Neighbours
from mpr.retrievers import descriptor_grids

from .distance import ring_key, shift_distances


class ScanContextRetriever:
    """Retrieves with Scan Context's own search (Kim and Kim, IROS 2018, section III-C).

    Stage 1: the ``candidates`` nearest database ring keys (L2). Stage 2: the exact
    column-shift-aligned cosine distance to each candidate, over every shift. Descriptors are
    the flattened ``rings`` x ``sectors`` grids; their scale does not change stage 2, and the
    ring keys are compared on the grids as given (after the model's L2 normalisation they
    compare the shape of the radial profile).
    """

    def __init__(self, rings: int = 20, sectors: int = 60, candidates: int = 10) -> None:
        if rings < 1 or sectors < 1 or candidates < 1:
            raise MprError(
                f"scan_context retrieval needs rings, sectors, candidates >= 1; got "
                f"{rings}, {sectors}, {candidates}"
            )
        self.rings = int(rings)
        self.sectors = int(sectors)
        self.candidates = int(candidates)

    @property
    def name(self) -> str:
        return "scan_context"

    def _grids(self, what: str, x: np.ndarray) -> np.ndarray:
        return descriptor_grids(
            x, self.rings, self.sectors, what, "scan_context retrieval", "rings/sectors", np.float32
        )

    def search(self, database: np.ndarray, queries: np.ndarray, k: int) -> Neighbours:
        """The ``k`` best database rows per query by Scan Context distance, nearest first.

        The ``candidates`` nearest ring keys are re-ranked by the stage-2 distance (ties by
        database index); when ``k`` is larger, the next rows follow in ring-key order with
        their stage-2 distances. So the first ``candidates`` rows, the top-1 among them, do not
        depend on ``k``: ``mpr eval`` (k = its largest recall@N) and a ``PlaceDatabase``
        (any k) rank alike.
        """
        db = self._grids("database", database)
        qs = self._grids("query", queries)
        if len(db) == 0:
            raise MprError("the database is empty: nothing to retrieve from")
        k = max(1, min(int(k), len(db)))
        db_keys, q_keys = ring_key(db), ring_key(qs)
        indices = np.empty((len(qs), k), dtype=np.int64)
        distances = np.empty((len(qs), k), dtype=np.float32)
        for i, (grid, key) in enumerate(zip(qs, q_keys, strict=True)):
            key_dist = ((db_keys - key) ** 2).sum(axis=1)
            near = np.lexsort((np.arange(len(db)), key_dist))[: max(k, self.candidates)]
            dist = np.array([shift_distances(grid, db[c]).min() for c in near])
            n = min(len(near), self.candidates)
            order = np.lexsort((near[:n], dist[:n]))
            order = np.concatenate([order, np.arange(n, len(near))])[:k]
            indices[i] = near[order]
            distances[i] = dist[order]
        return Neighbours(indices=indices, distances=distances)
