"""AutoPlace's input: the Cartesian radar BEV of the points that do not move."""

from __future__ import annotations

import numpy as np
from mpr_polar_bev.cartesian import CartesianBEV

from mpr.errors import MprError
from mpr.frames import PointCloud, SensorData

VELOCITY_FIELDS: tuple[str, str] = ("vx_comp", "vy_comp")


def radial_speed(cloud: PointCloud, fields: tuple[str, str] = VELOCITY_FIELDS) -> np.ndarray:
    """|v . p| / |p| of every point: its ego-motion compensated speed along the sensor ray."""
    missing = [f for f in fields if f not in cloud.fields]
    if missing:
        raise MprError(
            f"dynamic point removal needs the point fields {', '.join(fields)}; this cloud has "
            f"{', '.join(cloud.fields)} (missing: {', '.join(missing)})"
        )
    pts = np.asarray(cloud.points, dtype=np.float64)
    vx, vy = (pts[:, cloud.fields.index(f)] for f in fields)
    dist = np.hypot(pts[:, 0], pts[:, 1])
    return np.abs(vx * pts[:, 0] + vy * pts[:, 1]) / np.maximum(dist, 1e-6)


class StaticRadarBEV(CartesianBEV):
    """``cartesian_bev`` of the radar points whose compensated radial speed is at most
    ``max_radial_speed`` (AutoPlace's dynamic point removal); the other settings are
    ``cartesian_bev``'s."""

    accepts: tuple[type, ...] = (PointCloud,)
    registered_name = "static_radar_bev"

    def __init__(
        self,
        rows: int = 200,
        cols: int = 200,
        max_range: float = 80.0,
        max_radial_speed: float = 0.5,
        count_cap: int = 10,
        normalization: str = "cap",
    ) -> None:
        """
        Args:
            rows: cells along x, front at row 0.
            cols: cells along y, left at column 0.
            max_range: half the side of the square (m).
            max_radial_speed: points moving faster than this along their ray (m/s, ego
                motion compensated) are removed; a negative value keeps every point.
            count_cap: per-cell point count cap.
            normalization: ``cap`` (count / cap) or ``reference``.
        """
        super().__init__(
            rows=rows,
            cols=cols,
            max_range=max_range,
            count_cap=count_cap,
            normalization=normalization,
        )
        self.max_radial_speed = float(max_radial_speed)

    def static_points(self, cloud: PointCloud) -> PointCloud:
        """The points of ``cloud`` that pass the radial-speed test."""
        if self.max_radial_speed < 0:
            return cloud
        keep = radial_speed(cloud) <= self.max_radial_speed
        return PointCloud(cloud.points[keep], cloud.fields)

    def render(self, data: SensorData) -> np.ndarray:
        if not isinstance(data, PointCloud):
            raise MprError(f"static_radar_bev renders radar point clouds, not {type(data)}")
        return super().render(self.static_points(data))
