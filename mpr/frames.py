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
    """The data as seen by the sensor after it moved by (dx, dy) metres in its own frame."""
    if isinstance(data, PointCloud):
        pts = data.points.copy()
        pts[:, 0] -= dx
        pts[:, 1] -= dy
        return PointCloud(pts, data.fields)
    raise TypeError(f"cannot translate {type(data).__name__}: only point clouds move exactly")
