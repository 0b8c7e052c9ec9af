"""Point-cloud preprocessing shared by the BEV representations: filtering and voxel thinning.

Everything is vectorised; the only per-call allocations are a handful of N-element arrays.
"""

from __future__ import annotations

import math

import numpy as np


def select_points(
    points: np.ndarray,
    extent: float,
    z_min: float | None,
    z_max: float | None,
    square: bool = False,
    crop_3d: bool = False,
) -> np.ndarray:
    """The rows of ``points`` (N x C float32) a BEV of half-size ``extent`` metres keeps.

    Non-finite x/y/z are dropped; the height band keeps ``z_min < z < z_max`` (None: no bound);
    the extent keeps horizontal range ``< extent`` (``square``: ``|x| < extent`` and
    ``|y| < extent``); ``crop_3d`` additionally keeps only 3-D range ``< extent`` (what the
    reference does before voxel downsampling). Returns an M x 3 float32 view of kept x, y, z.
    """
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    if square:
        # NaN compares False, so the extent test already drops NaN x / y.
        keep = (np.abs(x) < extent) & (np.abs(y) < extent)
        if crop_3d:
            keep &= x * x + y * y + z * z < extent * extent
    else:
        r2 = x * x + y * y
        if crop_3d:
            r2 = r2 + z * z
        keep = r2 < np.float32(extent * extent)  # False for NaN / Inf in x or y (or z)
    if z_min is not None:
        keep &= z > z_min
    if z_max is not None:
        keep &= z < z_max
    if not (crop_3d or z_min is not None or z_max is not None):
        keep &= np.isfinite(z)
    # ``take`` with indices is an order of magnitude faster than boolean row indexing.
    return points.take(np.flatnonzero(keep), axis=0)[:, :3]


def voxel_downsample(xyz: np.ndarray, voxel_size: float) -> np.ndarray:
    """Centroids of the occupied voxels of an N x 3 cloud (Open3D ``voxel_down_sample`` grid).

    The grid is anchored at the cloud's minimum corner minus half a voxel, as Open3D anchors
    it, and each occupied voxel is replaced by the mean of its points. Grouping uses two
    16-bit radix passes (numpy's stable sort on uint16), which is several times faster than
    sorting 64-bit keys.
    """
    if len(xyz) == 0 or voxel_size <= 0:
        return xyz
    inv = np.float32(1.0 / voxel_size)
    lows = [float(xyz[:, a].min()) for a in range(3)]  # per column: axis-0 reductions of
    highs = [float(xyz[:, a].max()) for a in range(3)]  # N x 3 arrays are slow
    sizes = [int((hi - lo) / voxel_size) + 2 for lo, hi in zip(lows, highs, strict=True)]
    if math.prod(sizes) >= 1 << 62:  # absurd extents (e.g. unbounded garbage z): no int keys
        return _voxel_centroids_by_rows(xyz, voxel_size, lows)
    key = np.zeros(len(xyz), dtype=np.int64)
    for axis in range(3):
        origin = np.float32(lows[axis] - 0.5 * voxel_size)
        index = ((xyz[:, axis] - origin) * inv).astype(np.int64)  # >= 0: truncation = floor
        key *= sizes[axis]
        key += index
    order = _argsort_keys(key, math.prod(sizes))
    sorted_key = key[order]
    starts = np.empty(len(key), dtype=bool)
    starts[0] = True
    np.not_equal(sorted_key[1:], sorted_key[:-1], out=starts[1:])
    group = np.cumsum(starts) - 1
    n_groups = int(group[-1]) + 1
    counts = np.bincount(group, minlength=n_groups).astype(np.float64)
    out = np.empty((n_groups, 3), dtype=np.float32)
    pts = xyz.take(order, axis=0)
    for axis in range(3):
        out[:, axis] = np.bincount(group, weights=pts[:, axis], minlength=n_groups) / counts
    return out


def _voxel_centroids_by_rows(xyz: np.ndarray, voxel_size: float, lows: list[float]) -> np.ndarray:
    """The same centroids grouped with ``np.unique`` over float voxel-index rows (slow path)."""
    origin = np.asarray(lows, dtype=np.float64) - 0.5 * voxel_size
    index = np.floor((xyz.astype(np.float64) - origin) / voxel_size)
    _, group = np.unique(index, axis=0, return_inverse=True)
    group = group.ravel()
    counts = np.bincount(group).astype(np.float64)
    return np.stack(
        [np.bincount(group, weights=xyz[:, a]) / counts for a in range(3)], axis=1
    ).astype(np.float32)


def _argsort_keys(key: np.ndarray, n_keys: int) -> np.ndarray:
    """A permutation sorting non-negative integer keys below ``n_keys`` (LSD radix, 16 bits)."""
    if n_keys <= 1 << 16:
        return np.argsort(key.astype(np.uint16), kind="stable")
    order = np.argsort((key & 0xFFFF).astype(np.uint16), kind="stable")
    shift = 16
    while (n_keys - 1) >> shift:
        digit = ((key[order] >> shift) & 0xFFFF).astype(np.uint16)
        order = order[np.argsort(digit, kind="stable")]
        shift += 16
    return order
