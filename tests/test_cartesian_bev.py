"""cartesian_bev: hand-computed cells, extent, honest (re-rendered) rotation."""

from __future__ import annotations

import math

import numpy as np
import pytest

import mpr
from mpr.errors import RecipeError
from mpr.frames import PointCloud, PolarScan, rotate_sensor_data


def build(**settings):
    return mpr.get_registries().representations.build({"name": "cartesian_bev", **settings})


def test_hand_computed_cells() -> None:
    # 160 x 160 cells over 160 m: 1 m cells; row = floor(80 - x), col = floor(80 - y).
    pts = np.asarray(
        [
            [10.5, -20.5, 0.0],  # row 69, col 100
            [10.7, -20.2, 0.5],  # same cell
            [-79.5, 79.5, 0.0],  # row 159, col 0 (back left corner)
            [79.9, -79.9, 0.0],  # row 0, col 159 (front right corner)
            [80.0, 0.0, 0.0],  # on the edge: dropped
            [0.0, -80.5, 0.0],  # outside: dropped
            [70.0, 70.0, 0.0],  # 99 m away but inside the square: kept (row 10, col 10)
        ],
        dtype=np.float32,
    )
    image = build(rows=160, cols=160, normalization="cap", count_cap=2).render(PointCloud(pts))
    assert image.shape == (1, 160, 160)
    expected = np.zeros((160, 160), dtype=np.float32)
    expected[69, 100] = 1.0
    expected[159, 0] = expected[0, 159] = expected[10, 10] = 0.5
    np.testing.assert_array_equal(image[0], expected)


def test_reference_normalisation_and_filters() -> None:
    pts = np.asarray([[10.5, -20.5, 0.0]] * 4 + [[1.5, 1.5, -2.0], [2.5, 2.5, 0.0]], "f4")
    image = build(rows=160, cols=160, z_min=-1.0).render(PointCloud(pts))
    assert image[0, 69, 100] == 255 / 256
    assert image[0, 77, 77] == 64 / 256  # round(10 / 40 * 255) = round(63.75)
    assert image[0, 78, 78] == 0.0  # z = -2 below the band
    empty = build().render(PointCloud(np.zeros((0, 3), "f4")))
    assert empty.shape == (1, 200, 200) and not empty.any()


def test_rotation_is_honest_rerendering() -> None:
    rep = build(rows=160, cols=160)
    assert rep.rotation_step is None
    rng = np.random.default_rng(0)
    cloud = PointCloud(rng.uniform(-60, 60, size=(500, 3)).astype(np.float32))
    angle = math.radians(60)
    np.testing.assert_array_equal(
        rep.render_rotated(cloud, angle), rep.render(rotate_sensor_data(cloud, angle))
    )
    # A 90 degree turn sends a point ahead (+x) to the sensor's right (-y): same row band,
    # right half. No column shift of the original image reproduces that.
    ahead = PointCloud(np.asarray([[40.5, 0.5, 0.0]], "f4"))
    turned = rep.render_rotated(ahead, math.pi / 2)
    (row, col), = np.argwhere(turned[0])
    assert (row, col) == (79, 120)  # x' = 0.5 -> row floor(79.5); y' = -40.5 -> col 120
    original = rep.render(ahead)[0]
    assert not any(np.array_equal(np.roll(original, k, axis=-1), turned[0]) for k in range(160))


def test_rejects_polar_scans_and_bad_settings() -> None:
    with pytest.raises(RecipeError, match="cartesian_bev cannot render PolarScan"):
        build().render(PolarScan(np.zeros((4, 4), np.uint8), 0.5))
    with pytest.raises(RecipeError, match="cols"):
        build(cols=0)
    assert build(voxel_size=0.4).settings_key() != build().settings_key()
    assert build().settings_key()["kind"] == "cartesian_bev"
