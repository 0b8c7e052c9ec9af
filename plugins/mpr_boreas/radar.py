"""Boreas Navtech polar images (``radar/<t>.png``), Oxford's layout.

Rows = azimuths (400). Columns 0-7: int64 UNIX timestamp of the row, 8-9: uint16 encoder count
(azimuth = count * pi / 2800), 10: unused, 11+: uint8 power bins. Range of bin j is
``j * resolution - 0.31 m``; the resolution changed with a sensor upgrade on 2021-09-21.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from mpr.errors import DatasetError

META_COLUMNS = 11
#: 2021-09-21 00:00 UTC: scans after it use the upgraded sensor's resolution.
UPGRADE_TIME_S = 1_632_182_400
RESOLUTION_BEFORE = 0.0596
RESOLUTION_AFTER = 0.04381


@dataclass
class RadarImage:
    """A decoded polar image, metadata split from the power bins."""

    timestamps: np.ndarray  # int64 (A,), as stored (us or ns)
    encoder_angles: np.ndarray  # float64 (A,) radians as the encoder counts them
    power: np.ndarray  # uint8 (A, R)


def resolution_at(t_ns: int) -> float:
    """Metres per range bin of a scan taken at ``t_ns``."""
    return RESOLUTION_AFTER if t_ns / 1e9 > UPGRADE_TIME_S else RESOLUTION_BEFORE


def read_radar_png(path: Path) -> RadarImage:
    """Decode one polar PNG."""
    try:
        with Image.open(path) as img:
            if img.mode != "L":
                raise DatasetError(path, f"expected an 8-bit grayscale PNG, got mode {img.mode}")
            raw = np.asarray(img, dtype=np.uint8)
    except FileNotFoundError:
        raise DatasetError(path, "file not found") from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        raise DatasetError(path, f"unreadable PNG ({exc})") from exc
    if raw.ndim != 2 or raw.shape[1] <= META_COLUMNS or raw.shape[0] == 0:
        raise DatasetError(
            path,
            f"polar image of shape {raw.shape} has no range bins: expected rows = azimuths and "
            f"{META_COLUMNS} metadata columns followed by the power bins",
        )
    meta = np.ascontiguousarray(raw[:, :META_COLUMNS])
    stamps = meta[:, 0:8].copy().view("<i8").reshape(-1)
    encoder = meta[:, 8:10].copy().view("<u2").reshape(-1).astype(np.float64)
    angles = encoder * (math.pi / 2800.0)
    return RadarImage(stamps, angles, np.ascontiguousarray(raw[:, META_COLUMNS:]))


def to_ccw_azimuths(encoder_angles: np.ndarray, clockwise: bool, offset: float) -> np.ndarray:
    """Encoder angles -> radians counter-clockwise from +x in the x-forward, y-left frame.

    pyboreas converts polar to Cartesian by sampling ``atan2(y, x)`` with x forward and y to
    the right (its image columns) in the z-down radar frame, so the encoder angle grows
    clockwise seen from above; in our y-left frame it is negated.
    """
    az = -encoder_angles if clockwise else encoder_angles
    return np.mod(az + offset, 2.0 * math.pi)


def png_header_problem(path: Path) -> str | None:
    """Why ``path`` is not a usable polar PNG, judged from its header alone."""
    try:
        with Image.open(path) as img:
            mode, width = img.mode, img.size[0]
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        return f"unreadable PNG ({exc})"
    if mode != "L":
        return f"expected an 8-bit grayscale PNG, got mode {mode}"
    if width <= META_COLUMNS:
        return f"PNG is {width} columns wide: no range bins after the {META_COLUMNS} metadata"
    return None
