"""Boreas reader: radar/LiDAR decoding, calibration, poses, timestamps, sync, protocol."""

from __future__ import annotations

import inspect
import math
from functools import partial
from pathlib import Path

import numpy as np
import pytest
from fixtures import boreas_writer as bw
from fixtures import png_damage
from fixtures.navtech import encoder_counts, polar_bev_peak_cells
from mpr_boreas.dataset import Boreas

from mpr.errors import DatasetError, RegistryError
from mpr.frames import PointCloud, PolarScan

DB, SNOW, RAIN = "boreas-2020-12-18-13-44", "boreas-2021-01-26-11-22", "boreas-2021-04-29-15-55"
T_DB = 1_608_317_040_000_000  # us, 2020-12-18
T_SNOW = 1_611_678_120_000_000  # 2021-01-26
T_RAIN = 1_619_711_700_000_000  # 2021-04-29
N_AZ, N_BINS = 20, 40


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def radar_T_lidar() -> np.ndarray:
    """LiDAR (z-up) -> radar (z-down): a half turn about x after a yaw, plus an offset."""
    t = np.eye(4)
    t[:3, :3] = np.diag([1.0, -1.0, -1.0]) @ _rz(0.7)
    t[:3, 3] = (0.05, -0.02, 0.21)
    return t


def _power(k: int) -> np.ndarray:
    return ((np.arange(N_AZ * N_BINS).reshape(N_AZ, N_BINS) * 3 + k) % 256).astype(np.uint8)


def _encoder() -> np.ndarray:
    return encoder_counts(N_AZ)


def _lidar_points(k: int) -> np.ndarray:
    return np.array([[10.0 + k, 1.0, -1.5, 30.0, 5.0, -0.01], [-4.0, 7.0, 2.0, 60.0, 100.0, 0.02]])


def write_session(
    root: Path,
    session: str,
    xy: np.ndarray,
    t0_us: int,
    *,
    ns: bool = False,
    heading: float = 0.3,
    roll: float = math.pi,
) -> list[int]:
    """Radar at 4 Hz (one pose row each), LiDAR at 10 Hz; returns the radar stamps as named."""
    base = root / session
    scale = 1000 if ns else 1
    radar_us = [t0_us + 250_000 * i for i in range(len(xy))]
    names = [t * scale for t in radar_us]
    for k, t in enumerate(names):
        bw.radar_png(base / "radar" / f"{t}.png", _power(k), np.full(N_AZ, t), _encoder())
    lidar_us = np.arange(radar_us[0] - 30_000, radar_us[-1] + 100_000, 100_000)
    for k, t in enumerate(lidar_us):
        bw.lidar_bin(base / "lidar" / f"{t * scale}.bin", _lidar_points(k))
    n = len(xy)
    bw.pose_csv(
        base / "applanix" / "radar_poses.csv",
        names,
        xy[:, 0],
        xy[:, 1],
        np.full(n, heading),
        roll=roll,
    )
    bw.transform_txt(base / "calib" / "T_radar_lidar.txt", radar_T_lidar())
    return names


def line(n: int, step: float, y: float = 0.0) -> np.ndarray:
    return np.stack([np.arange(n) * step, np.full(n, y)], axis=1)


@pytest.fixture
def root(tmp_path: Path) -> Path:
    write_session(tmp_path, DB, line(5, 0.5), T_DB)
    write_session(tmp_path, SNOW, line(3, 0.5), T_SNOW)
    write_session(tmp_path, RAIN, line(3, 0.5), T_RAIN)
    return tmp_path


def test_registered_with_typed_defaults() -> None:
    from mpr import get_registries
    from mpr.registry import component_settings

    settings = component_settings(get_registries().datasets.get("boreas"))
    assert {"root", "split", "on_error", "query_radius", "greedy_distance"} <= set(settings)
    assert all(s.annotation is not inspect.Parameter.empty for s in settings.values())
    assert not any(s.required for s in settings.values())


