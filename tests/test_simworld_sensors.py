"""simworld sensor simulators: ground rings, occlusion, radar velocities, radar fields."""

from __future__ import annotations

import math

import numpy as np
import pytest
from mpr_simworld import materials as mat
from mpr_simworld.lidar import nuscenes_lidar, ouster_lidar, simulate_lidar
from mpr_simworld.primitives import BUILDING, CROWN, POLE, Prisms
from mpr_simworld.radar_chip import NUSCENES_RADARS, ChipRadarModel, simulate_chip_radar
from mpr_simworld.radar_scan import ScanningRadarModel, simulate_scanning_radar
from mpr_simworld.raycast import AzimuthGrid, first_hits, intersect


def _wall(x: float, thickness: float = 0.5, height: float = 6.0, length: float = 400.0) -> Prisms:
    centre = np.array([[x + thickness / 2, 0.0]])
    return Prisms.boxes(centre, 0.0, thickness, length, 0.0, height, mat.CONCRETE, BUILDING)


@pytest.mark.parametrize("model", [nuscenes_lidar(360), ouster_lidar(256)])
def test_flat_ground_rings(model):
    h = 1.8
    model = type(model)(**{**model.__dict__, "range_noise": 0.0, "dropout": 0.0})
    scan = simulate_lidar(model, Prisms.empty(), (5.0, -3.0, h, 0.7), np.random.default_rng(0))
    for b, el in enumerate(model.elevations_deg):
        pts = scan.points[b][scan.valid[b]]
        expected = h / math.tan(math.radians(-el)) if el < 0 else math.inf
        if expected / math.cos(math.radians(el)) > model.max_range or el >= 0:
            assert len(pts) == 0, f"beam {b} ({el} deg) should see no ground"
            continue
        assert len(pts) == model.azimuth_steps
        np.testing.assert_allclose(np.hypot(pts[:, 0], pts[:, 1]), expected, rtol=1e-4)
        np.testing.assert_allclose(pts[:, 2], -h, atol=1e-4)


def test_no_lidar_return_behind_a_wall():
    scene = Prisms.concat([_wall(10.0), Prisms.cylinders(np.array([[20.0, 0.0]]), 1.0, 0.0, 3.0,
                                                         mat.METAL, POLE)])
    for model in (nuscenes_lidar(720), ouster_lidar(512)):
        scan = simulate_lidar(model, scene, (0.0, 0.0, 1.8, 0.0), np.random.default_rng(1))
        pts = scan.packed()
        ahead = pts[:, 0] > 0
        assert pts[ahead, 0].max() <= 10.0 + 5 * model.range_noise
        on_wall = np.abs(pts[:, 0] - 10.0) < 0.1
        assert on_wall.sum() > 100


def test_raycast_matches_analytic_box_and_cylinder():
    scene = Prisms.concat([
        Prisms.boxes(np.array([[10.0, 0.0]]), math.pi / 4, 2.0, 2.0, 0.0, 5.0, mat.CONCRETE,
                     BUILDING),
        Prisms.cylinders(np.array([[0.0, 15.0]]), 1.5, 0.0, 5.0, mat.METAL, POLE),
    ])  # fmt: skip
    grid = AzimuthGrid(0.0, 2 * math.pi / 4, 4)  # +x, +y, -x, -y
    hits = intersect(scene, np.array([0.0, 0.0, 1.0]), grid, np.array([0.0]), 100.0)
    s, prim, normal = first_hits(hits, (1, 4))
    assert s[0, 0] == pytest.approx(10.0 - math.sqrt(2.0))  # the diamond's near corner
    assert s[0, 1] == pytest.approx(13.5)  # cylinder front
    np.testing.assert_allclose(normal[0, 1], [0.0, -1.0, 0.0], atol=1e-9)
    assert prim[0, 2] == -1 and np.isinf(s[0, 2])


