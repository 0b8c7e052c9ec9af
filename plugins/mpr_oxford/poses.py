"""Oxford Radar RobotCar poses from ``gps/ins.csv`` (or ``gps/gps.csv``) and timestamp sync.

Positions are UTM metres: x = easting, y = northing (east-north-up). The INS yaw is a NED
heading (clockwise from north); the ENU yaw counter-clockwise from east is ``pi/2 - yaw``.
``gps.csv`` has no heading, so the yaw comes from the direction of travel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mpr.data.sync import nearest_index
from mpr.errors import DatasetError

INS_COLUMNS = ("timestamp", "northing", "easting", "yaw")
GPS_COLUMNS = ("timestamp", "northing", "easting")
GPS_FALLBACK_INDEX = {"timestamp": 0, "northing": 8, "easting": 9}


@dataclass
class PoseTrack:
    """Time-sorted planar poses; ``yaw`` is unwrapped so that it interpolates linearly."""

    t_us: np.ndarray  # float64
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray

    def at(self, t_us: np.ndarray, tolerance_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Interpolated (K x 3 x, y, yaw) at ``t_us`` and a mask: is a pose sample within
        ``tolerance_s`` of each time?"""
        t = np.asarray(t_us, dtype=np.float64)
        gap = nearest_gap_us(self.t_us, t)
        ok = gap <= tolerance_s * 1e6
        yaw = np.interp(t, self.t_us, self.yaw)
        yaw = np.mod(yaw + math.pi, 2 * math.pi) - math.pi
        xyw = np.stack([np.interp(t, self.t_us, self.x), np.interp(t, self.t_us, self.y), yaw], 1)
        return xyw, ok


def nearest_gap_us(sorted_t: np.ndarray, t: np.ndarray) -> np.ndarray:
    """|t - nearest sorted_t| for each ``t``."""
    if len(sorted_t) == 0:
        return np.full(len(t), np.inf)
    idx = nearest_index(sorted_t, t)
    return np.abs(np.asarray(t, dtype=np.float64) - np.asarray(sorted_t, dtype=np.float64)[idx])


def _columns(path: Path, wanted: tuple[str, ...], fallback: dict[str, int] | None) -> list[int]:
    try:
        with path.open() as fh:
            header = fh.readline().strip().split(",")
    except OSError as exc:
        raise DatasetError(path, f"cannot read ({exc})") from exc
    names = [h.strip().lower() for h in header]
    if all(w in names for w in wanted):
        return [names.index(w) for w in wanted]
    if fallback is not None and len(names) > max(fallback.values()):
        return [fallback[w] for w in wanted]
    missing = [w for w in wanted if w not in names]
    raise DatasetError(
        path, f"header lacks column(s) {', '.join(missing)}; found: {', '.join(header)}"
    )


def _load(path: Path, cols: list[int]) -> np.ndarray:
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1, usecols=cols, dtype=np.float64, ndmin=2)
    except (ValueError, OSError) as exc:
        raise DatasetError(path, f"malformed pose table ({exc})") from exc
    if len(data) == 0:
        raise DatasetError(path, "pose table has no rows")
    if not np.isfinite(data).all():
        row = int(np.flatnonzero(~np.isfinite(data).all(axis=1))[0]) + 2
        raise DatasetError(path, f"non-finite value on line {row}")
    return data[np.argsort(data[:, 0], kind="stable")]


def read_ins(path: Path) -> PoseTrack:
    """Poses from ``ins.csv`` (header names the columns)."""
    data = _load(path, _columns(path, INS_COLUMNS, None))
    t, north, east, yaw_ned = data.T
    return PoseTrack(t, east, north, np.unwrap(math.pi / 2 - yaw_ned))


def read_gps(path: Path) -> PoseTrack:
    """Poses from ``gps.csv``; yaw is the direction of travel."""
    data = _load(path, _columns(path, GPS_COLUMNS, GPS_FALLBACK_INDEX))
    t, north, east = data.T
    if len(t) > 1:
        yaw = np.unwrap(np.arctan2(np.gradient(north), np.gradient(east)))
    else:
        yaw = np.zeros(1)
    return PoseTrack(t, east, north, yaw)
