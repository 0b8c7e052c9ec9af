"""Spherical projection of a point cloud: rows = elevation bins, columns = azimuth bins."""

from __future__ import annotations

import math

import numpy as np
import torch

from mpr.components import Representation
from mpr.frames import PointCloud, SensorData


class RangeImage(Representation):
    """A range image: each cell holds the nearest range in it, scaled by ``max_range`` to 0..1.

    Column ``u = floor(0.5 * (1 - atan2(y, x) / pi) * cols)``, the same azimuth convention as
    mpr's polar BEV, so a yaw rotation is a circular column shift.
    """

    accepts = (PointCloud,)

    def __init__(
        self,
        rows: int = 32,
        cols: int = 512,
        fov_up: float = 10.67,
        fov_down: float = -30.67,
        max_range: float = 80.0,
    ) -> None:
        if rows <= 0 or cols <= 0:
            raise ValueError(f"rows and cols must be positive, got {rows} x {cols}")
        if fov_up <= fov_down:
            raise ValueError(f"fov_up ({fov_up}) must exceed fov_down ({fov_down})")
        self.rows = rows
        self.cols = cols
        self.fov_up = fov_up
        self.fov_down = fov_down
        self.max_range = max_range

    @property
    def output_shape(self) -> tuple[int, int, int]:
        return (1, self.rows, self.cols)

    @property
    def rotation_step(self) -> float:
        return 2 * math.pi / self.cols

    def render(self, data: SensorData) -> np.ndarray:
        if not isinstance(data, PointCloud):
            raise TypeError(f"range_image renders point clouds, not {type(data).__name__}")
        pts = data.points[:, :3].astype(np.float64)
        pts = pts[np.isfinite(pts).all(axis=1)]
        rng = np.linalg.norm(pts, axis=1)
        keep = (rng > 0) & (rng < self.max_range)
        pts, rng = pts[keep], rng[keep]
        elev = np.degrees(np.arcsin(pts[:, 2] / rng))
        v = np.floor((self.fov_up - elev) / (self.fov_up - self.fov_down) * self.rows)
        u = np.floor(0.5 * (1 - np.arctan2(pts[:, 1], pts[:, 0]) / math.pi) * self.cols)
        ok = (v >= 0) & (v < self.rows)
        v, u, rng = v[ok].astype(np.int64), np.mod(u[ok], self.cols).astype(np.int64), rng[ok]
        flat = np.full(self.rows * self.cols, np.inf)
        np.minimum.at(flat, v * self.cols + u, rng)
        image = np.where(np.isfinite(flat), flat / self.max_range, 0.0)
        return image.reshape(1, self.rows, self.cols).astype(np.float32)

    def rotate_image(self, image: torch.Tensor, angle: float) -> torch.Tensor:
        shift = angle / self.rotation_step
        if abs(shift - round(shift)) > 1e-6:
            raise ValueError(f"angle {angle} is not a multiple of {self.rotation_step} rad")
        return torch.roll(image, shifts=int(round(shift)), dims=-1)
