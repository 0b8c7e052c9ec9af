"""weather: fog model against its formulas, rain/snow/radar models, clear weather, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest
from mpr_weather.fog import spatial_beta_term
from mpr_weather.precipitation import Rain, Snow

import mpr
from mpr.errors import RecipeError
from mpr.frames import Frame, PointCloud, PolarScan, Pose2D

FIELDS = ("x", "y", "z", "intensity", "ring")


def build(config: dict):
    return mpr.get_registries().augmentations.build(config)


def cloud_at(ranges: np.ndarray, intensity: float | np.ndarray, seed: int = 0) -> PointCloud:
    """Points at the given 3-D ranges in random directions, with a ring index column."""
    rng = np.random.default_rng(seed)
    az = rng.uniform(-math.pi, math.pi, len(ranges))
    el = rng.uniform(-0.3, 0.1, len(ranges))
    pts = np.stack(
        [ranges * np.cos(el) * np.cos(az), ranges * np.cos(el) * np.sin(az), ranges * np.sin(el),
         np.broadcast_to(intensity, ranges.shape), rng.integers(0, 64, len(ranges))], axis=1
    ).astype(np.float32)
    return PointCloud(pts, FIELDS)


def radar_scan(seed: int = 0) -> PolarScan:
    rng = np.random.default_rng(seed)
    return PolarScan(rng.integers(40, 200, (400, 2000)).astype(np.uint8), 0.05)


def radar_cloud(seed: int = 0) -> PointCloud:
    rng = np.random.default_rng(seed)
    pts = np.concatenate([rng.uniform(-80, 80, (2000, 2)), np.zeros((2000, 1)),
                          rng.uniform(-5, 20, (2000, 1))], axis=1).astype(np.float32)
    return PointCloud(pts, ("x", "y", "z", "rcs"))


def frame_of(**sensors) -> Frame:
    return Frame("f0", 0.0, Pose2D(0.0, 0.0), dict(sensors))


def measured_ranges(cloud: PointCloud) -> np.ndarray:
    return np.linalg.norm(cloud.points[:, :3].astype(np.float64), axis=1)


def unmoved(before: PointCloud, after: PointCloud) -> np.ndarray:
    """Mask over ``before``: points whose x, y, z appear unchanged in ``after``."""
    def rows(c: PointCloud) -> np.ndarray:
        return np.ascontiguousarray(c.points[:, :3]).view("V12").ravel()

    return np.isin(rows(before), rows(after))


# ---- fog ------------------------------------------------------------------------------------


def test_fog_keeps_exactly_the_points_inside_d_max() -> None:
    rng = np.random.default_rng(1)
    d = rng.uniform(0.5, 200.0, 6000)
    intensity = rng.uniform(0, 255, 6000)
    cloud = cloud_at(d, intensity)
    for visibility in (300.0, 100.0, 40.0):
        beta, n, g = 2.996 / visibility, 0.015, 0.45
        out = build({"name": "fog", "visibility": visibility})(frame_of(lidar=cloud), rng)
        fogged = out.sensors["lidar"]
        d32 = measured_ranges(cloud)
        d_max = -np.log(n / (cloud.points[:, 3] / 255.0 + g)) / (2 * beta)
        expected = (d32 > 2.0) & (d32 < d_max)
        np.testing.assert_array_equal(unmoved(cloud, fogged), expected)
        # Their intensity is attenuated by exp(-beta d).
        stable = fogged.points[: int(expected.sum())]
        np.testing.assert_allclose(
            stable[:, 3], cloud.points[expected, 3] * np.exp(-beta * d32[expected]), rtol=1e-5
        )
        assert fogged.fields == FIELDS and (stable[:, 4] == cloud.points[expected, 4]).all()


def test_fog_survival_falls_with_range_and_with_lower_visibility() -> None:
    d = np.repeat([10.0, 40.0, 80.0, 120.0, 160.0], 2000)
    cloud = cloud_at(d, 0.3 * 255)
    survival = {}
    for visibility in (400.0, 150.0):
        out = build({"name": "fog", "visibility": visibility})(
            frame_of(lidar=cloud), np.random.default_rng(0))
        kept = unmoved(cloud, out.sensors["lidar"]).reshape(5, 2000).mean(axis=1)
        d_max = -math.log(0.015 / (0.3 + 0.45)) / (2 * 2.996 / visibility)
        np.testing.assert_array_equal(kept, (np.array([10, 40, 80, 120, 160]) < d_max) * 1.0)
        survival[visibility] = kept
    assert (np.diff(survival[150.0]) <= 0).all()
    assert survival[150.0].sum() < survival[400.0].sum()


def test_fog_moves_and_scatters_as_the_model_says() -> None:
    beta, n, g, i = 0.05, 0.015, 0.45, 0.2
    d = np.full(20000, 40.0)  # beyond d_max = 27.8 m and d_new = 13.9 m
    cloud = cloud_at(d, i * 255)
    out = build({"name": "fog", "beta": beta})(frame_of(lidar=cloud), np.random.default_rng(3))
    r = measured_ranges(out.sensors["lidar"])
    d_new = math.log(2) / beta
    moved = np.isclose(r, d_new, rtol=1e-5)
    p_survive = math.sqrt(n / (i + g))  # 1 - p_lost
    sigma = math.sqrt(p_survive * (1 - p_survive) / len(d))
    assert abs(moved.sum() / len(d) - p_survive) < 4 * sigma
    assert moved.all()  # nothing else: no point is stable, none is a scatter candidate
    # Points nearer than d_new are scatter candidates: 5 % land at U(0, min(d_max, d)) > 2 m.
    near = cloud_at(np.full(20000, 10.0), i * 255, seed=1)
    out = build({"name": "fog", "beta": beta})(frame_of(lidar=near), np.random.default_rng(4))
    r = measured_ranges(out.sensors["lidar"])
    extra = r[20000:]
    assert (r[:20000] == pytest.approx(10.0, rel=1e-5))  # all stable (10 < d_max)
    assert len(extra) == pytest.approx(0.05 * 20000 * p_survive * 0.8, rel=0.1)
    assert extra.min() > 2.0 and extra.max() < 10.0


def test_fog_removes_near_points_and_presets() -> None:
    cloud = cloud_at(np.array([0.5, 1.9, 2.5, 30.0]), 100.0)
    out = build({"name": "fog", "preset": "nuscenes"})(frame_of(lidar=cloud),
                                                       np.random.default_rng(0))
    assert (measured_ranges(out.sensors["lidar"])[:2] > 2.0).all()
    fog = build({"name": "fog", "preset": "mulran"})
    assert (fog.beta, fog.noise, fog.intensity_scale) == (0.0163, 0.02, 255.0)
    fog = build({"name": "fog", "preset": "mulran", "visibility": 100.0, "noise": 0.03})
    assert fog.beta == pytest.approx(0.02996) and fog.noise == 0.03
    for bad, pattern in (({}, "visibility"), ({"visibility": 10.0, "beta": 0.1}, "not both"),
                         ({"preset": "oxford"}, "nuscenes, mulran"), ({"visibility": -5.0}, "> 0"),
                         ({"beta": 0.1, "noise": 0.6}, "noise")):
        with pytest.raises(RecipeError, match=pattern):
            build({"name": "fog", **bad})


def test_random_beta_term_raises_attenuation() -> None:
    rng = np.random.default_rng(0)
    xyz = rng.uniform(-50, 50, (5000, 3))
    term = spatial_beta_term(rng, xyz)
    assert term.min() >= 0 and term.max() <= 0.1 and 0.005 < term.mean() < 0.06
    d = rng.uniform(3, 120, 5000)
    cloud = cloud_at(d, 128.0)
    plain = build({"name": "fog", "preset": "nuscenes"})
    varied = build({"name": "fog", "preset": "nuscenes", "random_beta": True})
    kept_plain = unmoved(cloud, plain(frame_of(lidar=cloud), np.random.default_rng(1)).sensors[
        "lidar"]).sum()
    kept_varied = unmoved(cloud, varied(frame_of(lidar=cloud), np.random.default_rng(1)).sensors[
        "lidar"]).sum()
    assert kept_varied < kept_plain


def test_fog_needs_the_intensity_field() -> None:
    cloud = PointCloud(np.ones((5, 3), np.float32) * 10)
    with pytest.raises(RecipeError, match="no field 'intensity'"):
        build({"name": "fog", "visibility": 50.0})(frame_of(lidar=cloud), np.random.default_rng())


# ---- rain and snow ---------------------------------------------------------------------------


MODELS = [Rain(rate=50.0), Snow(rate=2.0), Snow(rate=2.0, snow_type="wet")]


@pytest.mark.parametrize("model", MODELS)
def test_precipitation_dropout_and_clutter_follow_the_formulas(model) -> None:
    field = model.particle_field()
    n = 20000
    for distance in (6.0, 25.0, 150.0):
        cloud = cloud_at(np.full(n, distance), 100.0, seed=int(distance))
        out = model(frame_of(lidar=cloud), np.random.default_rng(int(distance))).sensors["lidar"]
        span = max(min(distance, 10.0) - 1.0, 0.0)
        p_hit = 1 - math.exp(-field.hit_rate * span)
        p_keep = (1 - p_hit) * math.exp(-2 * field.extinction * distance)
        kept = unmoved(cloud, out).mean()
        assert abs(kept - p_keep) < 4 * math.sqrt(p_keep * (1 - p_keep) / n) + 1e-9
        r = measured_ranges(out)
        clutter = r < distance * (1 - 1e-5)
        assert abs(clutter.sum() / n - p_hit) < 4 * math.sqrt(p_hit * (1 - p_hit) / n) + 1e-9
        if clutter.any():
            assert r[clutter].min() >= 1.0 and r[clutter].max() <= 10.0
            assert out.points[clutter, 3].max() <= 0.1 * 255
        target = ~clutter
        np.testing.assert_allclose(
            out.points[target, 3], 100.0 * math.exp(-2 * field.extinction * distance), rtol=1e-5)


def test_heavier_precipitation_means_more_dropout_and_clutter() -> None:
    light, heavy = Rain(rate=2.0).particle_field(), Rain(rate=25.0).particle_field()
    assert heavy.extinction > light.extinction and heavy.hit_rate > light.hit_rate
    # Carbonneau: 1.076 * 10^0.67 dB/km at 10 mm/h, in 1/m.
    assert Rain(rate=10.0).particle_field().extinction == pytest.approx(
        1.076 * 10**0.67 * math.log(10) / 10 / 1000)
    dry = Snow(rate=1.0).particle_field()
    assert dry.extinction == pytest.approx((5.42e-5 * 905 + 5.4958776) * math.log(10) / 1e4)
    with pytest.raises(RecipeError, match="dry, wet"):
        Snow(rate=1.0, snow_type="slush")
    with pytest.raises(RecipeError, match="rate"):
        build({"name": "rain", "rate": -1.0})


# ---- radar ----------------------------------------------------------------------------------


def test_radar_weather_attenuates_scans_and_clouds_mildly() -> None:
    aug = build({"name": "radar_weather", "rate": 10.0})
    scan, cloud = radar_scan(), radar_cloud()
    out = aug(frame_of(radar=scan, radar_pc=cloud), np.random.default_rng(0))
    wet = out.sensors["radar"]
    assert wet.power.dtype == np.uint8 and wet.power.shape == scan.power.shape
    far = slice(1700, 2000)  # 85-100 m: clutter has faded, only attenuation remains
    r = np.arange(1700, 2000) * 0.05
    expected = (scan.power[:, far] * np.exp(-2 * aug.extinction * r)).mean()
    assert wet.power[:, far].mean() == pytest.approx(expected, abs=0.6)
    assert 0.75 < wet.power[:, far].mean() / scan.power[:, far].mean() < 1.0  # mild
    assert wet.power[:, :40].mean() > scan.power[:, :40].mean()  # near-range clutter
    pc = out.sensors["radar_pc"]
    assert pc.fields == cloud.fields and 0.8 * len(cloud) < len(pc) < len(cloud) + 40


def test_radar_weather_defaults_to_radar_sensors_only() -> None:
    lidar = cloud_at(np.full(100, 20.0), 50.0)
    frame = frame_of(lidar=lidar, radar=radar_scan())
    out = build({"name": "radar_weather", "rate": 30.0})(frame, np.random.default_rng(0))
    assert out.sensors["lidar"] is lidar
    fogged = build({"name": "fog", "visibility": 30.0})(
        frame_of(lidar=lidar, radar=radar_cloud()), np.random.default_rng(0))
    assert fogged.sensors["radar"].points.shape == (2000, 4)  # radar cloud untouched by fog
    with pytest.raises(RecipeError, match="sensors lists 'camera'"):
        build({"name": "rain", "rate": 5.0, "sensors": ["camera"]})(frame, np.random.default_rng())
    with pytest.raises(RecipeError, match="holds PolarScan"):
        build({"name": "snow", "rate": 1.0, "sensors": ["radar"]})(frame, np.random.default_rng())


# ---- shared guarantees ----------------------------------------------------------------------

WEATHER = [
    {"name": "fog", "visibility": 60.0},
    {"name": "fog", "preset": "nuscenes", "random_beta": True},
    {"name": "rain", "rate": 20.0},
    {"name": "snow", "rate": 1.5},
    {"name": "radar_weather", "rate": 15.0},
]
CLEAR = [
    {"name": "fog", "visibility": math.inf},
    {"name": "fog", "beta": 0.0},
    {"name": "rain", "rate": 0.0},
    {"name": "snow", "rate": 0.0},
    {"name": "radar_weather", "rate": 0.0},
]


def full_frame() -> Frame:
    rng = np.random.default_rng(7)
    return frame_of(lidar=cloud_at(rng.uniform(0.5, 150, 5000), rng.uniform(0, 255, 5000)),
                    radar=radar_scan(), radar_points=radar_cloud())


@pytest.mark.parametrize("config", CLEAR, ids=lambda c: f"{c['name']}-clear")
def test_clear_weather_leaves_scans_unchanged(config: dict) -> None:
    frame = full_frame()
    out = build(config)(frame, np.random.default_rng(0))
    assert out is not frame
    for name, data in frame.sensors.items():
        got = out.sensors[name]
        values = (data.points, got.points) if isinstance(data, PointCloud) else (data.power,
                                                                                   got.power)
        np.testing.assert_array_equal(values[1], values[0])


@pytest.mark.parametrize("config", WEATHER, ids=lambda c: c["name"])
def test_deterministic_given_seed_and_input_untouched(config: dict) -> None:
    frame = full_frame()
    snapshot = {n: (d.points.copy() if isinstance(d, PointCloud) else d.power.copy())
                for n, d in frame.sensors.items()}
    aug = build(config)
    a = aug(frame, np.random.default_rng(42))
    b = aug(frame, np.random.default_rng(42))
    c = aug(frame, np.random.default_rng(43))
    changed = [n for n in frame.sensors if a.sensors[n] is not frame.sensors[n]]
    assert changed
    for name in changed:
        x, y, z = (getattr(f.sensors[name], "points", None) for f in (a, b, c))
        if x is None:
            x, y, z = (f.sensors[name].power for f in (a, b, c))
        np.testing.assert_array_equal(x, y)
        assert x.shape != z.shape or not np.array_equal(x, z)
    for name, data in frame.sensors.items():
        now = data.points if isinstance(data, PointCloud) else data.power
        np.testing.assert_array_equal(now, snapshot[name])
