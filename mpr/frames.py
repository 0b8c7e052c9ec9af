"""Sensor data containers shared by datasets, augmentations and representations.

Conventions: metres and radians; x forward, y left, z up; azimuths counter-clockwise from +x,
the same convention as ``atan2(y, x)``. All sensors of one frame are expressed in one frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Union

import numpy as np


@dataclass(frozen=True)
class Pose2D:
    """A planar pose: position in metres and heading in radians."""

    x: float
    y: float
    yaw: float = 0.0


@dataclass
class PointCloud:
    """N x C float32 points; the first three columns are x, y, z."""

    points: np.ndarray
    fields: tuple[str, ...] = ("x", "y", "z")

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=np.float32)
        if pts.ndim != 2 or pts.shape[1] < 3:
            raise ValueError(f"points must be N x C with C >= 3, got shape {pts.shape}")
        if len(self.fields) != pts.shape[1]:
            raise ValueError(f"{len(self.fields)} field names for {pts.shape[1]} columns")
        self.points = pts

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def column(self, name: str) -> np.ndarray:
        """One named column."""
        return self.points[:, self.fields.index(name)]


@dataclass
class PolarScan:
    """A scanning-radar image: one row per azimuth, one column per range bin.

    ``azimuths[i]`` is row i's angle (radians, counter-clockwise from +x); bin j lies at range
    ``j * range_resolution + range_offset``.
    """

    power: np.ndarray
    range_resolution: float
    azimuths: np.ndarray = field(default_factory=lambda: np.zeros(0))
    range_offset: float = 0.0

    def __post_init__(self) -> None:
        if self.power.ndim != 2:
            raise ValueError(f"power must be azimuths x bins, got shape {self.power.shape}")
        az = np.asarray(self.azimuths, dtype=np.float64)
        if az.size == 0:
            n = self.power.shape[0]
            az = np.arange(n, dtype=np.float64) * (2 * math.pi / n)
        if az.shape != (self.power.shape[0],):
            raise ValueError(f"{az.size} azimuths for {self.power.shape[0]} rows")
        self.azimuths = az


SensorData = Union[PointCloud, PolarScan]  # noqa: UP007 (runtime alias on 3.10)


@dataclass
class Frame:
    """One time-synchronised multimodal sample."""

    id: str
    timestamp: float
    pose: Pose2D
    sensors: dict[str, SensorData]
    sources: tuple[str, ...] = ()

    def with_sensors(self, **sensors: SensorData) -> Frame:
        """A copy with some sensors replaced."""
        return replace(self, sensors={**self.sensors, **sensors})


def rotate_sensor_data(data: SensorData, angle: float) -> SensorData:
    """The data as seen by the sensor after it turned by ``angle`` (yaw, radians, CCW).

    The world rotates by ``-angle`` in the sensor frame.
    """
    if isinstance(data, PointCloud):
        c, s = math.cos(-angle), math.sin(-angle)
        pts = data.points.copy()
        x, y = pts[:, 0].copy(), pts[:, 1].copy()
        pts[:, 0] = c * x - s * y
        pts[:, 1] = s * x + c * y
        return PointCloud(pts, data.fields)
    if isinstance(data, PolarScan):
        az = np.mod(data.azimuths - angle, 2 * math.pi)
        return PolarScan(data.power, data.range_resolution, az, data.range_offset)
    raise TypeError(f"cannot rotate {type(data).__name__}")


def translate_sensor_data(data: SensorData, dx: float, dy: float) -> SensorData:
    """The data as seen by the sensor after it moved by (dx, dy) metres in its own frame.

    Point clouds move exactly. A polar scan is resampled: each output cell (azimuth, range)
    takes the bilinearly interpolated power of the source scan at the cell's position seen
    from the old sensor origin; cells that fall outside the scanned range get zero power.
    """
    if isinstance(data, PointCloud):
        pts = data.points.copy()
        pts[:, 0] -= dx
        pts[:, 1] -= dy
        return PointCloud(pts, data.fields)
    if isinstance(data, PolarScan):
        return _translate_polar_scan(data, dx, dy)
    raise TypeError(f"cannot translate {type(data).__name__}")


def _translate_polar_scan(scan: PolarScan, dx: float, dy: float) -> PolarScan:
    power = scan.power.astype(np.float32)
    n_az, n_bins = power.shape
    ranges = (np.arange(n_bins, dtype=np.float32) * scan.range_resolution
              + np.float32(scan.range_offset))
    az = scan.azimuths.astype(np.float32)
    # Output cells in the new sensor frame, expressed in the old one.
    x = np.cos(az)[:, None] * ranges[None, :] + np.float32(dx)
    y = np.sin(az)[:, None] * ranges[None, :] + np.float32(dy)
    src_range = np.hypot(x, y)
    a = np.mod(np.arctan2(y, x), np.float32(2 * math.pi))
    # Source rows sorted by azimuth (circularly) to interpolate between neighbours.
    order = np.argsort(np.mod(scan.azimuths, 2 * math.pi))
    az_sorted = np.mod(scan.azimuths[order], 2 * math.pi)
    az_ext = np.concatenate([az_sorted, az_sorted[:1] + 2 * math.pi]).astype(np.float32)
    rows_ext = np.concatenate([order, order[:1]])
    a = np.where(a < az_ext[0], a + np.float32(2 * math.pi), a)
    hi = np.searchsorted(az_ext, a.ravel(), side="right").reshape(a.shape).clip(1, n_az)
    lo = hi - 1
    span = np.maximum(az_ext[hi] - az_ext[lo], np.float32(1e-12))
    wa = np.clip((a - az_ext[lo]) / span, 0.0, 1.0)
    r0, r1 = rows_ext[lo], rows_ext[hi]
    fb = (src_range - np.float32(scan.range_offset)) / np.float32(scan.range_resolution)
    valid = (fb >= -1e-4) & (fb <= n_bins - 1 + 1e-4)
    b0 = np.floor(fb).astype(np.int64).clip(0, max(n_bins - 2, 0))
    wb = (fb - b0).clip(0.0, 1.0)
    flat = power.ravel()
    i00, i10 = r0 * n_bins + b0, r1 * n_bins + b0
    out = ((flat[i00] * (1 - wb) + flat[i00 + 1] * wb) * (1 - wa)
           + (flat[i10] * (1 - wb) + flat[i10 + 1] * wb) * wa)
    out = np.where(valid, out, np.float32(0.0))
    if np.issubdtype(scan.power.dtype, np.integer):
        info = np.iinfo(scan.power.dtype)
        out = np.clip(np.rint(out), info.min, info.max)
    return PolarScan(out.astype(scan.power.dtype), scan.range_resolution, scan.azimuths.copy(),
                     scan.range_offset)
