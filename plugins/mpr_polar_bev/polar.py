"""The polar BEV of LRFusionPR: range rows x azimuth columns, one density channel."""

from __future__ import annotations

import math
from typing import Annotated, Any

import numpy as np

from mpr import Range
from mpr.components import roll_columns
from mpr.frames import PointCloud, PolarScan, SensorData

from .density import CELLS, METRES, DensityBEV
from .polar_scan import resample_polar_scan


def polar_cells(xyz: np.ndarray, rows: int, cols: int, max_range: float) -> np.ndarray:
    """Flat cell index ``row * cols + col`` of each point (all inside ``[0, max_range)``).

    ``col = floor(0.5 (1 - atan2(y, x) / pi) cols)`` (column ``cols / 2`` is the +x axis,
    columns grow clockwise seen from above) and ``row = floor(hypot(x, y) / max_range rows)``.
    """
    x, y = xyz[:, 0], xyz[:, 1]
    half = np.float32(0.5 * cols)
    col = (half - np.arctan2(y, x) * np.float32(0.5 * cols / math.pi)).astype(np.intp)
    # atan2 = -pi only for y = -0.0; float32 rounding just below -pi: both give col == cols.
    np.minimum(col, cols - 1, out=col)
    row = (np.sqrt(x * x + y * y) * np.float32(rows / max_range)).astype(np.intp)
    np.minimum(row, rows - 1, out=row)
    row *= cols
    row += col
    return row


class PolarBEV(DensityBEV):
    """Polar orthogonal BEV (range rows x azimuth columns) of a point cloud or a polar scan.

    Point clouds give point density (see ``normalization``); scanning-radar polar scans are
    resampled by area averaging to power in [0, 1]. A yaw turn of the sensor by a whole number
    of columns is a circular column shift of the image (``rotate_image``).
    """

    accepts: tuple[type, ...] = (PointCloud, PolarScan)
    registered_name = "polar_bev"

    def __init__(
        self,
        rows: Annotated[int, CELLS] = 200,
        cols: Annotated[int, CELLS] = 900,
        max_range: Annotated[float, METRES] = 80.0,
        z_min: float | None = None,
        z_max: float | None = None,
        voxel_size: Annotated[float, Range(0)] = 0.0,
        count_cap: Annotated[int, Range(1)] = 10,
        normalization: str = "reference",
        crop_3d: bool = False,
        reference_radar_crop: bool = False,
    ) -> None:
        """
        Args:
            rows: range rows (each ``max_range / rows`` metres).
            cols: azimuth columns (each ``2 pi / cols`` radians); column ``cols / 2`` is +x.
            max_range: metres covered by the rows; points at or beyond it are dropped.
            z_min: keep points with ``z > z_min`` (ground filter); None = unbounded.
            z_max: keep points with ``z < z_max``; None = unbounded.
            voxel_size: voxel edge (m) of the centroid downsampling done before counting
                (reference LiDAR: 0.4); 0 = off.
            count_cap: per-cell point count cap (reference: 10).
            normalization: ``reference`` (capped count scaled by the image's own maximum,
                quantised to uint8 and read back / 256) or ``cap`` (capped count / cap).
            crop_3d: also drop points whose 3-D range reaches ``max_range`` before voxel
                downsampling, as the reference's LiDAR preprocessing does.
            reference_radar_crop: the reference's nuScenes radar quirk: project over twice
                the range with twice the rows, normalise, then keep the first ``rows`` rows.
        """
        super().__init__(
            rows, cols, max_range, z_min, z_max, voxel_size, count_cap, normalization, crop_3d
        )
        self.reference_radar_crop = bool(reference_radar_crop)

    @property
    def rotation_step(self) -> float:
        return 2.0 * math.pi / self.cols

    def render(self, data: SensorData) -> np.ndarray:
        self._check_type(data)
        if isinstance(data, PolarScan):
            image = resample_polar_scan(data, self.rows, self.cols, self.max_range)
            return image[None]
        rows, extent = self.rows, self.max_range
        if self.reference_radar_crop:
            rows, extent = 2 * rows, 2.0 * extent
        xyz = self._prepared_points(data, extent, square=False)
        image = self._density(polar_cells(xyz, rows, self.cols, extent), rows)
        return image[None, : self.rows]

    def rotate_image(self, image: Any, angle: float) -> Any:
        """The image seen by the sensor turned by ``angle`` (CCW): columns roll right by
        ``angle / rotation_step``. Accepts a torch tensor or a numpy array (..., C, H, W)."""
        return roll_columns(image, angle, self.cols, "polar_bev")
