"""Which sensors of a frame a weather augmentation touches, and small shared helpers."""

from __future__ import annotations

import math

import numpy as np

from mpr.errors import RecipeError
from mpr.frames import Frame, PointCloud, PolarScan, SensorData


def is_radar_name(name: str) -> bool:
    return "radar" in name.lower()


def lidar_sensors(frame: Frame, requested: list[str] | None, component: str) -> list[str]:
    """The LiDAR point clouds to change: the named ones, or (None) every point-cloud sensor
    whose name does not contain "radar" (radar point clouds are left to radar models)."""
    if requested is None:
        return [n for n, d in frame.sensors.items()
                if isinstance(d, PointCloud) and not is_radar_name(n)]
    return _check_named(frame, requested, component, (PointCloud,))


def radar_sensors(frame: Frame, requested: list[str] | None, component: str) -> list[str]:
    """The radar data to change: the named sensors, or (None) every polar scan and every
    point-cloud sensor whose name contains "radar"."""
    if requested is None:
        return [n for n, d in frame.sensors.items()
                if isinstance(d, PolarScan) or (isinstance(d, PointCloud) and is_radar_name(n))]
    return _check_named(frame, requested, component, (PointCloud, PolarScan))


def _check_named(
    frame: Frame, requested: list[str], component: str, kinds: tuple[type, ...]
) -> list[str]:
    valid = ", ".join(sorted(frame.sensors)) or "none"
    for name in requested:
        if name not in frame.sensors:
            raise RecipeError(f"{component}: sensors lists '{name}', but frame {frame.id} has "
                              f"sensors {valid}")
        data: SensorData = frame.sensors[name]
        if not isinstance(data, kinds):
            allowed = " or ".join(k.__name__ for k in kinds)
            raise RecipeError(f"{component}: sensor '{name}' holds {type(data).__name__}; this "
                              f"augmentation changes {allowed}")
    return list(requested)


def check_rate(value: float, name: str, component: str) -> float:
    if not (isinstance(value, (int, float)) and value >= 0 and math.isfinite(value)):
        raise RecipeError(f"{component}: {name} must be a finite number >= 0, got {value!r}")
    return float(value)


def check_positive(value: float, name: str, component: str) -> float:
    if not (isinstance(value, (int, float)) and value > 0 and math.isfinite(value)):
        raise RecipeError(f"{component}: {name} must be a finite number > 0, got {value!r}")
    return float(value)


def intensity_column(cloud: PointCloud, field: str, component: str, sensor: str) -> int:
    """Index of the intensity field, with an error naming the fields that exist."""
    if field not in cloud.fields:
        raise RecipeError(f"{component}: sensor '{sensor}' has no field '{field}' (fields: "
                          f"{', '.join(cloud.fields)}); set intensity_field")
    return cloud.fields.index(field)


def db_per_km_to_per_m(db_per_km: float) -> float:
    """A power attenuation in dB/km as an extinction coefficient in 1/m."""
    return db_per_km * math.log(10.0) / 10.0 / 1000.0


def ranges(points: np.ndarray) -> np.ndarray:
    """3-D range (float64) of each row of an N x C point array."""
    xyz = points[:, :3].astype(np.float64)
    return np.sqrt(np.einsum("ij,ij->i", xyz, xyz))
