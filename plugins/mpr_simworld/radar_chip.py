"""Single-chip automotive radars (Continental ARS 408-like, five units as on nuScenes).

A sweep returns a few tens of detections: the strongest reflector patch of each primitive
per azimuth cell, detected with a probability that grows with RCS and falls with range and
off-boresight angle; plus clutter and multipath ghosts. Every detection carries the 18
nuScenes radar fields, radial velocities consistent with the ego motion included.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import materials as mat
from .primitives import Prisms
from .raycast import AzimuthGrid, first_hits, intersect

#: The packed 43-byte record of a nuScenes radar ``.pcd`` file.
RADAR_DTYPE = np.dtype(
    [
        ("x", "<f4"),
        ("y", "<f4"),
        ("z", "<f4"),
        ("dyn_prop", "i1"),
        ("id", "<i2"),
        ("rcs", "<f4"),
        ("vx", "<f4"),
        ("vy", "<f4"),
        ("vx_comp", "<f4"),
        ("vy_comp", "<f4"),
        ("is_quality_valid", "i1"),
        ("ambig_state", "i1"),
        ("x_rms", "i1"),
        ("y_rms", "i1"),
        ("invalid_state", "i1"),
        ("pdh0", "i1"),
        ("vx_rms", "i1"),
        ("vy_rms", "i1"),
    ]
)


@dataclass(frozen=True)
class RadarUnit:
    """One radar's channel name and mounting on the ego vehicle (x, y, z m, yaw rad)."""

    channel: str
    x: float
    y: float
    z: float
    yaw: float


#: Mountings close to the nuScenes calibration (x forward, y left).
NUSCENES_RADARS: tuple[RadarUnit, ...] = (
    RadarUnit("RADAR_FRONT", 3.41, 0.0, 0.50, 0.0),
    RadarUnit("RADAR_FRONT_LEFT", 2.42, 0.80, 0.78, math.radians(89.0)),
    RadarUnit("RADAR_FRONT_RIGHT", 2.42, -0.80, 0.78, math.radians(-89.5)),
    RadarUnit("RADAR_BACK_LEFT", -0.56, 0.63, 0.53, math.radians(175.0)),
    RadarUnit("RADAR_BACK_RIGHT", -0.56, -0.62, 0.53, math.radians(-178.5)),
)


@dataclass(frozen=True)
class ChipRadarModel:
    """Field of view, resolution and noise of a single-chip radar."""

    fov_deg: float = 120.0  # total horizontal field of view
    azimuth_step_deg: float = 0.5  # ray spacing of the simulation
    cell_deg: float = 3.0  # one detection per primitive per azimuth cell at most
    elevations_deg: tuple[float, ...] = (0.0, 3.0)
    max_range: float = 100.0  # metres
    range_noise: float = 0.15  # metres (standard deviation)
    azimuth_noise_deg: float = 0.4
    velocity_noise: float = 0.05  # m/s
    sensitivity_dbsm: float = -4.0  # RCS detected with probability 1/2 at 10 m
    clutter: float = 3.0  # mean number of clutter detections per sweep
    ghosts: float = 0.1  # multipath ghosts per real detection


def sensor_pose(
    unit: RadarUnit, ego_xy: np.ndarray, ego_yaw: float
) -> tuple[np.ndarray, float, np.ndarray]:
    """World position, world yaw and world mounting offset of ``unit``."""
    c, s = math.cos(ego_yaw), math.sin(ego_yaw)
    offset = np.array([c * unit.x - s * unit.y, s * unit.x + c * unit.y])
    return np.asarray(ego_xy, np.float64) + offset, ego_yaw + unit.yaw, offset


