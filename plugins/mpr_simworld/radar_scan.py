"""A rotating scanning radar (Navtech CTS350-X-like): a polar power image.

Fine rays (several per azimuth row and several elevations of the fan beam) collect every
intersection along their path; foliage and fences let part of the power through, solid
surfaces stop it. Returns are accumulated into (azimuth, range bin) cells, spread by the beam
pattern in azimuth and the pulse in range, multiplied by speckle and added to a noise floor,
then log-compressed to 8 bits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter

from . import materials as mat
from .primitives import Prisms
from .raycast import AzimuthGrid, intersect


@dataclass(frozen=True)
class ScanningRadarModel:
    """Image geometry and signal model.

    Row i of the image looks at azimuth ``-2 pi i / azimuths`` (clockwise from the sensor's
    +x, as a Navtech encoder counts); bin j lies at range ``(j + 0.5) * range_resolution``.
    """

    azimuths: int = 400
    range_bins: int = 3360
    range_resolution: float = 0.0595  # metres per bin (MulRan)
    sub_rays: int = 3  # simulated rays per azimuth row
    elevations_deg: tuple[float, ...] = (-1.5, 0.0, 1.5, 4.0)
    elevation_gain: tuple[float, ...] = (0.6, 1.0, 0.8, 0.35)
    beam_width_deg: float = 1.8  # azimuth beam width (full width at half maximum)
    pulse_bins: float = 1.5  # range spread (standard deviation, bins)
    noise_floor_db: float = -9.0  # noise power relative to a 0 dBsm target at 100 m
    db_range: tuple[float, float] = (-4.0, 46.0)  # dB mapped to 0 .. 255
    max_range: float = 160.0  # metres simulated (the image may extend farther)

    @property
    def angles(self) -> np.ndarray:
        """Azimuth of every row, CCW from +x (the ``mpr.frames.PolarScan`` convention)."""
        return np.mod(-2 * math.pi * np.arange(self.azimuths) / self.azimuths, 2 * math.pi)


def simulate_scanning_radar(
    model: ScanningRadarModel,
    scene: Prisms,
    pose: tuple[float, float, float, float],
    rng: np.random.Generator,
    noise_bank_: np.ndarray | None = None,
) -> np.ndarray:
    """A uint8 azimuths x range_bins image from a sensor at ``pose`` = (x, y, z, yaw).

    ``noise_bank_`` (from ``noise_bank``) makes the noise floor cheap: a randomly chosen,
    randomly rolled noise image is used where no return reaches (fresh noise elsewhere).
    """
    x, y, z, yaw = pose
    rays = model.azimuths * model.sub_rays
    step = 2 * math.pi / rays
    # Fine ray k looks at yaw + k * step (CCW); image row = clockwise index.
    grid = AzimuthGrid(yaw, step, rays)
    el = np.deg2rad(np.asarray(model.elevations_deg))
    max_range = min(model.max_range, model.range_bins * model.range_resolution)
    hits = intersect(scene, np.array([x, y, z]), grid, np.tan(el), max_range)
    rng_m = hits.s / np.cos(el)[hits.beam]
    ray = hits.beam * rays + hits.col
    order = np.lexsort((rng_m, ray))
    ray, rng_m = ray[order], rng_m[order]
    m = scene.material[hits.prim[order]]
    normal = hits.normal[order]
    ang = yaw + step * (ray % rays)
    cos_inc = np.abs(normal[:, 0] * np.cos(ang) + normal[:, 1] * np.sin(ang)) + 0.1 * np.abs(
        normal[:, 2]
    )
    # Power left when a ray reaches each hit: product of the transmissions of earlier hits.
    log_t = np.log(np.maximum(mat.RADAR_TRANSMISSION[m], 1e-6))
    cum = np.cumsum(log_t)
    first = np.r_[True, ray[1:] != ray[:-1]]
    group_start = np.maximum.accumulate(np.where(first, np.arange(len(ray)), 0))
    before = cum - log_t - (cum[group_start] - log_t[group_start])
    reach = np.exp(before)
    rcs = 10 ** (mat.RADAR_RCS[m] / 10) * (cos_inc ** mat.RADAR_SPECULARITY[m] + 0.05)
    gain = np.asarray(model.elevation_gain)[ray // rays]
    power = rcs * reach * gain / np.maximum(rng_m / 100.0, 0.05) ** 2
    alive = reach > 1e-3

    # Accumulate only up to the simulated range (plus the blur's reach); beyond it the image
    # is the noise floor alone.
    reach = min(model.range_bins, int(max_range / model.range_resolution) + 8)
    row = (-(ray % rays) / model.sub_rays).round().astype(np.int64) % model.azimuths
    col = (rng_m / model.range_resolution).astype(np.int64)
    ok = alive & (col < reach)
    signal = np.bincount(
        row[ok] * reach + col[ok], weights=power[ok], minlength=model.azimuths * reach
    ).reshape(model.azimuths, reach).astype(np.float32)
    sigma_rows = model.beam_width_deg / 2.355 / (360.0 / model.azimuths)
    signal = gaussian_filter(signal, (sigma_rows, model.pulse_bins), mode=("wrap", "nearest"),
                             truncate=3.0)
    noise = 10 ** (model.noise_floor_db / 10)
    bank = noise_bank(model, rng, 1) if noise_bank_ is None else noise_bank_
    image = _rolled(bank, rng)
    # Where the signal matters, the pixel is speckled signal plus fresh noise.
    rr, cc = np.nonzero(signal > 0.05 * noise)
    value = signal[rr, cc] * rng.exponential(1.0, len(rr)) + noise * rng.exponential(
        1.0, len(rr)
    )
    image[rr, cc] = _quantise(model, value)
    return image


def _quantise(model: ScanningRadarModel, power: np.ndarray) -> np.ndarray:
    lo, hi = model.db_range
    db = 10 * np.log10(np.maximum(power, 1e-12))
    return np.clip((db - lo) * (255.0 / (hi - lo)), 0, 255).astype(np.uint8)


def noise_bank(model: ScanningRadarModel, rng: np.random.Generator, size: int = 3) -> np.ndarray:
    """Quantised noise-floor images (K x azimuths x range_bins uint8), reused rolled."""
    noise = 10 ** (model.noise_floor_db / 10)
    power = noise * rng.exponential(1.0, (size, model.azimuths, model.range_bins))
    return _quantise(model, power)


def _rolled(bank: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    i = int(rng.integers(len(bank)))
    shift = (int(rng.integers(bank.shape[1])), int(rng.integers(bank.shape[2])))
    return np.roll(bank[i], shift, axis=(0, 1))
