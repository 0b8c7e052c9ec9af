"""Radar in rain or snow: mild two-way attenuation and near-range precipitation clutter.

Millimetre-wave radar sees through precipitation far better than LiDAR, so the model is
deliberately mild. The specific attenuation follows the ITU-R P.838 power law
``gamma = k R^a dB/km`` (defaults k = 1.0, a = 0.73 approximate the 76-81 GHz automotive band:
about 5 dB/km at 10 mm/h); a return from range r loses ``2 gamma r / 1000`` dB.

- Polar scans (power images): power is treated as linear and scaled by the two-way
  transmittance; clutter adds speckle (exponentially distributed power, mean
  ``clutter * full_scale * (1 - exp(-R / 10)) * exp(-r / clutter_range)``) that fades with
  range; the result is clipped to the power type's range.
- Radar point clouds: each point survives with probability equal to its two-way
  transmittance and its ``rcs`` field (if present, dBsm) drops by the two-way loss; clutter
  adds ``Poisson(clutter_points * R / 10)`` weak points (rcs -10 dBsm, other fields 0) at
  uniform azimuth and range in ``[1, clutter_range)`` m, z = 0.

A rate of 0 leaves frames unchanged.
"""

from __future__ import annotations

import math

import numpy as np

from mpr.components import Augmentation
from mpr.frames import Frame, PointCloud, PolarScan

from .sensors import check_rate, db_per_km_to_per_m, radar_sensors, ranges

#: Radar cross-section (dBsm) given to clutter points.
CLUTTER_RCS = -10.0


def full_scale(power: np.ndarray) -> float:
    if np.issubdtype(power.dtype, np.integer):
        return float(np.iinfo(power.dtype).max)
    return 1.0


class RadarWeather(Augmentation):
    """Rain / snow on radar: two-way attenuation plus near-range clutter (see module)."""

    def __init__(
        self,
        rate: float = 0.0,
        attenuation_k: float = 1.0,
        attenuation_exponent: float = 0.73,
        clutter: float = 0.05,
        clutter_points: float = 5.0,
        clutter_range: float = 15.0,
        sensors: list[str] | None = None,
    ) -> None:
        """
        Args:
            rate: precipitation rate in mm/h (0 = clear).
            attenuation_k: k of ``gamma = k R^a`` dB/km (one-way specific attenuation).
            attenuation_exponent: a of ``gamma = k R^a``.
            clutter: polar scans: mean clutter power at zero range for heavy precipitation,
                as a fraction of full scale.
            clutter_points: point clouds: mean number of clutter points at 10 mm/h.
            clutter_range: metres over which clutter fades (scans) or is spread (points).
            sensors: radar sensors to change; None = every polar scan and every point cloud
                whose name contains "radar".
        """
        name = "radar_weather"
        self.rate = check_rate(rate, "rate", name)
        self.attenuation_k = check_rate(attenuation_k, "attenuation_k", name)
        self.attenuation_exponent = check_rate(attenuation_exponent, "attenuation_exponent",
                                               name)
        self.clutter = check_rate(clutter, "clutter", name)
        self.clutter_points = check_rate(clutter_points, "clutter_points", name)
        self.clutter_range = check_rate(clutter_range, "clutter_range", name)
        self.sensors = None if sensors is None else list(sensors)

    @property
    def extinction(self) -> float:
        """Two-way amplitude of the loss: transmittance at range r is ``exp(-2 e r)``."""
        gamma = self.attenuation_k * self.rate**self.attenuation_exponent
        return db_per_km_to_per_m(gamma)

    def __call__(self, frame: Frame, rng: np.random.Generator) -> Frame:
        names = radar_sensors(frame, self.sensors, "radar_weather")
        if self.rate == 0.0:
            return frame.with_sensors()
        changed = {}
        for name in names:
            data = frame.sensors[name]
            if isinstance(data, PolarScan):
                changed[name] = self._scan(data, rng)
            else:
                assert isinstance(data, PointCloud)
                changed[name] = self._cloud(data, rng)
        return frame.with_sensors(**changed)

    def _scan(self, scan: PolarScan, rng: np.random.Generator) -> PolarScan:
        power = np.asarray(scan.power)
        r = np.arange(power.shape[1]) * scan.range_resolution + scan.range_offset
        r = np.clip(r, 0.0, None)
        transmittance = np.exp(-2.0 * self.extinction * r)
        top = full_scale(power)
        strength = self.clutter * top * -math.expm1(-self.rate / 10.0)
        mean_clutter = strength * np.exp(-r / max(self.clutter_range, 1e-9))
        noise = rng.exponential(1.0, size=power.shape) * mean_clutter
        out = power.astype(np.float64) * transmittance + noise
        if np.issubdtype(power.dtype, np.integer):
            out = np.clip(np.rint(out), 0, top)
        return PolarScan(out.astype(power.dtype), scan.range_resolution, scan.azimuths.copy(),
                         scan.range_offset)

    def _cloud(self, cloud: PointCloud, rng: np.random.Generator) -> PointCloud:
        d = np.nan_to_num(ranges(cloud.points), nan=0.0, posinf=0.0)
        transmittance = np.exp(-2.0 * self.extinction * d)
        keep = np.flatnonzero(rng.random(len(cloud)) < transmittance)
        pts = cloud.points.take(keep, axis=0)
        has_rcs = "rcs" in cloud.fields
        if has_rcs:
            loss_db = 10.0 * np.log10(transmittance[keep])
            pts[:, cloud.fields.index("rcs")] += loss_db.astype(np.float32)
        n_clutter = int(rng.poisson(self.clutter_points * self.rate / 10.0))
        extra = np.zeros((n_clutter, pts.shape[1]), dtype=np.float32)
        if n_clutter:
            az = rng.uniform(-math.pi, math.pi, n_clutter)
            rr = rng.uniform(1.0, max(self.clutter_range, 1.0), n_clutter)
            extra[:, 0] = rr * np.cos(az)
            extra[:, 1] = rr * np.sin(az)
            if has_rcs:
                extra[:, cloud.fields.index("rcs")] = CLUTTER_RCS
        return PointCloud(np.concatenate([pts, extra]), cloud.fields)
