"""Nearest-timestamp pairing of one sensor's stamps with another's (vectorised)."""

from __future__ import annotations

import numpy as np


def nearest_index(sorted_t: np.ndarray, t: np.ndarray, *, later_on_tie: bool = False) -> np.ndarray:
    """Index of the nearest element of non-empty, sorted ``sorted_t`` for each ``t``.

    A time exactly halfway between two stamps goes to the earlier one (``later_on_tie``: the
    later one); a time at or before the first stamp goes to index 0, one after the last stamp
    to the last index.
    """
    sorted_t = np.asarray(sorted_t)
    t = np.asarray(t)
    if len(sorted_t) == 1:
        return np.zeros(len(t), dtype=np.int64)
    after_first = np.searchsorted(sorted_t, t)
    right = np.clip(after_first, 1, len(sorted_t) - 1)
    left = right - 1
    before, after = t - sorted_t[left], sorted_t[right] - t
    pick_left = (before < after if later_on_tie else before <= after) | (after_first == 0)
    return np.where(pick_left, left, right).astype(np.int64)


def nearest(
    sorted_t: np.ndarray, t: np.ndarray, *, later_on_tie: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """For integer stamps: (nearest index, absolute gap) of each ``t`` in sorted ``sorted_t``.

    With no stamps at all every index is 0 and every gap the largest int64.
    """
    t = np.asarray(t, dtype=np.int64)
    if len(sorted_t) == 0:
        return np.zeros(len(t), dtype=np.int64), np.full(len(t), np.iinfo(np.int64).max)
    idx = nearest_index(sorted_t, t, later_on_tie=later_on_tie)
    return idx, np.abs(np.asarray(sorted_t)[idx] - t)
