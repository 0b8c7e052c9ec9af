"""LiDAR fog: the SeeingThroughFog model (Bijelic et al., CVPR 2020) as LRFusionPR applies it.

Per point at 3-D range d with intensity I in [0, 1] (attenuation beta, noise n, g = 0.45):
``d_max = -ln(n / (I + g)) / (2 beta)`` (the farthest range at which its echo still beats the
noise), ``p_lost = 1 - sqrt(n / (I + g))`` (= ``1 - exp(-beta d_max)``), ``d_new = ln 2 / beta``.
Points nearer than 2 m are removed. A point with ``d < d_max`` is kept and its intensity
attenuated by ``exp(-beta d)``. Each point draws "lost" with probability ``p_lost``; a point not
lost with ``d_max < d`` and ``d_new < d`` is moved along its ray to ``d_new`` (backscatter of the
fog itself) with intensity times ``exp(-beta d_new)``. Of the points neither lost nor moved
(``d <= d_new``, including points kept as stable, as in the reference), each draws a range
``U(0, min(d_max, d))``; those beyond 2 m are candidates and 5 % of them (sampled without
replacement) are added as extra random-scatter points there, intensity times
``exp(-beta d_rand)``. Everything else is dropped.
"""

from __future__ import annotations

import math

import numpy as np

from mpr.components import Augmentation
from mpr.errors import RecipeError
from mpr.frames import Frame, PointCloud

from .sensors import check_positive, intensity_column, lidar_sensors, ranges

#: Gain term of the model (SeeingThroughFog).
G = 0.45
#: Minimum detectable range (m): nearer points are removed.
D_MIN = 2.0
#: Fraction of random-scatter candidates added as points ("found empirically" in the reference).
SCATTER_FRACTION = 0.05
#: Visibility (m) to attenuation (1/m) at 5 % contrast (Koschmieder): beta = 2.996 / V.
CONTRAST_LN = 2.996  # -ln(0.05), as the reference spec rounds it

PRESETS: dict[str, dict[str, float]] = {
    # The values LRFusionPR fogs nuScenes SQ and MulRan Sejong queries with.
    "nuscenes": {"beta": 0.0128, "noise": 0.015, "intensity_scale": 255.0},
    "mulran": {"beta": 0.0163, "noise": 0.02, "intensity_scale": 255.0},
}


def spatial_beta_term(rng: np.random.Generator, xyz: np.ndarray) -> np.ndarray:
    """The reference's spatially varying addition to beta (a sum of |sinusoids| of azimuth and
    height, up to 0.1 1/m, mean about 0.02-0.03): 6-9 components, each
    ``|A_a sin(az + o_a) + A_h sin(az + f_h z + o_h)|`` with ``A ~ U(0, 0.05 / K)``,
    ``f_h in 0..4`` and offsets ``U(0, 2 pi)``. The reference feeds ``tan(y / x)`` as the angle;
    the azimuth ``atan2(y, x)`` is used here."""
    k = int(rng.integers(6, 10))
    f_h = rng.integers(0, 5, size=k)
    o_a = rng.uniform(0, 2 * math.pi, size=k)
    o_h = rng.uniform(0, 2 * math.pi, size=k)
    a_a = rng.uniform(0, 0.1 / k / 2, size=k)
    a_h = rng.uniform(0, 0.1 / k / 2, size=k)
    az = np.arctan2(xyz[:, 1], xyz[:, 0]).astype(np.float64)[:, None]
    z = xyz[:, 2].astype(np.float64)[:, None]
    waves = a_a * np.sin(az + o_a) + a_h * np.sin(az + f_h * z + o_h)
    return np.abs(waves).sum(axis=1)


