"""Validation after each epoch: AR@1 of the split's val queries against its database, with
the evaluation protocol (``mpr.evaluation``: exact L2 retrieval, correct within radius,
queries without a database frame in reach left out)."""

from __future__ import annotations

import numpy as np

from ..data.split import Split, has_neighbour, positions
from ..evaluation.metrics import correct_matches, recall_at
from ..evaluation.retrieval import search


def recall_at_1(
    split: Split, query_desc: np.ndarray, db_desc: np.ndarray, radius: float
) -> float:
    """AR@1 (percent) of the val queries; NaN when there are none."""
    if len(split.val_query) == 0 or len(split.database) == 0:
        return float("nan")
    q_xy, db_xy = positions(split.val_query), positions(split.database)
    found = search(db_desc, query_desc, k=1)
    correct = correct_matches(found.indices, q_xy, db_xy, radius)
    return recall_at(correct, has_neighbour(q_xy, db_xy, radius), [1])[1]
