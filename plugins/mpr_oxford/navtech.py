"""Oxford Radar RobotCar Navtech CTS350-X polar images (``radar/<us>.png``).

One row per azimuth. Columns 0-7 hold the row's int64 UNIX timestamp (us), columns 8-9 the
uint16 encoder count (angle = count / 5600 * 2 pi), column 10 a flag (255 = a real reading,
anything else = a row the sensor interpolated from its neighbours) and columns 11+ the uint8
power of each range bin. The 11 metadata columns are NOT range bins: leaving them in shifts
every return outwards by 11 bins (~0.48 m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from mpr.errors import DatasetError

META_COLUMNS = 11
ENCODER_SIZE = 5600
VALID_FLAG = 255


@dataclass
class NavtechScan:
    """A decoded polar image, metadata split from the power bins."""

    timestamps_us: np.ndarray  # int64 (A,)
    encoder_counts: np.ndarray  # float64 (A,), as stored
    encoder_angles: np.ndarray  # float64 (A,), radians as the encoder counts them
    valid: np.ndarray  # bool (A,)
    power: np.ndarray  # uint8 (A, R)


def read_grayscale_png(path: Path) -> np.ndarray:
    """An 8-bit single-channel PNG as a 2-D uint8 array."""
    try:
        with Image.open(path) as img:
            if img.mode != "L":
                raise DatasetError(path, f"expected an 8-bit grayscale PNG, got mode {img.mode}")
            return np.asarray(img, dtype=np.uint8).copy()
    except FileNotFoundError:
        raise DatasetError(path, "file not found") from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        raise DatasetError(path, f"unreadable PNG ({exc})") from exc


def decode_navtech(raw: np.ndarray, path: Path, encoder_size: int = ENCODER_SIZE) -> NavtechScan:
    """Split a raw Navtech polar image into row timestamps, encoder angles, flags and power."""
    if raw.ndim != 2 or raw.shape[1] <= META_COLUMNS or raw.shape[0] == 0:
        raise DatasetError(
            path,
            f"polar image of shape {raw.shape} has no range bins: expected rows = azimuths and "
            f"{META_COLUMNS} metadata columns followed by the power bins",
        )
    meta = np.ascontiguousarray(raw[:, :META_COLUMNS])
    timestamps = meta[:, 0:8].copy().view("<i8").reshape(-1)
    encoder = meta[:, 8:10].copy().view("<u2").reshape(-1).astype(np.float64)
    angles = encoder / float(encoder_size) * (2.0 * math.pi)
    valid = meta[:, 10] == VALID_FLAG
    power = np.ascontiguousarray(raw[:, META_COLUMNS:])
    return NavtechScan(timestamps, encoder, angles, valid, power)


def to_ccw_azimuths(encoder_angles: np.ndarray, clockwise: bool, offset: float) -> np.ndarray:
    """Encoder angles -> radians counter-clockwise from +x in the x-forward, y-left frame.

    The SDK's polar-to-Cartesian conversion samples angle ``atan2(y, x)`` with x forward and
    y to the RIGHT (its image columns), i.e. the encoder angle grows clockwise seen from above
    (a right turn of the z-down sensor frame). In our y-left frame that angle is negated.
    """
    az = -encoder_angles if clockwise else encoder_angles
    return np.mod(az + offset, 2.0 * math.pi)


def png_header_problem(path: Path, min_width: int = 0, height: int | None = None) -> str | None:
    """Why ``path`` is not a usable 8-bit grayscale PNG, judged from its header alone."""
    try:
        with Image.open(path) as img:
            mode, (width, rows) = img.mode, img.size
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        return f"unreadable PNG ({exc})"
    if mode != "L":
        return f"expected an 8-bit grayscale PNG, got mode {mode}"
    if width < min_width:
        return f"PNG is {width} columns wide: expected at least {min_width}"
    if height is not None and rows != height:
        return f"PNG has {rows} rows: expected {height}"
    return None
