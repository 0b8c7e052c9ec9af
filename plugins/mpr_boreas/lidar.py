"""Boreas Velodyne Alpha-Prime scans (``lidar/<t>.bin``).

float32, 6 values per point: x, y, z (m, LiDAR frame), intensity, laser id, t (s relative to
the file's timestamp; the scan's temporal middle).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mpr.errors import DatasetError

FIELDS = ("x", "y", "z", "intensity", "laser_id", "time")
RECORD_BYTES = 4 * len(FIELDS)


def size_problem(size: int) -> str | None:
    """Why a .bin of ``size`` bytes cannot be a Boreas scan, if it cannot."""
    if size == 0:
        return "empty file"
    if size % RECORD_BYTES:
        return (
            f"truncated: {size} bytes is not a multiple of {RECORD_BYTES} "
            "(6 float32 per point: x, y, z, intensity, laser id, t)"
        )
    return None


def read_lidar_bin(path: Path) -> np.ndarray:
    """N x 6 float32 points; NaN/Inf coordinates are an error."""
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise DatasetError(path, "file not found") from None
    problem = size_problem(size)
    if problem:
        raise DatasetError(path, problem)
    points = np.fromfile(path, dtype="<f4").reshape(-1, len(FIELDS))
    bad = ~np.isfinite(points[:, :3]).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise DatasetError(
            path, f"{int(bad.sum())} points with NaN/Inf coordinates (first at index {first})"
        )
    return points
