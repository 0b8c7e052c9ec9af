"""Area-averaging resampling of a scanning-radar polar image onto the polar BEV grid.

Output row ``v`` covers ranges ``[v, v + 1) * max_range / rows``; output column ``u`` covers
the azimuths whose point-projection column is ``u`` (``u = floor(0.5 (1 - az / pi) cols)``), so
LiDAR points and radar cells of one scene line up. Source bin ``j`` is centred on range
``j * range_resolution + range_offset`` and is one bin wide; source row ``i`` owns the
azimuths nearer to ``azimuths[i]`` than to any other row's azimuth (its Voronoi arc on the
circle), so rows that are unsorted or unevenly spaced still land where they belong. Every
output cell is the overlap-weighted mean of the source cells it covers.
"""

from __future__ import annotations

import math

import numpy as np

from mpr.errors import MprError
from mpr.frames import PolarScan


def interval_overlaps(lo: np.ndarray, hi: np.ndarray, n_cells: int) -> np.ndarray:
    """n_cells x len(lo) lengths of overlap of ``[lo, hi)`` with the unit cells ``[k, k+1)``."""
    k = np.arange(n_cells, dtype=np.float64)[:, None]
    return np.clip(np.minimum(hi[None, :], k + 1.0) - np.maximum(lo[None, :], k), 0.0, None)


def range_weights(
    n_bins: int, resolution: float, offset: float, rows: int, max_range: float
) -> tuple[np.ndarray, int]:
    """Rows x used-bins overlap weights (in output-row units) and the number of bins used."""
    scale = rows / max_range
    first_outside = math.ceil((max_range - offset) / resolution + 0.5)
    used = int(min(n_bins, max(first_outside, 0)))
    centres = np.arange(used, dtype=np.float64) * resolution + offset
    lo = (centres - 0.5 * resolution) * scale
    hi = (centres + 0.5 * resolution) * scale
    return interval_overlaps(lo, hi, rows), used


def azimuth_weights(azimuths: np.ndarray, cols: int) -> np.ndarray:
    """Cols x rows-of-the-scan overlap weights (in output-column units) of each row's arc."""
    centre = np.mod(0.5 * (1.0 - azimuths / math.pi) * cols, cols)
    n = len(centre)
    if n == 1:
        lo, hi = centre - 0.5 * cols, centre + 0.5 * cols
    else:
        order = np.argsort(centre, kind="stable")
        ordered = centre[order]
        gap_next = np.empty(n)
        gap_next[:-1] = np.diff(ordered)
        gap_next[-1] = ordered[0] + cols - ordered[-1]
        gap_prev = np.roll(gap_next, 1)
        lo = np.empty(n)
        hi = np.empty(n)
        lo[order] = ordered - 0.5 * gap_prev
        hi[order] = ordered + 0.5 * gap_next
    # Bring each arc's start into [0, cols) and split arcs that wrap past the last column.
    shift = np.floor(lo / cols) * cols
    lo, hi = lo - shift, hi - shift
    weights = interval_overlaps(lo, np.minimum(hi, cols), cols)
    wrapped = hi > cols
    if wrapped.any():
        weights += interval_overlaps(np.zeros(n), np.where(wrapped, hi - cols, 0.0), cols)
    return weights


def power_scale(power: np.ndarray) -> float:
    """The divisor that maps a power image to [0, 1]: 255 for uint8, the dtype's maximum for
    other integer types, 1 for floating point (taken as already on a 0..1 scale)."""
    if power.dtype == np.uint8:
        return 255.0
    if np.issubdtype(power.dtype, np.integer):
        return float(np.iinfo(power.dtype).max)
    return 1.0


def resample_polar_scan(scan: PolarScan, rows: int, cols: int, max_range: float) -> np.ndarray:
    """A rows x cols float32 image in [0, 1] from a polar scan (area averaging, see module)."""
    power = np.asarray(scan.power)
    if not scan.range_resolution > 0:
        raise MprError(
            f"polar scan range_resolution must be > 0 metres per bin, got {scan.range_resolution}"
        )
    if power.shape[0] == 0 or power.shape[1] == 0:
        return np.zeros((rows, cols), dtype=np.float32)
    azimuths = np.asarray(scan.azimuths, dtype=np.float64)
    if not np.all(np.isfinite(azimuths)):
        bad = int(np.flatnonzero(~np.isfinite(azimuths))[0])
        raise MprError(f"polar scan row {bad} has a non-finite azimuth ({azimuths[bad]})")
    w_range, used = range_weights(
        power.shape[1], float(scan.range_resolution), float(scan.range_offset), rows, max_range
    )
    if used == 0:
        return np.zeros((rows, cols), dtype=np.float32)
    w_az = azimuth_weights(azimuths, cols)
    values = power[:, :used].astype(np.float32)
    values = np.nan_to_num(values, nan=0.0, posinf=0.0, neginf=0.0)
    image = (w_range.astype(np.float32) @ values.T) @ w_az.T.astype(np.float32)
    coverage = np.outer(w_range.sum(axis=1), w_az.sum(axis=1))
    covered = coverage > 1e-9
    image = np.divide(image, coverage, out=np.zeros_like(image), where=covered)
    image *= np.float32(1.0 / power_scale(power))
    return np.clip(image, 0.0, 1.0).astype(np.float32, copy=False)
