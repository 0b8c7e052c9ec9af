"""Rotation and translation of raw sensor data."""

from __future__ import annotations

import math

import numpy as np

from mpr.frames import PointCloud, PolarScan, rotate_sensor_data, translate_sensor_data


def test_point_rotation_is_sensor_turning() -> None:
    cloud = PointCloud(np.array([[10.0, 0.0, 1.0]], dtype=np.float32))
    turned = rotate_sensor_data(cloud, math.pi / 2)  # sensor turns left: the point is now right
    np.testing.assert_allclose(turned.points[0], [0.0, -10.0, 1.0], atol=1e-5)


def test_point_translation_moves_the_sensor() -> None:
    cloud = PointCloud(np.array([[10.0, 5.0, 1.0]], dtype=np.float32))
    moved = translate_sensor_data(cloud, 2.0, -1.0)
    np.testing.assert_allclose(moved.points[0], [8.0, 6.0, 1.0])


def _scan_with_target(x: float, y: float, n_az: int = 400, n_bins: int = 800,
                      res: float = 0.1) -> PolarScan:
    az = np.arange(n_az) * 2 * math.pi / n_az
    ranges = np.arange(n_bins) * res
    cx, cy = np.cos(az)[:, None] * ranges, np.sin(az)[:, None] * ranges
    power = np.where(np.hypot(cx - x, cy - y) < 1.0, 200, 10).astype(np.uint8)
    return PolarScan(power, res, az)


def _target_position(scan: PolarScan) -> np.ndarray:
    rows, bins = np.nonzero(scan.power > 100)
    r = bins * scan.range_resolution + scan.range_offset
    a = scan.azimuths[rows]
    return np.array([np.mean(r * np.cos(a)), np.mean(r * np.sin(a))])


def test_polar_scan_translation_moves_a_target() -> None:
    scan = _scan_with_target(30.0, 10.0)
    np.testing.assert_allclose(_target_position(scan), [30.0, 10.0], atol=0.3)
    moved = translate_sensor_data(scan, 4.0, -3.0)
    assert moved.power.shape == scan.power.shape and moved.power.dtype == np.uint8
    np.testing.assert_allclose(_target_position(moved), [26.0, 13.0], atol=0.3)
    still = translate_sensor_data(scan, 0.0, 0.0)
    assert np.abs(still.power.astype(int) - scan.power.astype(int)).max() <= 1