def fog_points(
    points: np.ndarray,
    intensity_col: int,
    beta: float,
    noise: float,
    intensity_scale: float,
    rng: np.random.Generator,
    random_beta: bool = False,
) -> np.ndarray:
    """The fogged copy of an N x C float32 point array (see the module docstring)."""
    d = ranges(points)
    detectable = np.flatnonzero(d > D_MIN)
    pts, d = points.take(detectable, axis=0), d[detectable]
    raw_intensity = pts[:, intensity_col].astype(np.float64)
    intensity = np.clip(raw_intensity / intensity_scale, 0.0, 1.0)
    beta_i = np.full(len(pts), beta)
    if random_beta:
        beta_i += spatial_beta_term(rng, pts)
    ratio = noise / (intensity + G)
    d_max = -np.log(ratio) / (2.0 * beta_i)
    d_new = math.log(2.0) / beta_i
    p_lost = 1.0 - np.sqrt(ratio)
    lost = rng.random(len(pts)) < p_lost

    beyond_new = d_new < d
    stable = np.flatnonzero(d < d_max)
    moved = np.flatnonzero(~lost & beyond_new & (d_max < d))
    candidates = np.flatnonzero(~lost & ~beyond_new)
    d_rand = rng.random(len(candidates)) * np.minimum(d_max, d)[candidates]
    far_enough = d_rand > D_MIN
    candidates, d_rand = candidates[far_enough], d_rand[far_enough]
    chosen = rng.choice(len(candidates), int(SCATTER_FRACTION * len(candidates)), replace=False)
    scattered, d_rand = candidates[chosen], d_rand[chosen]

    def placed(index: np.ndarray, new_range: np.ndarray | None) -> np.ndarray:
        out = pts.take(index, axis=0)
        travelled = d[index] if new_range is None else new_range
        if new_range is not None:
            out[:, :3] *= (new_range / d[index]).astype(np.float32)[:, None]
        out[:, intensity_col] = raw_intensity[index] * np.exp(-beta_i[index] * travelled)
        return out

    return np.concatenate(
        [placed(stable, None), placed(moved, d_new[moved]), placed(scattered, d_rand)]
    ).astype(np.float32, copy=False)


class Fog(Augmentation):
    """LiDAR fog (SeeingThroughFog model, see the module docstring) on point clouds."""

    def __init__(
        self,
        visibility: float | None = None,
        beta: float | None = None,
        preset: str | None = None,
        noise: float | None = None,
        intensity_field: str = "intensity",
        intensity_scale: float | None = None,
        random_beta: bool = False,
        sensors: list[str] | None = None,
    ) -> None:
        """
        Args:
            visibility: meteorological visibility in metres; beta = 2.996 / visibility
                (``inf`` = clear: frames pass unchanged).
            beta: attenuation coefficient in 1/m, instead of visibility (0 = clear).
            preset: ``nuscenes`` (beta 0.0128, noise 0.015) or ``mulran`` (beta 0.0163, noise
                0.02), the reference's fog; visibility / beta / noise given here override it.
            noise: the model's noise level n (0 < n < 0.45); default the preset's, else 0.015.
            intensity_field: the point field holding intensity.
            intensity_scale: divisor bringing intensity to [0, 1] (nuScenes and the reference
                MulRan pipeline: 255); default the preset's, else 255.
            random_beta: add the reference's spatially varying random term to beta (effective
                beta about 3x nominal); off by default.
            sensors: names of the LiDAR sensors to fog; None = every point cloud whose name
                does not contain "radar".
        """
        name = "fog"
        if preset is not None and preset not in PRESETS:
            raise RecipeError(f"fog: unknown preset '{preset}'; valid: {', '.join(PRESETS)}")
        base = PRESETS.get(preset or "", {})
        if visibility is not None and beta is not None:
            raise RecipeError("fog: give visibility or beta, not both")
        if visibility is not None:
            if not (isinstance(visibility, (int, float)) and visibility > 0):
                raise RecipeError(f"fog: visibility must be > 0 metres (inf = clear), got "
                                  f"{visibility!r}")
            beta = CONTRAST_LN / float(visibility)
        elif beta is None:
            if not base:
                raise RecipeError("fog: set visibility (m), beta (1/m) or preset "
                                  f"({', '.join(PRESETS)})")
            beta = base["beta"]
        if not (isinstance(beta, (int, float)) and beta >= 0 and math.isfinite(beta)):
            raise RecipeError(f"fog: beta must be a finite number >= 0 (1/m), got {beta!r}")
        noise = base.get("noise", 0.015) if noise is None else noise
        if not (isinstance(noise, (int, float)) and 0 < noise < G):
            raise RecipeError(f"fog: noise must lie in (0, {G}), got {noise!r}")
        scale = base.get("intensity_scale", 255.0) if intensity_scale is None else intensity_scale
        self.visibility = None if visibility is None else float(visibility)
        self.beta = float(beta)
        self.preset = preset
        self.noise = float(noise)
        self.intensity_field = intensity_field
        self.intensity_scale = check_positive(scale, "intensity_scale", name)
        self.random_beta = bool(random_beta)
        self.sensors = None if sensors is None else list(sensors)

    def __call__(self, frame: Frame, rng: np.random.Generator) -> Frame:
        names = lidar_sensors(frame, self.sensors, "fog")
        if self.beta == 0.0:
            return frame.with_sensors()
        changed = {}
        for name in names:
            cloud = frame.sensors[name]
            assert isinstance(cloud, PointCloud)
            col = intensity_column(cloud, self.intensity_field, "fog", name)
            pts = fog_points(cloud.points, col, self.beta, self.noise, self.intensity_scale, rng,
                             self.random_beta)
            changed[name] = PointCloud(pts, cloud.fields)
        return frame.with_sensors(**changed)
