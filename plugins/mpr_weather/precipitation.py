"""LiDAR rain and snow: range-dependent dropout from extinction, and near-range particle echoes.

Both models treat each point as one beam that reached its target at 3-D range d:

1. Particle echo (clutter). Falling particles are scattered along the beam as a Poisson
   process of rate ``lam`` hits per metre: the number density of particles at least
   ``min_particle_mm`` across (an exponential size distribution, ``N(D) = N0 exp(-L D)``)
   times the cross-section ``pi (D / 2 + beam_radius)^2`` in which a particle blocks the beam,
   integrated in closed form over D. A beam whose first hit lies between ``min_range`` and
   ``min(d, clutter_range)`` reports the particle instead of its target: the point moves along
   its ray to the hit range (inverse-CDF sample of the truncated exponential) with a weak
   intensity ``U(0, 0.1) * intensity_scale``.
2. Dropout. Other beams keep their target with probability equal to the two-way
   transmittance ``exp(-2 alpha d)``, and their intensity is scaled by it.

Rain: Marshall-Palmer drop sizes (1948), ``N0 = 8000 m^-3 mm^-1``, ``L = 4.1 R^-0.21 mm^-1``
(R in mm/h); extinction from the empirical near-infrared rain relation
``1.076 R^0.67 dB/km`` (Carbonneau, 1998, as used in free-space-optics channel models).
Snow: Gunn-Marshall sizes (1958), ``N0 = 3800 S^-0.87``, ``L = 2.55 S^-0.48`` (S = melted
snowfall rate, mm/h; D = melted diameter, flakes taken as 3x larger across); extinction from
the empirical snow relation ``a S^b dB/km`` with ``a = 5.42e-5 lambda + 5.4958776, b = 1.38``
(dry) or ``a = 1.023e-4 lambda + 3.7855466, b = 0.72`` (wet), lambda in nm (Sheikh Muhammad
et al., 2005). A rate of 0 leaves frames unchanged.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass

import numpy as np

from mpr.components import Augmentation
from mpr.errors import RecipeError
from mpr.frames import Frame, PointCloud

from .sensors import check_positive, check_rate, db_per_km_to_per_m, lidar_sensors, ranges

#: Upper bound of a particle echo's intensity, as a fraction of ``intensity_scale``.
CLUTTER_INTENSITY = 0.1


@dataclass(frozen=True)
class ParticleField:
    """Precipitation seen by a LiDAR: extinction (1/m) and particle hit rate (1/m)."""

    extinction: float
    hit_rate: float


def hit_rate(n0: float, slope: float, size_factor: float, min_mm: float, beam_mm: float) -> float:
    """Hits per metre of beam: integral of ``n0 exp(-slope D) pi (size_factor D/2 + beam)^2``
    over particles whose size ``size_factor * D`` is at least ``min_mm`` (D, sizes in mm,
    ``n0`` in m^-3 mm^-1)."""
    d_min = min_mm / size_factor
    c = 0.5 * size_factor
    a0 = c * d_min + beam_mm
    moments = a0 * a0 / slope + 2 * a0 * c / slope**2 + 2 * c * c / slope**3  # mm^3
    return math.pi * n0 * math.exp(-slope * d_min) * moments * 1e-6


def precipitate(
    points: np.ndarray,
    field: ParticleField,
    intensity_col: int | None,
    intensity_scale: float,
    min_range: float,
    clutter_range: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """The rained / snowed copy of an N x C float32 point array (see the module docstring)."""
    d = ranges(points)
    valid = np.isfinite(d) & (d > 0)
    span = np.clip(np.minimum(np.where(valid, d, 0.0), clutter_range) - min_range, 0.0, None)
    p_hit = -np.expm1(-field.hit_rate * span)
    u = rng.random(len(points))
    hit = u < p_hit
    out = points.copy()
    # First-hit range given a hit in the span: inverse CDF of the truncated exponential.
    hits = np.flatnonzero(hit)
    if len(hits):
        frac = rng.random(len(hits)) * p_hit[hits]
        hit_range = min_range - np.log1p(-frac) / field.hit_rate
        out[hits, :3] *= (hit_range / d[hits]).astype(np.float32)[:, None]
        if intensity_col is not None:
            out[hits, intensity_col] = rng.uniform(0.0, CLUTTER_INTENSITY, len(hits)) * (
                intensity_scale
            )
    transmittance = np.exp(-2.0 * field.extinction * np.where(valid, d, 0.0))
    survive = hit | (rng.random(len(points)) < transmittance)
    if intensity_col is not None:
        target = ~hit
        out[target, intensity_col] *= transmittance[target].astype(np.float32)
    return out.take(np.flatnonzero(survive), axis=0)


class _LidarPrecipitation(Augmentation):
    """Shared settings handling of ``rain`` and ``snow``."""

    component = "precipitation"

    def _init_common(
        self,
        beam_radius_mm: float,
        min_particle_mm: float,
        min_range: float,
        clutter_range: float,
        intensity_field: str | None,
        intensity_scale: float,
        sensors: list[str] | None,
    ) -> None:
        name = self.component
        self.beam_radius_mm = check_rate(beam_radius_mm, "beam_radius_mm", name)
        self.min_particle_mm = check_positive(min_particle_mm, "min_particle_mm", name)
        self.min_range = check_rate(min_range, "min_range", name)
        self.clutter_range = check_rate(clutter_range, "clutter_range", name)
        self.intensity_field = intensity_field
        self.intensity_scale = check_positive(intensity_scale, "intensity_scale", name)
        self.sensors = None if sensors is None else list(sensors)

    @abc.abstractmethod
    def particle_field(self) -> ParticleField | None:
        """Extinction and hit rate of the configured precipitation; None when clear."""

    def __call__(self, frame: Frame, rng: np.random.Generator) -> Frame:
        names = lidar_sensors(frame, self.sensors, self.component)
        field = self.particle_field()
        if field is None:
            return frame.with_sensors()
        changed = {}
        for name in names:
            cloud = frame.sensors[name]
            assert isinstance(cloud, PointCloud)
            col = None
            if self.intensity_field is not None and self.intensity_field in cloud.fields:
                col = cloud.fields.index(self.intensity_field)
            pts = precipitate(cloud.points, field, col, self.intensity_scale, self.min_range,
                              self.clutter_range, rng)
            changed[name] = PointCloud(pts, cloud.fields)
        return frame.with_sensors(**changed)


class Rain(_LidarPrecipitation):
    """LiDAR rain: Marshall-Palmer drop echoes near the sensor and extinction dropout."""

    component = "rain"

    def __init__(
        self,
        rate: float = 0.0,
        beam_radius_mm: float = 2.0,
        min_particle_mm: float = 1.0,
        min_range: float = 1.0,
        clutter_range: float = 10.0,
        intensity_field: str | None = "intensity",
        intensity_scale: float = 255.0,
        sensors: list[str] | None = None,
    ) -> None:
        """
        Args:
            rate: rain rate in mm/h (0 = clear; 2.5 moderate, 10 heavy, 50 violent).
            beam_radius_mm: beam radius near the sensor; a drop whose edge enters it echoes.
            min_particle_mm: smallest drop diameter that gives a detectable echo.
            min_range: the sensor's minimum range (m); echoes nearer are not reported.
            clutter_range: drop echoes happen within this range (m); farther drops are too
                small a fraction of the widened beam to trigger a return.
            intensity_field: the intensity field (None or absent: intensity left alone).
            intensity_scale: full-scale intensity (nuScenes 255), for the echo intensity.
            sensors: LiDAR sensors to change; None = point clouds not named like radar.
        """
        self.rate = check_rate(rate, "rate", "rain")
        self._init_common(beam_radius_mm, min_particle_mm, min_range, clutter_range,
                          intensity_field, intensity_scale, sensors)

    def particle_field(self) -> ParticleField | None:
        if self.rate == 0.0:
            return None
        slope = 4.1 * self.rate**-0.21
        extinction = db_per_km_to_per_m(1.076 * self.rate**0.67)
        return ParticleField(extinction, hit_rate(8000.0, slope, 1.0, self.min_particle_mm,
                                                  self.beam_radius_mm))


SNOW_TYPES: tuple[str, ...] = ("dry", "wet")


class Snow(_LidarPrecipitation):
    """LiDAR snow: Gunn-Marshall flake echoes near the sensor and extinction dropout."""

    component = "snow"

    def __init__(
        self,
        rate: float = 0.0,
        snow_type: str = "dry",
        wavelength_nm: float = 905.0,
        beam_radius_mm: float = 2.0,
        min_particle_mm: float = 1.0,
        min_range: float = 1.0,
        clutter_range: float = 10.0,
        intensity_field: str | None = "intensity",
        intensity_scale: float = 255.0,
        sensors: list[str] | None = None,
    ) -> None:
        """
        Args:
            rate: snowfall rate as melted water in mm/h (0 = clear; 1 is heavy snowfall).
            snow_type: ``dry`` or ``wet`` (selects the extinction relation).
            wavelength_nm: LiDAR wavelength (905 nm for most automotive LiDARs).
            beam_radius_mm: beam radius near the sensor; a flake whose edge enters it echoes.
            min_particle_mm: smallest flake size that gives a detectable echo.
            min_range: the sensor's minimum range (m); echoes nearer are not reported.
            clutter_range: flake echoes happen within this range (m).
            intensity_field: the intensity field (None or absent: intensity left alone).
            intensity_scale: full-scale intensity, for the echo intensity.
            sensors: LiDAR sensors to change; None = point clouds not named like radar.
        """
        if snow_type not in SNOW_TYPES:
            raise RecipeError(f"snow: snow_type '{snow_type}' is not one of "
                              f"{', '.join(SNOW_TYPES)}")
        self.rate = check_rate(rate, "rate", "snow")
        self.snow_type = snow_type
        self.wavelength_nm = check_positive(wavelength_nm, "wavelength_nm", "snow")
        self._init_common(beam_radius_mm, min_particle_mm, min_range, clutter_range,
                          intensity_field, intensity_scale, sensors)

    def particle_field(self) -> ParticleField | None:
        if self.rate == 0.0:
            return None
        if self.snow_type == "dry":
            a, b = 5.42e-5 * self.wavelength_nm + 5.4958776, 1.38
        else:
            a, b = 1.023e-4 * self.wavelength_nm + 3.7855466, 0.72
        extinction = db_per_km_to_per_m(a * self.rate**b)
        n0 = 3800.0 * self.rate**-0.87
        slope = 2.55 * self.rate**-0.48
        return ParticleField(extinction, hit_rate(n0, slope, 3.0, self.min_particle_mm,
                                                  self.beam_radius_mm))
