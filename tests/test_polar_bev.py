"""polar_bev: hand-computed cells, normalisation, rotation, LiDAR/radar alignment, scans."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from mpr_polar_bev.points import voxel_downsample

import mpr
from mpr.errors import MprError, RecipeError
from mpr.frames import PointCloud, PolarScan, rotate_sensor_data


def build(**settings):
    return mpr.get_registries().representations.build({"name": "polar_bev", **settings})


def polar_point(az: float, r: float, z: float = 0.0) -> list[float]:
    return [r * math.cos(az), r * math.sin(az), z]


def cell_centre_points(rows: int, cols: int, max_range: float, cells) -> np.ndarray:
    """Points in the middle of the given (row, col) cells, far from every cell edge."""
    pts = []
    for v, u in cells:
        az = math.pi * (1.0 - 2.0 * (u + 0.5) / cols)
        pts.append(polar_point(az, (v + 0.5) * max_range / rows, 0.3))
    return np.asarray(pts, dtype=np.float32)


def random_cells(rng: np.random.Generator, n: int) -> list[tuple[int, int]]:
    """Up to n distinct (row, col) cells of a 200 x 900 grid."""
    flat = np.unique(rng.integers(0, 200 * 900, n))
    return [(int(f) // 900, int(f) % 900) for f in flat]


# Hand-computed (R = 80 m, 200 rows, 900 cols): col = floor(0.5 (1 - az/pi) 900),
# row = floor(r / 80 * 200).
HAND_POINTS = [
    (polar_point(0.0, 10.2), (25, 450)),  # +x: col 900/2; 10.2 m -> 25.5 -> row 25
    (polar_point(0.5, 30.1), (75, 378)),  # 450 - 0.5*450/pi = 378.38; 75.25
    (polar_point(-2.0, 55.55), (138, 736)),  # 450 + 2*450/pi = 736.48; 138.875
    (polar_point(3.1, 79.9), (199, 5)),  # 450 - 3.1*450/pi = 5.96; 199.75
]


def test_hand_computed_cells_and_reference_normalisation() -> None:
    pts = [p for p, _ in HAND_POINTS]
    pts += [polar_point(0.0, 10.3), polar_point(-0.001, 10.25)]  # 2 more in (25, 450)
    pts += [polar_point(1.0, 80.0), polar_point(1.0, 80.01)]  # at / beyond max_range: dropped
    image = build().render(PointCloud(np.asarray(pts, dtype=np.float32)))
    assert image.shape == (1, 200, 900) and image.dtype == np.float32
    expected = np.zeros((200, 900), dtype=np.float32)
    # counts 3 and 1, max 3: round(30 / 30 * 255) = 255 and round(10 / 30 * 255) = 85, / 256
    expected[25, 450] = 255 / 256
    for _, (v, u) in HAND_POINTS[1:]:
        expected[v, u] = 85 / 256
    np.testing.assert_array_equal(image[0], expected)


def test_cap_normalisation_and_count_cap() -> None:
    pts = [polar_point(0.0, 10.2)] * 5 + [polar_point(0.5, 30.1)]
    image = build(normalization="cap", count_cap=4).render(PointCloud(np.asarray(pts, "f4")))
    assert image[0, 25, 450] == 1.0  # 5 points capped at 4, / 4
    assert image[0, 75, 378] == 0.25
    assert np.count_nonzero(image) == 2
    # Reference normalisation with the same cap: 4 -> 255, 1 -> round(10/40*255) = 64 (63.75).
    image = build(count_cap=4).render(PointCloud(np.asarray(pts, "f4")))
    assert image[0, 25, 450] == 255 / 256 and image[0, 75, 378] == 64 / 256


def test_height_band_is_strict_and_optional() -> None:
    pts = np.asarray(
        [polar_point(0.5, 30.1, z) for z in (-1.5, -1.0, -0.5, 2.0, 3.5)], dtype=np.float32
    )
    cloud = PointCloud(pts)
    dense = build(normalization="cap", count_cap=10)
    assert dense.render(cloud)[0, 75, 378] == pytest.approx(0.5)
    band = build(normalization="cap", count_cap=10, z_min=-1.0, z_max=3.5)
    assert band.render(cloud)[0, 75, 378] == pytest.approx(0.2)  # only -0.5 and 2.0 remain


def test_nan_inf_dropped_and_empty_cloud_is_zero() -> None:
    good = polar_point(0.5, 30.1)
    pts = np.asarray(
        [good, [np.nan, 1, 0], [1, np.inf, 0], [-np.inf, 0, 0], [5, 5, np.nan], [2, 2, np.inf]],
        dtype=np.float32,
    )
    rep = build(normalization="cap")
    image = rep.render(PointCloud(pts))
    assert np.isfinite(image).all() and np.count_nonzero(image) == 1
    assert image[0, 75, 378] == pytest.approx(0.1)
    for empty in (np.zeros((0, 4), "f4"), np.full((3, 3), np.nan, "f4")):
        fields = ("x", "y", "z", "intensity")[: empty.shape[1]]
        for r in (build(), build(voxel_size=0.4), build(reference_radar_crop=True)):
            out = r.render(PointCloud(empty, fields))
            assert out.shape == r.output_shape and not out.any()


def test_reference_radar_crop_quirk() -> None:
    near = [polar_point(0.5, 30.1)]
    far = [polar_point(-1.0, 120.0)] * 5  # beyond 80 m, inside the quirk's 160 m
    cloud = PointCloud(np.asarray(near + far, dtype=np.float32))
    intent = build(rows=50, cols=225).render(cloud)
    quirk = build(rows=50, cols=225, reference_radar_crop=True).render(cloud)
    assert intent.shape == quirk.shape == (1, 50, 225)
    # Row: floor(30.1 / 80 * 50) = 18 = floor(30.1 / 160 * 100); col floor(0.5(1-0.5/pi)225)=94
    assert intent[0, 18, 94] == 255 / 256 and np.count_nonzero(intent) == 1
    # The far cell (count 5) sets the maximum: round(10 / 50 * 255) = 51.
    assert quirk[0, 18, 94] == 51 / 256 and np.count_nonzero(quirk) == 1


def test_voxel_downsampling_matches_a_naive_centroid_grid() -> None:
    rng = np.random.default_rng(3)
    xyz = rng.uniform(-3, 3, size=(400, 3)).astype(np.float32)
    xyz = np.concatenate([xyz, xyz[:50] + 0.01])  # some voxels with several points
    size = 0.4
    origin = xyz.min(axis=0).astype(np.float64) - size / 2
    groups: dict[tuple[int, ...], list[np.ndarray]] = {}
    for p in xyz:
        groups.setdefault(tuple(np.floor((p - origin) / size).astype(int)), []).append(p)
    naive = np.asarray(sorted(tuple(np.mean(g, axis=0)) for g in groups.values()))
    ours = voxel_downsample(xyz, size)
    ours = np.asarray(sorted(map(tuple, ours)))
    assert ours.shape == naive.shape
    np.testing.assert_allclose(ours, naive, atol=1e-5)
    assert voxel_downsample(xyz, 0.0) is xyz
    # A finite but absurd z (no height band) takes the slow grouping path, same voxels.
    outlier = np.concatenate([xyz, [[0.0, 0.0, 1e30]]]).astype(np.float32)
    far = voxel_downsample(outlier, size)
    assert len(far) == len(naive) + 1 and far[:, 2].max() == np.float32(1e30)


def test_voxel_setting_counts_voxels_not_points() -> None:
    pts = np.asarray([polar_point(0.5, 30.1, 0.1 + 0.01 * i) for i in range(8)], "f4")
    cap = build(normalization="cap")
    assert cap.render(PointCloud(pts))[0, 75, 378] == pytest.approx(0.8)
    voxel = build(normalization="cap", voxel_size=0.4)
    assert voxel.render(PointCloud(pts))[0, 75, 378] == pytest.approx(0.1)


@pytest.mark.parametrize("k", [1, 7, -3, 450, 899, 1800 + 5])
def test_rotation_by_whole_columns_is_a_column_shift(k: int) -> None:
    rng = np.random.default_rng(k % 97)
    pts = cell_centre_points(200, 900, 80.0, random_cells(rng, 300))
    rep = build(normalization="cap")
    cloud = PointCloud(pts)
    angle = k * rep.rotation_step
    rendered = rep.render(rotate_sensor_data(cloud, angle))
    shifted = rep.rotate_image(torch.from_numpy(rep.render(cloud))[None], angle)[0]
    np.testing.assert_array_equal(shifted.numpy(), rendered)
    np.testing.assert_array_equal(rep.rotate_image(rep.render(cloud), angle), rendered)
    if k == 1:  # turning the sensor CCW moves the scene clockwise: columns roll right
        assert np.array_equal(rendered, np.roll(rep.render(cloud), 1, axis=-1))


def test_rotation_refuses_fractional_columns() -> None:
    rep = build(cols=900)
    assert rep.rotation_step == pytest.approx(2 * math.pi / 900)
    with pytest.raises(MprError, match=r"2\*pi/900"):
        rep.rotate_image(torch.zeros(1, 200, 900), 0.5 * rep.rotation_step)
    # A float angle a hair off a whole column (accumulated rounding) is accepted.
    out = rep.rotate_image(torch.ones(1, 1, 200, 900), 3 * rep.rotation_step * (1 + 1e-12))
    assert out.shape == (1, 1, 200, 900)


def test_lidar_and_radar_bevs_rotate_consistently() -> None:
    rng = np.random.default_rng(11)
    pts = cell_centre_points(200, 900, 80.0, random_cells(rng, 150))
    cloud = PointCloud(pts)
    lidar, radar = build(rows=200, cols=900), build(rows=50, cols=225)

    def aligned(l_img: np.ndarray, r_img: np.ndarray) -> bool:
        pooled = l_img[0].reshape(50, 4, 225, 4).max(axis=(1, 3)) > 0
        return np.array_equal(pooled, r_img[0] > 0)

    assert aligned(lidar.render(cloud), radar.render(cloud))
    for m in (1, 17, 100, -40):
        angle = m * 2 * math.pi / 225
        l_rot = lidar.rotate_image(torch.from_numpy(lidar.render(cloud)), angle).numpy()
        r_rot = radar.rotate_image(torch.from_numpy(radar.render(cloud)), angle).numpy()
        turned = rotate_sensor_data(cloud, angle)
        np.testing.assert_array_equal(l_rot, lidar.render(turned))
        np.testing.assert_array_equal(r_rot, radar.render(turned))
        assert aligned(l_rot, r_rot)


# ---- scanning-radar polar scans --------------------------------------------------------------


def ring_and_ray_scan(n_az: int = 400, n_bins: int = 2000, res: float = 0.05):
    """Power 20 everywhere, 250 on a ring at 30.0-30.5 m and on the ray nearest az = 1 rad."""
    az = np.arange(n_az) * (2 * math.pi / n_az) - math.pi
    power = np.full((n_az, n_bins), 20, dtype=np.uint8)
    ranges = np.arange(n_bins) * res
    power[:, (ranges >= 30.0) & (ranges < 30.5)] = 250
    ray = int(np.argmin(np.abs(az - 1.0)))
    power[ray, :1500] = 250
    return PolarScan(power, res, az), float(az[ray])


def test_polar_scan_ring_and_ray_land_in_the_right_row_and_column() -> None:
    scan, ray_az = ring_and_ray_scan()
    rep = build(rows=50, cols=225)
    image = rep.render(scan)
    assert image.shape == (1, 50, 225) and image.dtype == np.float32
    assert image.min() >= 0.0 and image.max() <= 1.0
    ring_row = int(np.argmax(image[0].mean(axis=1)))
    assert ring_row == math.floor(30.25 / 80 * 50)  # 18
    ray_col = int(np.argmax(image[0, 30:].mean(axis=0)))
    assert ray_col == math.floor(0.5 * (1 - ray_az / math.pi) * 225)  # 76
    # The point projection puts a reflector on that ray at that range in the same cell.
    cloud = PointCloud(np.asarray([polar_point(ray_az, 30.25)], dtype=np.float32))
    assert np.argwhere(rep.render(cloud)[0]).tolist() == [[ring_row, ray_col]]


def test_polar_scan_rows_in_any_order_and_uneven_spacing_land_right() -> None:
    scan, ray_az = ring_and_ray_scan()
    rep = build(rows=50, cols=225)
    reference = rep.render(scan)
    perm = np.random.default_rng(0).permutation(len(scan.azimuths))
    shuffled = PolarScan(scan.power[perm], scan.range_resolution, scan.azimuths[perm] + 2 * math.pi)
    np.testing.assert_allclose(rep.render(shuffled), reference, atol=1e-6)
    jitter = np.random.default_rng(1).uniform(-0.3, 0.3, len(scan.azimuths)) * (2 * math.pi / 400)
    uneven = PolarScan(scan.power[perm], scan.range_resolution, scan.azimuths[perm] + jitter[perm])
    image = rep.render(uneven)
    assert int(np.argmax(image[0, 30:].mean(axis=0))) == 76
    assert int(np.argmax(image[0].mean(axis=1))) == 18


def test_polar_scan_area_averaging_conserves_mean_and_antialiases() -> None:
    rng = np.random.default_rng(5)
    res = 0.05
    power = rng.integers(0, 256, size=(400, 2000)).astype(np.uint8)
    az = np.arange(400) * (2 * math.pi / 400)
    # Bins centred at (j + 0.5) * res tile [0, 80) exactly with the first 1600 bins.
    scan = PolarScan(power, res, az, range_offset=res / 2)
    image = build(rows=50, cols=225).render(scan)
    assert image.mean() == pytest.approx(power[:, :1600].mean() / 255, rel=1e-5)
    stripes = np.zeros((400, 2000), dtype=np.uint8)
    stripes[:, ::2] = 255  # a pattern far finer than an output row
    flat = build(rows=50, cols=225).render(PolarScan(stripes, res, az, range_offset=res / 2))
    np.testing.assert_allclose(flat, 0.5, atol=1e-5)


def test_polar_scan_float_power_and_rotation() -> None:
    scan, _ = ring_and_ray_scan()
    rep = build(rows=50, cols=225)
    as_float = PolarScan(scan.power.astype(np.float32) / 255, scan.range_resolution, scan.azimuths)
    np.testing.assert_allclose(rep.render(as_float), rep.render(scan), atol=1e-6)
    for m in (1, 56, -3):
        angle = m * rep.rotation_step
        np.testing.assert_allclose(
            rep.rotate_image(torch.from_numpy(rep.render(scan)), angle).numpy(),
            rep.render(rotate_sensor_data(scan, angle)),
            atol=1e-5,
        )


def test_polar_scan_shorter_than_max_range_and_bad_input() -> None:
    power = np.full((360, 100), 255, dtype=np.uint8)  # 100 bins of 0.4 m = 40 m of 80
    image = build(rows=50, cols=225).render(PolarScan(power, 0.4))
    assert image[0, :24].min() == pytest.approx(1.0) and not image[0, 26:].any()
    with pytest.raises(MprError, match="range_resolution"):
        build().render(PolarScan(power, 0.0))
    with pytest.raises(MprError, match="azimuth"):
        az = np.zeros(360)
        az[3] = np.nan
        build().render(PolarScan(power, 0.4, az))


# ---- settings ---------------------------------------------------------------------------------


def test_settings_are_checked_and_keyed() -> None:
    rep = build(rows=50, cols=225)
    assert rep.output_shape == (1, 50, 225)
    key = rep.settings_key()
    assert key["kind"] == "polar_bev" and key["rows"] == 50 and "reference_radar_crop" in key
    for change in ({"z_min": -1.0}, {"voxel_size": 0.4}, {"normalization": "cap"},
                   {"count_cap": 5}, {"reference_radar_crop": True}, {"crop_3d": True},
                   {"max_range": 60.0}):
        assert build(rows=50, cols=225, **change).settings_key() != key
    for bad, pattern in (({"rows": 0}, "rows"), ({"max_range": -1.0}, "max_range"),
                         ({"normalization": "minmax"}, "reference, cap"),
                         ({"z_min": 1.0, "z_max": 0.0}, "z_min"),
                         ({"voxel_size": -0.1}, "voxel_size")):
        with pytest.raises(RecipeError, match=pattern):
            build(**bad)


def test_crop_3d_drops_high_points_inside_the_horizontal_extent() -> None:
    pts = np.asarray([polar_point(0.5, 70.1, 50.0)], dtype=np.float32)  # 3-D range 86 m
    assert build().render(PointCloud(pts)).any()
    assert not build(crop_3d=True).render(PointCloud(pts)).any()