def test_radar_radial_velocity_matches_ego_motion_for_static_objects():
    rng = np.random.default_rng(2)
    xy = rng.uniform(-60, 60, (300, 2))
    xy = xy[np.hypot(xy[:, 0], xy[:, 1]) > 8]
    scene = Prisms.cylinders(xy, 0.3, 0.0, 5.0, mat.METAL, POLE)
    speed, yaw_rate, yaw = 10.0, 0.3, 0.4
    ego = np.array([1.0, 2.0])
    checked = 0
    for unit in NUSCENES_RADARS:
        det = simulate_chip_radar(ChipRadarModel(), unit, scene, ego, yaw, speed, yaw_rate, rng)
        real = det[det["pdh0"] == 1]  # clutter and ghosts carry pdh0 >= 2
        assert len(real) > 5
        c, s = math.cos(yaw), math.sin(yaw)
        offset = np.array([c * unit.x - s * unit.y, s * unit.x + c * unit.y])
        v_world = speed * np.array([c, s]) + yaw_rate * np.array([-offset[1], offset[0]])
        a = -(yaw + unit.yaw)
        v_sensor = np.array([math.cos(a) * v_world[0] - math.sin(a) * v_world[1],
                             math.sin(a) * v_world[0] + math.cos(a) * v_world[1]])  # fmt: skip
        u = np.stack([real["x"], real["y"]], 1).astype(np.float64)
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        v_r = -(u @ v_sensor)
        np.testing.assert_allclose(real["vx"], v_r * u[:, 0], atol=0.35)
        np.testing.assert_allclose(real["vy"], v_r * u[:, 1], atol=0.35)
        np.testing.assert_allclose(real["vx_comp"], 0.0, atol=0.3)
        np.testing.assert_allclose(real["vy_comp"], 0.0, atol=0.3)
        checked += len(real)
    assert checked > 50


def test_radar_fields_make_devkit_filters_meaningful():
    rng = np.random.default_rng(3)
    xy = rng.uniform(-60, 60, (200, 2))
    scene = Prisms.cylinders(xy[np.hypot(*xy.T) > 5], 0.3, 0.0, 5.0, mat.METAL, POLE)
    det = np.concatenate([
        simulate_chip_radar(ChipRadarModel(), u, scene, np.zeros(2), 0.0, 8.0, 0.0, rng)
        for u in NUSCENES_RADARS for _ in range(3)
    ])  # fmt: skip
    keep = (det["invalid_state"] == 0) & (det["dyn_prop"] <= 6) & (det["ambig_state"] == 3)
    assert 0.2 < keep.mean() < 0.95
    assert 10 <= len(det) / 15 <= 100  # tens of detections per sweep
    assert set(np.unique(det["is_quality_valid"])) == {1}
    assert (det["id"] >= 0).all()


def test_scanning_radar_sees_a_wall_through_foliage():
    model = ScanningRadarModel(range_bins=800, max_range=45.0)
    wall = _wall(30.0, length=20.0)
    crown = Prisms.cylinders(np.array([[15.0, 0.0]]), 2.0, 0.0, 8.0, mat.FOLIAGE, CROWN)
    rng = np.random.default_rng(4)
    bare = simulate_scanning_radar(model, wall, (0.0, 0.0, 1.97, 0.0), rng).astype(float)
    hidden = simulate_scanning_radar(model, Prisms.concat([wall, crown]), (0, 0, 1.97, 0.0),
                                     rng).astype(float)  # fmt: skip
    wall_bin = int(30.0 / model.range_resolution)
    crown_bin = int(13.0 / model.range_resolution)
    rows = np.r_[0:3, 397:400]  # straight ahead
    near = slice(wall_bin - 4, wall_bin + 5)
    noise = np.median(bare[rows, : wall_bin - 20])
    assert bare[rows, near].max() > noise + 100
    assert hidden[rows, near].max() > noise + 40  # partial penetration
    assert hidden[rows, near].mean() < bare[rows, near].mean()  # but weaker
    assert hidden[rows, crown_bin - 10 : crown_bin + 10].max() > noise + 40  # foliage echo
    # Rows look clockwise: a wall on the left (+y) shows up near row 300 (270 deg clockwise).
    left = simulate_scanning_radar(model, wall, (0.0, 0.0, 1.97, -math.pi / 2), rng)
    assert abs(int(np.argmax(left[:, near].max(1))) - 300) <= 2
