"""Rigid transforms from nuScenes' translation + [w, x, y, z] quaternion records."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def quaternion_matrix(q: Sequence[float]) -> np.ndarray:
    """3 x 3 rotation matrix of a quaternion given as [w, x, y, z] (normalised first)."""
    w, x, y, z = (float(v) for v in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if n == 0.0:
        raise ValueError("zero quaternion")
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def quaternion_yaw(q: Sequence[float]) -> float:
    """Heading (rotation about z, radians) of a [w, x, y, z] quaternion."""
    w, x, y, z = (float(v) for v in q)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def transform_matrix(
    translation: Sequence[float], rotation: Sequence[float], inverse: bool = False
) -> np.ndarray:
    """4 x 4 homogeneous transform child -> parent (or parent -> child with ``inverse``)."""
    r = quaternion_matrix(rotation)
    t = np.asarray(translation, dtype=np.float64)
    out = np.eye(4)
    if inverse:
        out[:3, :3] = r.T
        out[:3, 3] = -r.T @ t
    else:
        out[:3, :3] = r
        out[:3, 3] = t
    return out
