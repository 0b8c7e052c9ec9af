"""MulRan extrinsics (sensor -> base_link, R = Rz(yaw) Ry(pitch) Rx(roll), degrees)."""

from __future__ import annotations

import math

import numpy as np

BASE_OUSTER = ((1.7042, -0.021, 1.8047), (0.0001, 0.0003, 179.6654))
BASE_RADAR = ((1.50, -0.04, 1.97), (0.0, 0.0, 0.9))


def rpy_matrix(roll_deg: float, pitch_deg: float, yaw_deg: float) -> np.ndarray:
    """Rz(yaw) @ Ry(pitch) @ Rx(roll)."""
    r, p, y = (math.radians(v) for v in (roll_deg, pitch_deg, yaw_deg))
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def sensor_to_base(extrinsic: tuple[tuple[float, ...], tuple[float, ...]]) -> np.ndarray:
    """4 x 4 sensor -> base_link."""
    (tx, ty, tz), (roll, pitch, yaw) = extrinsic
    out = np.eye(4)
    out[:3, :3] = rpy_matrix(roll, pitch, yaw)
    out[:3, 3] = (tx, ty, tz)
    return out


def ouster_to_radar() -> np.ndarray:
    """4 x 4 transform of Ouster points into the radar frame."""
    return np.linalg.inv(sensor_to_base(BASE_RADAR)) @ sensor_to_base(BASE_OUSTER)
