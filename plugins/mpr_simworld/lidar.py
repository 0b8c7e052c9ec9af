"""A spinning LiDAR: beams x azimuth steps, first hit, range noise, dropout, intensity."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import materials as mat
from .primitives import Prisms
from .raycast import AzimuthGrid, first_hits, intersect

#: LiDAR reflectivity of the road surface.
GROUND_REFLECTIVITY = 0.12


@dataclass(frozen=True)
class LidarModel:
    """Beam layout and noise of a spinning LiDAR.

    Column k of a scan looks at azimuth ``2 pi k / azimuth_steps`` (CCW from the sensor's +x).
    """

    elevations_deg: tuple[float, ...]  # one elevation per beam, bottom to top
    azimuth_steps: int = 1024
    max_range: float = 100.0  # metres
    min_range: float = 0.8  # metres
    range_noise: float = 0.02  # standard deviation, metres
    dropout: float = 0.03  # probability that a return is lost
    intensity_scale: float = 255.0  # intensity of a perfect reflector at normal incidence

    @property
    def beams(self) -> int:
        return len(self.elevations_deg)


def nuscenes_lidar(azimuth_steps: int = 1084, **kw: float) -> LidarModel:
    """A 32-beam Velodyne HDL-32E-like layout (-30.67 .. +10.67 deg)."""
    return LidarModel(tuple(np.linspace(-30.67, 10.67, 32).tolist()), azimuth_steps, **kw)


def ouster_lidar(azimuth_steps: int = 1024, **kw: float) -> LidarModel:
    """A 64-beam Ouster OS1-64-like layout (+-16.6 deg)."""
    kw.setdefault("max_range", 120.0)
    kw.setdefault("intensity_scale", 1000.0)
    return LidarModel(tuple(np.linspace(-16.6, 16.6, 64).tolist()), azimuth_steps, **kw)


@dataclass
class LidarScan:
    """A scan organised as beams x columns, in the sensor frame.

    ``valid`` is False where the beam returned nothing (points and intensity are 0 there).
    """

    points: np.ndarray  # B x A x 3 float32
    intensity: np.ndarray  # B x A float32
    valid: np.ndarray  # B x A bool
    prim: np.ndarray  # B x A primitive index hit (-1 ground, -2 nothing)

    def packed(self) -> np.ndarray:
        """N x 5 float32 of the valid returns: x, y, z, intensity, ring (nuScenes order)."""
        b, _ = np.nonzero(self.valid)
        return np.column_stack(
            [self.points[self.valid], self.intensity[self.valid], b.astype(np.float32)]
        ).astype(np.float32)

    def column_major(self) -> np.ndarray:
        """(A * B) x 4 float32 x, y, z, intensity, column by column; no return = zeros."""
        cols = np.concatenate([self.points, self.intensity[..., None]], -1)
        cols = np.where(self.valid[..., None], cols, 0.0)
        return np.ascontiguousarray(cols.transpose(1, 0, 2).reshape(-1, 4), dtype=np.float32)


def simulate_lidar(
    model: LidarModel,
    scene: Prisms,
    pose: tuple[float, float, float, float],
    rng: np.random.Generator,
) -> LidarScan:
    """One scan from a sensor at ``pose`` = (x, y, z, yaw) in the world frame."""
    x, y, z, yaw = pose
    origin = np.array([x, y, z])
    el = np.deg2rad(np.asarray(model.elevations_deg))
    tan_e = np.tan(el)
    shape = (model.beams, model.azimuth_steps)
    grid = AzimuthGrid(yaw, 2 * math.pi / model.azimuth_steps, model.azimuth_steps)
    hits = intersect(scene, origin, grid, tan_e, model.max_range)
    opacity = mat.LIDAR_OPACITY[scene.material[hits.prim]]
    s, prim, normal = first_hits(hits, shape, opacity, rng)
    # The ground plane z = 0.
    s_ground = np.where(tan_e < 0, -z / tan_e, np.inf)[:, None]
    ground = s_ground < s
    s = np.where(ground, s_ground, s)
    prim = np.where(ground, -1, np.where(np.isfinite(s), prim, -2))
    normal = np.where(ground[..., None], np.array([0.0, 0.0, 1.0]), normal)

    cos_e = np.cos(el)[:, None]
    rng_m = s / cos_e
    rng_m = rng_m + rng.normal(0.0, model.range_noise, shape) if model.range_noise else rng_m
    valid = (
        np.isfinite(rng_m)
        & (rng_m <= model.max_range)
        & (rng_m >= model.min_range)
        & (rng.random(shape) >= model.dropout)
    )
    rng_m = np.where(valid, rng_m, 0.0)
    az = 2 * math.pi * np.arange(model.azimuth_steps) / model.azimuth_steps
    pts = np.stack(
        [
            rng_m * cos_e * np.cos(az)[None],
            rng_m * cos_e * np.sin(az)[None],
            rng_m * np.sin(el)[:, None],
        ],
        -1,
    )
    # Intensity: reflectivity x incidence cosine, with a little noise.
    dirs = np.stack(
        [
            cos_e * np.cos(az + yaw)[None],
            cos_e * np.sin(az + yaw)[None],
            np.broadcast_to(np.sin(el)[:, None], shape),
        ],
        -1,
    )
    cos_inc = np.abs((dirs * normal).sum(-1))
    refl = np.full(shape, GROUND_REFLECTIVITY)
    hit = prim >= 0
    refl[hit] = mat.LIDAR_REFLECTIVITY[scene.material[prim[hit]]]
    inten = model.intensity_scale * refl * (0.25 + 0.75 * cos_inc)
    inten = inten * rng.uniform(0.9, 1.1, shape)
    inten = np.where(valid, np.clip(inten, 0.0, model.intensity_scale), 0.0)
    return LidarScan(
        points=pts.astype(np.float32),
        intensity=inten.astype(np.float32),
        valid=valid,
        prim=np.where(valid, prim, -2),
    )