def test_radar_decoded_with_date_resolution_and_offset(root: Path) -> None:
    ds = Boreas(root=str(root))
    assert ds.sensors == {"lidar": "points", "radar": "polar_scan"}
    radar = ds.load(f"{DB}/{T_DB + 250_000}").sensors["radar"]
    assert isinstance(radar, PolarScan)
    np.testing.assert_array_equal(radar.power, _power(1))
    assert radar.range_resolution == pytest.approx(0.0596)
    assert radar.range_offset == pytest.approx(-0.31)
    expected = np.mod(-(_encoder() * math.pi / 2800.0), 2 * math.pi)
    np.testing.assert_allclose(radar.azimuths, expected, atol=1e-12)
    assert radar.azimuths[N_AZ // 4] == pytest.approx(1.5 * math.pi)  # right = -pi/2


def test_resolution_after_upgrade_and_override(tmp_path: Path) -> None:
    late = "boreas-2021-10-15-12-35"
    write_session(tmp_path, DB, line(2, 1.0), T_DB)
    write_session(tmp_path, late, line(2, 1.0), 1_634_301_300_000_000)
    kw = dict(root=str(tmp_path), split="custom", database_session=DB, query_session=late)
    ds = Boreas(**kw)
    assert ds.load(f"{late}/1634301300000000").sensors["radar"].range_resolution == 0.04381
    assert ds.load(f"{DB}/{T_DB}").sensors["radar"].range_resolution == 0.0596
    fixed = Boreas(**kw, range_resolution=0.05)
    assert fixed.load(f"{late}/1634301300000000").sensors["radar"].range_resolution == 0.05


def test_lidar_moved_into_radar_frame_z_up(root: Path) -> None:
    frame = Boreas(root=str(root)).load(f"{DB}/{T_DB}")
    lidar = frame.sensors["lidar"]
    assert isinstance(lidar, PointCloud)
    assert lidar.fields == ("x", "y", "z", "intensity", "laser_id", "time")
    raw = _lidar_points(0)  # lidar at T_DB - 30 ms is nearest (the next is 70 ms after)
    t = radar_T_lidar()
    in_radar = raw[:, :3] @ t[:3, :3].T + t[:3, 3]
    np.testing.assert_allclose(lidar.points[:, :3], in_radar * [1, -1, -1], atol=1e-5)
    np.testing.assert_allclose(lidar.points[:, 3:], raw[:, 3:], atol=1e-6)
    # Relative to the LiDAR origin, a point turns by the calibration's 0.7 rad yaw (CCW, z-up).
    origin = t[:3, 3] * [1, -1, -1]
    d = lidar.points[0, :3] - origin
    assert math.atan2(d[1], d[0]) == pytest.approx(0.7 + math.atan2(1.0, 10.0), abs=1e-5)
    assert frame.sources[1].endswith(f"lidar/{T_DB - 30_000}.bin")


def _pyboreas_yaw(roll: float, pitch: float, heading: float) -> float:
    def rx(r):
        return np.array([[1, 0, 0], [0, np.cos(r), np.sin(r)], [0, -np.sin(r), np.cos(r)]])

    def ry(p):
        return np.array([[np.cos(p), 0, -np.sin(p)], [0, 1, 0], [np.sin(p), 0, np.cos(p)]])

    def rz(y):
        return np.array([[np.cos(y), np.sin(y), 0], [-np.sin(y), np.cos(y), 0], [0, 0, 1]])

    c = rx(roll) @ ry(pitch) @ rz(heading)
    return math.atan2(c[1, 0], c[0, 0])


@pytest.mark.parametrize(("roll", "pitch"), [(math.pi, 0.0), (0.0, 0.0), (3.1, 0.02)])
def test_pose_position_and_yaw(tmp_path: Path, roll: float, pitch: float) -> None:
    for s, t0 in ((DB, T_DB), (SNOW, T_SNOW)):
        write_session(tmp_path, s, line(3, 2.0, y=5.0), t0, heading=0.4, roll=roll)
    path = tmp_path / DB / "applanix" / "radar_poses.csv"
    stamps = [T_DB + 250_000 * i for i in range(3)]
    bw.pose_csv(path, stamps, [0.0, 2.0, 4.0], [5.0] * 3, [0.4] * 3, roll=roll, pitch=pitch)
    frame = Boreas(root=str(tmp_path)).load(f"{DB}/{T_DB + 250_000}")
    assert (frame.pose.x, frame.pose.y) == pytest.approx((2.0, 5.0))
    assert frame.pose.yaw == pytest.approx(_pyboreas_yaw(roll, pitch, 0.4))
    if roll == math.pi:
        assert frame.pose.yaw == pytest.approx(0.4)  # z-down frame: heading is the ENU yaw


def test_nanosecond_stamps(tmp_path: Path) -> None:
    names = write_session(tmp_path, DB, line(3, 1.0), T_DB, ns=True)
    write_session(tmp_path, SNOW, line(3, 1.0), T_SNOW)
    assert len(str(names[0])) == 19
    ds = Boreas(root=str(tmp_path))
    frame = ds.load(f"{DB}/{names[1]}")
    assert frame.timestamp == pytest.approx((T_DB + 250_000) * 1e-6)
    assert frame.pose.x == pytest.approx(1.0)
    assert frame.sources[1].endswith(f"{(T_DB + 270_000) * 1000}.bin")
    # GPSTime in us while the files are named in ns still matches.
    stamps = [T_DB + 250_000 * i for i in range(3)]
    bw.pose_csv(tmp_path / DB / "applanix" / "radar_poses.csv", stamps, [0, 1, 2], [0] * 3, [0] * 3)
    assert Boreas(root=str(tmp_path)).load(f"{DB}/{names[2]}").pose.x == pytest.approx(2.0)


def test_snow_and_rain_protocols(tmp_path: Path) -> None:
    # Database: 0.15 m steps -> greedy 0.2 m keeps 0, 0.3, 0.6, 0.9.
    write_session(tmp_path, DB, line(7, 0.15), T_DB)
    write_session(
        tmp_path, SNOW, np.array([[0.0, 0.0], [0.1, 0.0], [0.5, 8.0], [0.5, 9.5]]), T_SNOW
    )
    write_session(tmp_path, RAIN, line(3, 0.25, y=1.0), T_RAIN)
    snow = Boreas(root=str(tmp_path), split="snow").split()
    np.testing.assert_allclose([f.x for f in snow.database], [0.0, 0.3, 0.6, 0.9], atol=1e-6)
    # (0.1, 0) is within 0.2 m of the first query; (0.5, 9.5) is 9.5 m from the path.
    assert [(f.x, f.y) for f in snow.test_query] == [(0.0, 0.0), (0.5, 8.0)]
    assert snow.meta["query_session"] == SNOW and snow.meta["zero_shot"]
    assert snow.meta["paper_sizes"] == {"database": 3386, "test_query": 4327}
    rain = Boreas(root=str(tmp_path), split="rain").split()
    assert [f.session for f in rain.test_query] == [RAIN] * 3
    assert rain.train_query == [] and rain.val_query == []
    assert len({f.id for f in rain.all_frames()}) == 7


def test_bad_settings() -> None:
    with pytest.raises(RegistryError, match="valid: snow, rain, custom"):
        Boreas(split="fog")
    with pytest.raises(RegistryError, match="on_error"):
        Boreas(on_error="ignore")
    with pytest.raises(RegistryError, match="custom"):
        Boreas(split="custom", query_session="x")


def test_check_reports_layout(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="expected layout") as err:
        Boreas(root=str(tmp_path / "missing")).check()
    assert "calib/T_radar_lidar.txt" in str(err.value)
    write_session(tmp_path, DB, line(2, 1.0), T_DB)
    write_session(tmp_path, SNOW, line(2, 1.0), T_SNOW)
    (tmp_path / SNOW / "calib" / "T_radar_lidar.txt").unlink()
    with pytest.raises(DatasetError, match="missing file") as err:
        Boreas(root=str(tmp_path)).check()
    assert f"{SNOW}/calib/T_radar_lidar.txt" in str(err.value)


def test_lidar_sync_tolerance(root: Path) -> None:
    ds = Boreas(root=str(root), lidar_tolerance=0.02, on_error="skip")
    split = ds.split()
    # LiDAR at -30, 70, 170, 270, ... ms: radar at 0, 500, 1000 ms is 30 ms from it.
    unpaired = {f"{DB}/{T_DB + d}" for d in (0, 500_000, 1_000_000)}
    assert {f.id for f in split.database} == {f"{DB}/{T_DB + d}" for d in (250_000, 750_000)}
    skipped_db = {f"{DB}/{Path(s.item).stem}" for s in ds.skipped if DB in s.item}
    assert skipped_db == unpaired and len(ds.skipped) == 3 + 2  # + snow's 0 and 500 ms
    with pytest.raises(DatasetError, match="no lidar scan within 0.02 s") as err:
        Boreas(root=str(root), lidar_tolerance=0.02).split()
    assert f"{T_DB}.png" in str(err.value)


def test_no_pose_row(root: Path) -> None:
    path = root / SNOW / "applanix" / "radar_poses.csv"
    bw.pose_csv(path, [T_SNOW, T_SNOW + 250_000], [0.0, 1.0], [0.0, 0.0], [0.0, 0.0])
    with pytest.raises(DatasetError, match="no radar_poses.csv row within") as err:
        Boreas(root=str(root)).split()
    assert f"{SNOW}/radar/{T_SNOW + 500_000}.png" in str(err.value)
    ds = Boreas(root=str(root), on_error="skip")
    assert len(ds.split().test_query) == 2 and len(ds.skipped) == 1


def test_truncated_lidar_named(root: Path) -> None:
    path = root / DB / "lidar" / f"{T_DB - 30_000}.bin"
    path.write_bytes(path.read_bytes()[:-5])
    with pytest.raises(DatasetError, match="truncated") as err:
        Boreas(root=str(root)).split()
    assert str(path) in str(err.value)
    ds = Boreas(root=str(root), on_error="skip")
    assert f"{DB}/{T_DB}" not in {f.id for f in ds.split().database}
    assert ds.skipped[0].item == str(path)


def test_unreadable_radar_png_named(root: Path) -> None:
    path = root / DB / "radar" / f"{T_DB}.png"
    path.write_bytes(b"garbage, not a png")
    with pytest.raises(DatasetError, match="unreadable PNG") as err:
        Boreas(root=str(root)).load(f"{DB}/{T_DB}")
    assert str(path) in str(err.value)


def test_nan_points_named(root: Path) -> None:
    path = root / DB / "lidar" / f"{T_DB - 30_000}.bin"
    bad = _lidar_points(0)
    bad[1, 2] = np.inf
    bw.lidar_bin(path, bad)
    with pytest.raises(DatasetError, match="NaN/Inf") as err:
        Boreas(root=str(root)).load(f"{DB}/{T_DB}")
    assert str(path) in str(err.value)


def test_malformed_calib_and_poses_named(root: Path) -> None:
    calib = root / DB / "calib" / "T_radar_lidar.txt"
    calib.write_text("1 0 0\n0 1 0\n")
    with pytest.raises(DatasetError, match="16") as err:
        Boreas(root=str(root)).split()
    assert str(calib) in str(err.value)
    calib.write_text("2 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n")
    with pytest.raises(DatasetError, match="rigid"):
        Boreas(root=str(root)).split()
    bw.transform_txt(calib, radar_T_lidar())
    poses = root / DB / "applanix" / "radar_poses.csv"
    poses.write_text("GPSTime,easting,northing\n1,2,3\n")
    with pytest.raises(DatasetError, match="heading") as err:
        Boreas(root=str(root)).split()
    assert str(poses) in str(err.value)
    poses.write_text(bw.POSE_HEADER + "\n" + "abc,1,2,3,0,0,0,0,0,0,0,0,0\n")
    with pytest.raises(DatasetError, match="line 2") as err:
        Boreas(root=str(root)).split()
    assert str(poses) in str(err.value)


def test_odd_file_names_named(root: Path) -> None:
    odd = root / DB / "radar" / "12345.png"
    odd.write_bytes(b"")
    with pytest.raises(DatasetError, match="16-digit") as err:
        Boreas(root=str(root)).split()
    assert str(odd) in str(err.value)
    ds = Boreas(root=str(root), on_error="skip")
    assert len(ds.split().database) == 5 and ds.skipped[0].item == str(odd)


def test_radar_and_lidar_land_in_the_same_bev_cell(tmp_path: Path) -> None:
    """A target 41 m to the right seen by both sensors renders into one polar BEV cell."""
    write_session(tmp_path, DB, line(1, 1.0), T_DB)
    write_session(tmp_path, SNOW, line(1, 1.0), T_SNOW)
    # LiDAR (z-up, y left) -> radar (z-down, y right): no offset, no yaw.
    bw.transform_txt(tmp_path / DB / "calib" / "T_radar_lidar.txt", np.diag([1.0, -1, -1, 1]))
    power = np.zeros((400, 800), np.uint8)
    row = 100  # encoder 1400 = a quarter turn clockwise = to the right
    power[row, int(round((41.0 + 0.31) / 0.0596))] = 255
    bw.radar_png(
        tmp_path / DB / "radar" / f"{T_DB}.png", power, np.full(400, T_DB), np.arange(400) * 14
    )
    target = [[0.0, -41.0, 0.0, 1.0, 0.0, 0.0]]  # 41 m to the right in the z-up LiDAR frame
    bw.lidar_bin(tmp_path / DB / "lidar" / f"{T_DB - 30_000}.bin", np.array(target))
    frame = Boreas(root=str(tmp_path)).load(f"{DB}/{T_DB}")
    radar_cell, cell = polar_bev_peak_cells(frame)
    assert radar_cell == cell
    assert cell[0] == 25


def test_recipe_pipeline_renders_boreas_frames(root: Path, tmp_path: Path) -> None:
    from mpr import get_registries
    from mpr.data.pipeline import DataPipeline
    from mpr.recipe import load_recipe
    from mpr.validate import build_spec

    recipe = Path(__file__).parents[1] / "mpr" / "recipes" / "boreas" / "boreas.yaml"
    sets = [f"data.test.{label}.root={root}" for label in ("Bor-Snow", "Bor-Rain")]
    data = load_recipe(recipe, sets).data
    assert data["data"]["train"] is None
    spec = build_spec(data, get_registries())
    for label, session in (("Bor-Snow", SNOW), ("Bor-Rain", RAIN)):
        pipe = DataPipeline(spec, data["data"]["test"][label], cache_dir=tmp_path / "cache")
        assert {f.session for f in pipe.split.test_query} == {session}
        images = pipe.images(pipe.ids[:2])
        assert images["lidar"].shape == (2, 1, 200, 900)
        assert images["radar"].shape == (2, 1, 50, 225)


def test_header_check_finds_bad_png_while_indexing(root: Path) -> None:
    from PIL import Image

    path = root / DB / "radar" / f"{T_DB + 250_000}.png"
    Image.fromarray(np.zeros((4, 11), np.uint8), mode="L").save(path)
    assert len(Boreas(root=str(root)).split().database) == 5  # found at load only
    with pytest.raises(DatasetError, match="no range bins") as err:
        Boreas(root=str(root), check_headers=True).split()
    assert str(path) in str(err.value)
    ds = Boreas(root=str(root), check_headers=True, on_error="skip")
    assert len(ds.split().database) == 4 and [s.item for s in ds.skipped] == [str(path)]


DAMAGES = list(png_damage.CORRUPTIONS)


@pytest.mark.parametrize("damage", DAMAGES)
def test_corrupt_radar_png_content_named_at_load(root: Path, damage: str) -> None:
    path = root / DB / "radar" / f"{T_DB}.png"
    png_damage.assert_damage_named_at_load(
        partial(Boreas, root=str(root)), f"{DB}/{T_DB}", path, damage, "unreadable PNG"
    )


def test_sixteen_bit_radar_png_named(root: Path) -> None:
    path = root / DB / "radar" / f"{T_DB}.png"
    path.write_bytes(png_damage.sixteen_bit((N_AZ, N_BINS + 11)))
    with pytest.raises(DatasetError, match="8-bit grayscale") as err:
        Boreas(root=str(root)).load(f"{DB}/{T_DB}")
    assert str(path) in str(err.value)