def simulate_chip_radar(
    model: ChipRadarModel,
    unit: RadarUnit,
    scene: Prisms,
    ego_xy: np.ndarray,
    ego_yaw: float,
    ego_speed: float,
    ego_yaw_rate: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """One sweep of ``unit``: a ``RADAR_DTYPE`` array in the radar's frame."""
    pos, yaw_s, offset = sensor_pose(unit, ego_xy, ego_yaw)
    step = math.radians(model.azimuth_step_deg)
    count = int(round(model.fov_deg / model.azimuth_step_deg)) + 1
    grid = AzimuthGrid(yaw_s - math.radians(model.fov_deg) / 2, step, count)
    el = np.deg2rad(np.asarray(model.elevations_deg))
    origin = np.array([pos[0], pos[1], unit.z])
    hits = intersect(scene, origin, grid, np.tan(el), model.max_range)
    opacity = 1.0 - mat.RADAR_TRANSMISSION[scene.material[hits.prim]]
    s, prim, normal = first_hits(hits, (len(el), count), opacity, rng)
    b, k = np.nonzero(prim >= 0)
    s, prim, normal = s[b, k], prim[b, k], normal[b, k]
    ang = grid.start + step * k
    u = np.stack([np.cos(ang), np.sin(ang)], 1)
    cos_inc = np.abs((normal[:, :2] * u).sum(1)) + np.abs(normal[:, 2]) * 0.2
    m = scene.material[prim]
    rcs = mat.RADAR_RCS[m] + 10 * np.log10(cos_inc ** mat.RADAR_SPECULARITY[m] + 0.05)
    # The strongest ray per (primitive, azimuth cell) becomes a candidate detection.
    cell = (k * model.azimuth_step_deg // model.cell_deg).astype(np.int64)
    key = prim * 4096 + cell
    order = np.lexsort((-rcs, key))
    first = order[np.r_[True, key[order][1:] != key[order][:-1]]] if len(order) else order
    s, prim, ang, rcs, u = s[first], prim[first], ang[first], rcs[first], u[first]
    rcs = rcs + rng.normal(0.0, 2.0, len(rcs))
    off_axis = np.abs((ang - yaw_s + np.pi) % (2 * np.pi) - np.pi)
    threshold = model.sensitivity_dbsm + 20 * np.log10(np.maximum(s, 1.0) / 10.0)
    threshold = threshold + 6.0 * (off_axis / math.radians(model.fov_deg / 2)) ** 2
    detected = rng.random(len(s)) < 1 / (1 + np.exp(-(rcs - threshold) / 2.0))
    s, prim, ang, rcs, u = s[detected], prim[detected], ang[detected], rcs[detected], u[detected]

    # Radial velocities: object velocity minus the sensor's (ego motion + yaw rate lever arm).
    v_sensor = ego_speed * np.array([math.cos(ego_yaw), math.sin(ego_yaw)])
    v_sensor = v_sensor + ego_yaw_rate * np.array([-offset[1], offset[0]])
    v_obj = scene.velocity[prim]
    v_radial = ((v_obj - v_sensor[None]) * u).sum(1)
    v_radial_comp = (v_obj * u).sum(1)
    moving = np.abs(v_radial_comp) > 0.5

    r = s + rng.normal(0.0, model.range_noise, len(s))
    a_local = ang - yaw_s + rng.normal(0.0, math.radians(model.azimuth_noise_deg), len(s))
    real = _records(r, a_local, rcs, v_radial, v_radial_comp, model, rng)
    real["dyn_prop"] = np.where(
        moving,
        np.where(v_radial_comp < 0, 2, 0),
        rng.choice([1, 1, 1, 1, 1, 1, 3, 5, 7], len(s)),
    )
    real["ambig_state"] = np.where(rng.random(len(s)) < 0.93, 3, 4)
    real["invalid_state"] = rng.choice([0] * 14 + [4, 8, 11, 16], len(s))

    # Multipath ghosts: a real detection seen again farther out, weaker.
    g = np.flatnonzero(rng.random(len(r)) < model.ghosts)
    ghost = _records(
        r[g] + rng.uniform(3.0, 20.0, len(g)),
        a_local[g] + rng.normal(0.0, 0.05, len(g)),
        rcs[g] - rng.uniform(6.0, 12.0, len(g)),
        v_radial[g] * rng.uniform(1.0, 2.0, len(g)),
        v_radial_comp[g] + rng.normal(0.0, 1.0, len(g)),
        model,
        rng,
    )
    ghost["dyn_prop"] = rng.choice([0, 1, 4, 7], len(g))
    ghost["ambig_state"] = rng.choice([1, 2, 3, 3], len(g))
    ghost["invalid_state"] = rng.choice([0, 6, 6, 12], len(g))
    ghost["pdh0"] = rng.integers(2, 6, len(g))

    # Clutter: weak detections anywhere in the field of view.
    n = int(rng.poisson(model.clutter))
    half = math.radians(model.fov_deg / 2)
    clutter = _records(
        rng.uniform(1.0, 0.7 * model.max_range, n),
        rng.uniform(-half, half, n),
        rng.uniform(-15.0, -3.0, n),
        rng.normal(0.0, 2.0, n),
        rng.normal(0.0, 2.0, n),
        model,
        rng,
    )
    clutter["dyn_prop"] = rng.choice([1, 4, 7], n)
    clutter["ambig_state"] = rng.choice([0, 1, 2, 3], n)
    clutter["invalid_state"] = rng.choice([0, 1, 2, 14], n)
    clutter["pdh0"] = rng.integers(3, 8, n)
    out = np.concatenate([real, ghost, clutter])
    out = out[rng.permutation(len(out))]
    out["id"] = np.arange(len(out))
    return out


def _records(
    r: np.ndarray,
    a_local: np.ndarray,
    rcs: np.ndarray,
    v_radial: np.ndarray,
    v_radial_comp: np.ndarray,
    model: ChipRadarModel,
    rng: np.random.Generator,
) -> np.ndarray:
    """Detections at range ``r``, azimuth ``a_local`` (radar frame) with default states."""
    n = len(r)
    out = np.zeros(n, RADAR_DTYPE)
    ca, sa = np.cos(a_local), np.sin(a_local)
    out["x"], out["y"] = r * ca, r * sa
    out["rcs"] = np.round(rcs * 2) / 2  # the sensor reports RCS in 0.5 dBsm steps
    noise = rng.normal(0.0, model.velocity_noise, (2, n))
    out["vx"], out["vy"] = v_radial * ca + noise[0], v_radial * sa + noise[1]
    out["vx_comp"], out["vy_comp"] = v_radial_comp * ca + noise[0], v_radial_comp * sa + noise[1]
    out["is_quality_valid"] = 1
    rms = np.clip(3 + r / 15.0 + rng.integers(0, 3, n), 0, 31).astype(np.int8)
    out["x_rms"] = rms
    out["y_rms"] = np.clip(rms + rng.integers(0, 4, n), 0, 31)
    out["vx_rms"] = rng.integers(0, 3, n)
    out["vy_rms"] = rng.integers(0, 3, n)
    out["pdh0"] = 1
    return out
