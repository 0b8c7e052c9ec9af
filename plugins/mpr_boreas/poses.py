"""Boreas Applanix pose tables (``applanix/<sensor>_poses.csv``).

Header ``GPSTime,easting,northing,altitude,vel_east,vel_north,vel_up,roll,pitch,heading,...``;
one row per sensor frame, ``GPSTime`` equal to the file stem. Positions are metres in a fixed
east-north-up frame. pyboreas builds the sensor's orientation as
``C_enu_sensor = roll(r) @ pitch(p) @ yaw(heading)`` with the principal rotations
``roll(r) = [[1, 0, 0], [0, c, s], [0, -s, c]]``, ``pitch(p) = [[c, 0, -s], [0, 1, 0], [s, 0, c]]``
and ``yaw(h) = [[c, s, 0], [-s, c, 0], [0, 0, 1]]``; our yaw is the direction of the sensor's
x axis in ENU, ``atan2(C[1, 0], C[0, 0])`` (the z-down -> z-up flip keeps the x axis).
"""

from __future__ import annotations

from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from pathlib import Path

import numpy as np

from mpr.errors import DatasetError

from .timestamps import to_ns

COLUMNS = ("gpstime", "easting", "northing", "roll", "pitch", "heading")


@dataclass
class PoseTable:
    """Time-sorted planar poses of one sensor."""

    t_ns: np.ndarray  # int64
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray


def planar_yaw(roll: np.ndarray, pitch: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """ENU yaw of the sensor x axis for pyboreas' (roll, pitch, heading) convention."""
    c00 = np.cos(pitch) * np.cos(heading)
    c10 = -np.cos(roll) * np.sin(heading) + np.sin(roll) * np.sin(pitch) * np.cos(heading)
    return np.arctan2(c10, c00)


def _stamp(text: str, path: Path, line: int) -> int:
    try:
        return to_ns(int(Decimal(text)))
    except (InvalidOperation, ValueError):
        raise DatasetError(path, f"line {line}: GPSTime {text!r} is not a timestamp") from None


def read_pose_table(path: Path) -> PoseTable:
    """Read a pose CSV; raises ``DatasetError`` naming the file, line and column."""
    try:
        lines = path.read_text().splitlines()
    except FileNotFoundError:
        raise DatasetError(path, "file not found") from None
    except OSError as exc:
        raise DatasetError(path, f"cannot read ({exc})") from exc
    if not lines:
        raise DatasetError(path, "empty pose table (expected a header line)")
    header = [h.strip().lower() for h in lines[0].split(",")]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise DatasetError(
            path, f"header lacks column(s) {', '.join(missing)}; found: {lines[0].strip()}"
        )
    idx = [header.index(c) for c in COLUMNS]
    times: list[int] = []
    values: list[list[float]] = []
    for n, text in enumerate(lines[1:], start=2):
        if not text.strip():
            continue
        cells = text.split(",")
        if len(cells) < len(header):
            raise DatasetError(path, f"line {n}: {len(cells)} values for {len(header)} columns")
        times.append(_stamp(cells[idx[0]].strip(), path, n))
        try:
            row = [float(cells[i]) for i in idx[1:]]
        except ValueError:
            raise DatasetError(path, f"line {n}: non-numeric pose value in {text!r}") from None
        if not np.isfinite(row).all():
            raise DatasetError(path, f"line {n}: non-finite pose value in {text!r}")
        values.append(row)
    if not times:
        raise DatasetError(path, "pose table has no rows")
    t = np.array(times, dtype=np.int64)
    v = np.array(values, dtype=np.float64)
    order = np.argsort(t, kind="stable")
    t, v = t[order], v[order]
    east, north, roll, pitch, heading = v.T
    return PoseTable(t, east, north, planar_yaw(roll, pitch, heading))
