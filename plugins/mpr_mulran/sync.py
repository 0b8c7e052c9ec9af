"""MulRan poses at radar times (vectorised); nearest-stamp pairing is ``mpr.data.sync``."""

from __future__ import annotations

import numpy as np


def planar(poses: np.ndarray) -> np.ndarray:
    """K x 3 (x, y, yaw) of K x 3 x 4 [R | t] poses."""
    return np.column_stack(
        [poses[:, 0, 3], poses[:, 1, 3], np.arctan2(poses[:, 1, 0], poses[:, 0, 0])]
    )


def interpolate(query: np.ndarray, stamps: np.ndarray, xyyaw: np.ndarray) -> np.ndarray:
    """x, y, yaw at each query time, linear between the bracketing poses (yaw along the shorter
    arc); clamped to the first/last pose outside their time span."""
    query = np.asarray(query, dtype=np.int64)
    hi = np.clip(np.searchsorted(stamps, query), 1, max(len(stamps) - 1, 1))
    lo = hi - 1
    if len(stamps) == 1:
        return np.repeat(xyyaw[:1], len(query), axis=0)
    span = (stamps[hi] - stamps[lo]).astype(np.float64)
    w = np.clip((query - stamps[lo]).astype(np.float64) / np.maximum(span, 1.0), 0.0, 1.0)
    a, b = xyyaw[lo], xyyaw[hi]
    dyaw = np.angle(np.exp(1j * (b[:, 2] - a[:, 2])))
    out = a + w[:, None] * (b - a)
    out[:, 2] = np.angle(np.exp(1j * (a[:, 2] + w * dyaw)))
    return out
