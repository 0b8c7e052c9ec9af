"""Oxford Radar RobotCar reader: radar/LiDAR decoding, extrinsics, poses, sync, protocol."""

from __future__ import annotations

import inspect
import math
from functools import partial
from pathlib import Path

import numpy as np
import pytest
from fixtures import oxford_writer as ow
from fixtures import png_damage
from fixtures.navtech import encoder_counts, polar_bev_peak_cells
from mpr_oxford.dataset import OxfordRadarRobotCar
from mpr_oxford.velodyne import read_velodyne_bin
from scipy.spatial.transform import Rotation

from mpr.errors import DatasetError, RegistryError
from mpr.frames import PointCloud, PolarScan

DB, QUERY = "2019-01-11-13-24-51", "2019-01-16-14-15-33"
T0 = 1_547_213_091_000_000  # us
RADAR_SDK = (-0.71813, 0.12, -0.54479, 0.0, 0.05, 0.0)
VELO_LEFT_SDK = (-0.60072, -0.34077, -0.26837, -0.0053948, -0.041998, -3.1337)
N_BINS = 30
N_AZ = 16


def _pose_matrix(xyzrpy: tuple[float, ...]) -> np.ndarray:
    """Independent SE(3): scipy's intrinsic Z-Y-X Euler angles equal Rz(yaw) Ry(pitch) Rx(roll)."""
    x, y, z, roll, pitch, yaw = xyzrpy
    out = np.eye(4)
    out[:3, :3] = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    out[:3, 3] = (x, y, z)
    return out


def _expected_in_radar_z_up(points_velo: np.ndarray, radar=RADAR_SDK, velo=VELO_LEFT_SDK):
    t = np.linalg.inv(_pose_matrix(radar)) @ _pose_matrix(velo)
    p = points_velo[:, :3] @ t[:3, :3].T + t[:3, 3]
    return p * np.array([1.0, -1.0, -1.0])


def _power(k: int) -> np.ndarray:
    return ((np.arange(N_AZ * N_BINS).reshape(N_AZ, N_BINS) + 7 * k) % 251).astype(np.uint8)


def _encoder() -> np.ndarray:
    return encoder_counts(N_AZ)


def write_session(
    root: Path,
    session: str,
    xy: np.ndarray,
    *,
    t0: int = T0,
    lidar_offset_us: int = 10_000,
    lidar_format: str = "bin",
    ins_yaw: float = math.pi / 2,
) -> list[int]:
    """One radar scan per row of ``xy`` (4 Hz), a LiDAR scan 10 ms after each, INS at 50 Hz
    along the same path. Returns the radar stamps."""
    base = root / session
    stamps = [t0 + 250_000 * i for i in range(len(xy))]
    for k, t in enumerate(stamps):
        ow.radar_png(
            base / "radar" / f"{t}.png",
            _power(k),
            np.full(N_AZ, t, dtype=np.int64) + np.arange(N_AZ) * 100,
            _encoder(),
        )
        lt = t + lidar_offset_us
        if lidar_format == "bin":
            pts = np.array([[1.0 + k, 2.0, 0.5, 10.0], [-3.0, 4.0, 1.5, 20.0]], dtype=np.float32)
            ow.velodyne_bin(base / "velodyne_left" / f"{lt}.bin", pts)
        else:
            ranges = np.zeros((32, 4))
            ranges[0] = [5.0, 0.5, 12.0, 3.0]
            ow.velodyne_raw_png(
                base / "velodyne_left" / f"{lt}.png",
                ranges,
                np.full((32, 4), 9),
                np.array([0.0, 0.5, 1.0, 2.0]),
            )
    ow.timestamps_file(base / "radar.timestamps", stamps)
    # INS at 50 Hz from 1 s before to 1 s after, interpolating the radar path linearly.
    ins_t = np.arange(stamps[0] - 1_000_000, stamps[-1] + 1_000_001, 20_000)
    east = np.interp(ins_t, stamps, xy[:, 0])
    north = np.interp(ins_t, stamps, xy[:, 1])
    ow.ins_csv(base / "gps" / "ins.csv", ins_t, north, east, np.full(len(ins_t), ins_yaw))
    return stamps


def line(n: int, step: float, y: float = 0.0) -> np.ndarray:
    return np.stack([np.arange(n) * step, np.full(n, y)], axis=1)


@pytest.fixture
def root(tmp_path: Path) -> Path:
    write_session(tmp_path, DB, line(6, 0.15))
    write_session(tmp_path, QUERY, line(4, 0.3), t0=T0 + 5 * 86_400_000_000)
    return tmp_path


def test_registered_and_settings_typed() -> None:
    from mpr import get_registries
    from mpr.registry import component_settings

    reg = get_registries()
    assert "oxford" in reg.datasets
    settings = component_settings(reg.datasets.get("oxford"))
    assert {"root", "split", "on_error", "query_radius", "greedy_distance"} <= set(settings)
    assert all(s.annotation is not inspect.Parameter.empty for s in settings.values())
    assert all(not s.required for s in settings.values())


def test_radar_metadata_stripped_and_azimuths_converted(root: Path) -> None:
    ds = OxfordRadarRobotCar(root=str(root))
    frame = ds.load(f"{DB}/{T0}")
    radar = frame.sensors["radar"]
    assert isinstance(radar, PolarScan)
    assert radar.power.shape == (N_AZ, N_BINS)
    np.testing.assert_array_equal(radar.power, _power(0))
    assert radar.range_resolution == pytest.approx(0.0432)
    enc_angle = _encoder() / 5600.0 * 2 * math.pi
    np.testing.assert_allclose(radar.azimuths, np.mod(-enc_angle, 2 * math.pi), atol=1e-12)
    # A quarter-turn of the encoder (clockwise, towards the right) is -pi/2 = 3 pi / 2 here.
    assert radar.azimuths[N_AZ // 4] == pytest.approx(1.5 * math.pi)
    assert frame.timestamp == pytest.approx(T0 * 1e-6)
    assert ds.sensors == {"lidar": "points", "radar": "polar_scan"}


def test_invalid_rows_dropped_zeroed_or_kept(tmp_path: Path) -> None:
    write_session(tmp_path, DB, line(2, 1.0))
    write_session(tmp_path, QUERY, line(2, 1.0), t0=T0 + 10**9)
    valid = np.full(N_AZ, 255, np.uint8)
    valid[[3, 7]] = 0
    path = tmp_path / DB / "radar" / f"{T0}.png"
    ow.radar_png(path, _power(0), np.full(N_AZ, T0), _encoder(), valid)
    dropped = OxfordRadarRobotCar(root=str(tmp_path)).load(f"{DB}/{T0}").sensors["radar"]
    keep = valid == 255
    np.testing.assert_array_equal(dropped.power, _power(0)[keep])
    expected_az = np.mod(-(_encoder() / 5600.0) * 2 * math.pi, 2 * math.pi)[keep]
    np.testing.assert_allclose(dropped.azimuths, expected_az)
    zeroed = OxfordRadarRobotCar(root=str(tmp_path), invalid_rows="zero").load(f"{DB}/{T0}")
    assert zeroed.sensors["radar"].power.shape == (N_AZ, N_BINS)
    assert not zeroed.sensors["radar"].power[[3, 7]].any()
    kept = OxfordRadarRobotCar(root=str(tmp_path), invalid_rows="keep").load(f"{DB}/{T0}")
    np.testing.assert_array_equal(kept.sensors["radar"].power, _power(0))


def test_azimuth_flip_setting(root: Path) -> None:
    ds = OxfordRadarRobotCar(root=str(root), azimuth_clockwise=False)
    az = ds.load(f"{DB}/{T0}").sensors["radar"].azimuths
    np.testing.assert_allclose(az, _encoder() / 5600.0 * 2 * math.pi)


def test_lidar_bin_moved_into_radar_frame_z_up(root: Path) -> None:
    frame = OxfordRadarRobotCar(root=str(root)).load(f"{DB}/{T0 + 250_000}")
    lidar = frame.sensors["lidar"]
    assert isinstance(lidar, PointCloud)
    assert lidar.fields == ("x", "y", "z", "intensity")
    velo = np.array([[2.0, 2.0, 0.5, 10.0], [-3.0, 4.0, 1.5, 20.0]])
    np.testing.assert_allclose(lidar.points[:, :3], _expected_in_radar_z_up(velo), atol=1e-5)
    np.testing.assert_array_equal(lidar.column("intensity"), [10.0, 20.0])
    assert frame.sources[1].endswith(f"velodyne_left/{T0 + 250_000 + 10_000}.bin")


def test_spec_extrinsics_values() -> None:
    # The LiDAR origin lands at ~(0.103, -0.461, 0.282) in the z-down radar frame.
    origin = _expected_in_radar_z_up(np.zeros((1, 3)))[0]
    np.testing.assert_allclose(origin, [0.103, 0.461, -0.282], atol=2e-3)
    from mpr_oxford.extrinsics import radar_from_lidar

    from mpr.data.radar_sessions import to_radar_z_up

    t = radar_from_lidar(RADAR_SDK, VELO_LEFT_SDK)
    assert t[0, 0] == pytest.approx(-1.0, abs=1e-3)  # half turn about z
    got = to_radar_z_up(np.array([[1.0, 0.0, 0.0]]), t)[0]
    np.testing.assert_allclose(got, _expected_in_radar_z_up(np.array([[1.0, 0.0, 0.0]]))[0])


def test_extrinsics_overridden_by_root_file(root: Path) -> None:
    ow.extrinsics_txt(root / "extrinsics" / "velodyne_left.txt", (0, 0, 0, 0, 0, 0))
    ow.extrinsics_txt(root / "extrinsics" / "radar.txt", (0, 0, 0, 0, 0, 0))
    ds = OxfordRadarRobotCar(root=str(root))
    pts = ds.load(f"{DB}/{T0}").sensors["lidar"].points
    np.testing.assert_allclose(pts[:, :3], [[1.0, -2.0, -0.5], [-3.0, -4.0, -1.5]], atol=1e-6)
    assert "extrinsics/radar.txt" in ds.split().meta["extrinsics"][DB]


def test_raw_velodyne_png(tmp_path: Path) -> None:
    write_session(tmp_path, DB, line(2, 1.0), lidar_format="png")
    write_session(tmp_path, QUERY, line(2, 1.0), t0=T0 + 10**9, lidar_format="png")
    ow.extrinsics_txt(tmp_path / "extrinsics" / "velodyne_left.txt", (0, 0, 0, 0, 0, 0))
    ow.extrinsics_txt(tmp_path / "extrinsics" / "radar.txt", (0, 0, 0, 0, 0, 0))
    pts = OxfordRadarRobotCar(root=str(tmp_path)).load(f"{DB}/{T0}").sensors["lidar"].points
    # laser 0 (elevation -0.1862 rad); the 0.5 m return is below the 1 m minimum range.
    r = np.array([5.0, 12.0, 3.0])
    a = np.array([0.0, 1.0, 2.0])
    e = -0.1862
    x = np.sin(a) * r * np.cos(e)
    y = -np.cos(a) * r * np.cos(e)
    z = r * np.sin(e) - 0.090805
    expected = np.stack([x, -y, -z], axis=1)  # z-down sensor frame -> z-up
    assert len(pts) == 3
    np.testing.assert_allclose(pts[:, :3], expected, atol=2e-3)
    np.testing.assert_array_equal(pts[:, 3], 9.0)


def test_poses_interpolated_and_yaw_converted(root: Path) -> None:
    ds = OxfordRadarRobotCar(root=str(root))
    frame = ds.load(f"{DB}/{T0 + 2 * 250_000}")
    assert frame.pose.x == pytest.approx(0.30, abs=1e-6)
    assert frame.pose.y == pytest.approx(0.0, abs=1e-6)
    assert frame.pose.yaw == pytest.approx(0.0, abs=1e-9)  # NED heading east = ENU yaw 0


def test_gps_pose_source_heading_from_travel(tmp_path: Path) -> None:
    write_session(tmp_path, DB, line(3, 1.0))
    write_session(tmp_path, QUERY, line(3, 1.0), t0=T0 + 10**9)
    for s, t0 in ((DB, T0), (QUERY, T0 + 10**9)):
        ts = np.arange(t0 - 10**6, t0 + 3 * 10**6, 100_000)
        north = (ts - t0) * 1e-6 * 2.0  # driving north
        ow.gps_csv(tmp_path / s / "gps" / "gps.csv", ts, north, np.zeros(len(ts)))
    frame = OxfordRadarRobotCar(root=str(tmp_path), pose_source="gps").load(f"{DB}/{T0}")
    assert frame.pose.y == pytest.approx(0.0, abs=1e-6)
    assert frame.pose.yaw == pytest.approx(math.pi / 2)


def test_split_protocol_greedy_and_radius(tmp_path: Path) -> None:
    # Database: 9 frames 0.15 m apart -> greedy 0.2 m keeps 0, 0.3, 0.6, 0.9, 1.2.
    write_session(tmp_path, DB, line(9, 0.15))
    # Queries: 0.1 m apart along the db path (greedy keeps 0, 0.3, 0.6), then 3 far away.
    q = np.concatenate([line(7, 0.1), np.array([[0.0, 20.0], [0.3, 20.0], [60.0, 60.0]])])
    write_session(tmp_path, QUERY, q, t0=T0 + 10**9)
    split = OxfordRadarRobotCar(root=str(tmp_path)).split()
    np.testing.assert_allclose([f.x for f in split.database], [0.0, 0.3, 0.6, 0.9, 1.2], atol=1e-6)
    assert {f.session for f in split.database} == {DB}
    np.testing.assert_allclose([f.x for f in split.test_query], [0.0, 0.3, 0.6], atol=1e-6)
    assert all(f.session == QUERY for f in split.test_query)
    assert split.train_query == [] and split.val_query == []
    assert split.meta["zero_shot"] and split.meta["queries_without_database_neighbour"] == 3
    assert split.meta["database_session"] == DB and split.meta["query_session"] == QUERY
    ids = [f.id for f in split.all_frames()]
    assert len(ids) == len(set(ids)) and ids[0] == f"{DB}/{T0}"


def test_query_radius_and_sessions_are_settings(tmp_path: Path) -> None:
    write_session(tmp_path, "clear", line(3, 1.0))
    write_session(tmp_path, "wet", line(3, 1.0, y=5.0), t0=T0 + 10**9)
    kw = dict(root=str(tmp_path), split="custom", database_session="clear", query_session="wet")
    assert len(OxfordRadarRobotCar(**kw).split().test_query) == 3
    assert len(OxfordRadarRobotCar(**kw, query_radius=4.0).split().test_query) == 0
    with pytest.raises(RegistryError, match="custom"):
        OxfordRadarRobotCar(root=str(tmp_path), split="custom")
    with pytest.raises(RegistryError, match="valid: rain"):
        OxfordRadarRobotCar(root=str(tmp_path), split="snow")


def test_check_reports_layout(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="expected layout") as err:
        OxfordRadarRobotCar(root=str(tmp_path / "nope")).check()
    assert "radar/<us>.png" in str(err.value)
    write_session(tmp_path, DB, line(2, 1.0))
    with pytest.raises(DatasetError) as err:
        OxfordRadarRobotCar(root=str(tmp_path)).check()
    assert QUERY in str(err.value) and DB in str(err.value)


def test_lidar_out_of_tolerance_raises_or_skips(root: Path) -> None:
    bad = root / DB / "velodyne_left" / f"{T0 + 10_000}.bin"
    bad.unlink()
    with pytest.raises(DatasetError, match="no velodyne_left scan within") as err:
        OxfordRadarRobotCar(root=str(root)).split()
    assert f"{T0}.png" in str(err.value)
    ds = OxfordRadarRobotCar(root=str(root), on_error="skip")
    split = ds.split()
    assert f"{DB}/{T0}" not in {f.id for f in split.database}
    assert len(ds.skipped) == 1 and ds.skipped[0].item.endswith(f"{T0}.png")
    # A looser tolerance pairs it with the next scan (260 ms later).
    ok = OxfordRadarRobotCar(root=str(root), lidar_tolerance=0.3)
    assert ok.load(f"{DB}/{T0}").sources[1].endswith(f"{T0 + 260_000}.bin")


def test_no_pose_within_tolerance(root: Path) -> None:
    ts = np.array([T0 + 10**8, T0 + 10**8 + 20_000])
    ow.ins_csv(root / DB / "gps" / "ins.csv", ts, np.zeros(2), np.zeros(2), np.zeros(2))
    with pytest.raises(DatasetError, match="no pose within") as err:
        OxfordRadarRobotCar(root=str(root)).split()
    assert f"{DB}/radar/{T0}.png" in str(err.value)
    ds = OxfordRadarRobotCar(root=str(root), on_error="skip")
    assert ds.split().database == [] and len(ds.skipped) == 6


def test_truncated_bin_named(root: Path) -> None:
    path = root / DB / "velodyne_left" / f"{T0 + 10_000}.bin"
    path.write_bytes(path.read_bytes()[:-3])
    with pytest.raises(DatasetError, match="truncated") as err:
        OxfordRadarRobotCar(root=str(root)).split()
    assert str(path) in str(err.value)
    ds = OxfordRadarRobotCar(root=str(root), on_error="skip")
    assert len(ds.split().database) == 3  # 0.15, 0.45, 0.75 of the 5 frames left
    assert ds.skipped[0].item == str(path)


def test_unreadable_png_named(root: Path) -> None:
    path = root / DB / "radar" / f"{T0}.png"
    path.write_bytes(b"\x89PNG not really")
    ds = OxfordRadarRobotCar(root=str(root), on_error="skip")
    with pytest.raises(DatasetError, match="unreadable PNG") as err:
        ds.load(f"{DB}/{T0}")
    assert str(path) in str(err.value)
    assert ds.skipped[-1].item == str(path)


def test_narrow_radar_png_named(root: Path) -> None:
    from PIL import Image

    path = root / DB / "radar" / f"{T0}.png"
    Image.fromarray(np.zeros((4, 11), np.uint8), mode="L").save(path)
    with pytest.raises(DatasetError, match="no range bins") as err:
        OxfordRadarRobotCar(root=str(root)).load(f"{DB}/{T0}")
    assert str(path) in str(err.value)


def test_nan_points_named(root: Path) -> None:
    path = root / DB / "velodyne_left" / f"{T0 + 10_000}.bin"
    ow.velodyne_bin(path, np.array([[1.0, np.nan, 0.0, 1.0], [1.0, 1.0, 1.0, 1.0]]))
    with pytest.raises(DatasetError, match="NaN/Inf") as err:
        OxfordRadarRobotCar(root=str(root)).load(f"{DB}/{T0}")
    assert str(path) in str(err.value)


def test_malformed_ins_named(root: Path) -> None:
    path = root / DB / "gps" / "ins.csv"
    path.write_text("timestamp,northing,easting\n1,2,3\n")
    with pytest.raises(DatasetError, match="yaw") as err:
        OxfordRadarRobotCar(root=str(root)).split()
    assert str(path) in str(err.value)
    path.write_text(ow.INS_HEADER + "\n12,INS,1,2,3,oops,5,6,30U,0,0,0,0,0,0\n")
    with pytest.raises(DatasetError, match="malformed") as err:
        OxfordRadarRobotCar(root=str(root)).split()
    assert str(path) in str(err.value)


def test_unknown_frame_id(root: Path) -> None:
    with pytest.raises(DatasetError, match="unknown frame id"):
        OxfordRadarRobotCar(root=str(root)).load("2019/123")


def test_radar_and_lidar_land_in_the_same_bev_cell(tmp_path: Path) -> None:
    """A target 41 m to the right seen by both sensors renders into one polar BEV cell."""
    write_session(tmp_path, DB, line(1, 1.0))
    write_session(tmp_path, QUERY, line(1, 1.0), t0=T0 + 10**9)
    for name in ("radar", "velodyne_left"):
        ow.extrinsics_txt(tmp_path / "extrinsics" / f"{name}.txt", (0, 0, 0, 0, 0, 0))
    power = np.zeros((400, 1100), np.uint8)
    row = 100  # encoder 1400 of 5600: a quarter turn clockwise = to the right
    power[row, int(round((41.0 - 0.0216) / 0.0432))] = 255
    encoder = np.arange(400) * 14
    ow.radar_png(tmp_path / DB / "radar" / f"{T0}.png", power, np.full(400, T0), encoder)
    # In the z-down SDK frame (y to the right), 41 m to the right is +y.
    ow.velodyne_bin(tmp_path / DB / "velodyne_left" / f"{T0 + 10_000}.bin", [[0, 41.0, 0, 1]])
    frame = OxfordRadarRobotCar(root=str(tmp_path)).load(f"{DB}/{T0}")
    radar_cell, cell = polar_bev_peak_cells(frame)
    assert radar_cell == cell
    assert cell[0] == 25  # 41 m of 80 m over 50 rows (1.6 m each)


def test_recipe_pipeline_renders_oxford_frames(root: Path, tmp_path: Path) -> None:
    from mpr import get_registries
    from mpr.data.pipeline import DataPipeline
    from mpr.recipe import load_recipe
    from mpr.validate import build_spec

    recipe = Path(__file__).parents[1] / "mpr/recipes/oxford/radar_robotcar.yaml"
    data = load_recipe(recipe, [f"data.test.Oxford-Rain.root={root}"]).data
    assert data["data"]["train"] is None
    spec = build_spec(data, get_registries())
    pipe = DataPipeline(spec, data["data"]["test"]["Oxford-Rain"], cache_dir=tmp_path / "cache")
    assert pipe.split.meta["database_session"] == DB
    images = pipe.images(pipe.ids[:2])
    assert images["lidar"].shape == (2, 1, 200, 900)
    assert images["radar"].shape == (2, 1, 50, 225)
    assert images["radar"].max() > 0


def test_header_check_finds_bad_png_while_indexing(root: Path) -> None:
    path = root / DB / "radar" / f"{T0}.png"
    path.write_bytes(b"not a png at all")
    assert OxfordRadarRobotCar(root=str(root)).split().database[0].id == f"{DB}/{T0}"  # unchecked
    with pytest.raises(DatasetError, match="unreadable PNG") as err:
        OxfordRadarRobotCar(root=str(root), check_headers=True).split()
    assert str(path) in str(err.value)
    ds = OxfordRadarRobotCar(root=str(root), check_headers=True, on_error="skip")
    assert f"{DB}/{T0}" not in {f.id for f in ds.split().database}
    assert [s.item for s in ds.skipped] == [str(path)]


DAMAGES = list(png_damage.CORRUPTIONS)


@pytest.mark.parametrize("damage", DAMAGES)
def test_corrupt_radar_png_content_named_at_load(root: Path, damage: str) -> None:
    path = root / DB / "radar" / f"{T0}.png"
    png_damage.assert_damage_named_at_load(
        partial(OxfordRadarRobotCar, root=str(root)), f"{DB}/{T0}", path, damage, "unreadable PNG"
    )


@pytest.mark.parametrize("damage", DAMAGES)
def test_corrupt_raw_velodyne_png_named_at_load(tmp_path: Path, damage: str) -> None:
    write_session(tmp_path, DB, line(2, 1.0), lidar_format="png")
    write_session(tmp_path, QUERY, line(2, 1.0), t0=T0 + 10**9, lidar_format="png")
    path = tmp_path / DB / "velodyne_left" / f"{T0 + 10_000}.png"
    path.write_bytes(png_damage.CORRUPTIONS[damage](path.read_bytes()))
    with pytest.raises(DatasetError, match="unreadable PNG") as err:
        OxfordRadarRobotCar(root=str(tmp_path)).load(f"{DB}/{T0}")
    assert str(path) in str(err.value)


@pytest.mark.parametrize("cut", [4, 8, 12, 20])
def test_velodyne_bin_must_hold_whole_planar_points(root: Path, cut: int) -> None:
    # the SDK reshapes the float32 values to 4 rows (x.., y.., z.., intensity..): a file that is
    # not a whole number of 16-byte points has no such layout
    path = root / DB / "velodyne_left" / f"{T0 + 10_000}.bin"
    size = len(path.read_bytes())
    path.write_bytes(path.read_bytes()[:-cut])
    assert (size - cut) % 16 and (size - cut) % 4 == 0
    with pytest.raises(DatasetError, match=f"{size - cut} bytes is not a positive multiple of 16"):
        read_velodyne_bin(path)
    with pytest.raises(DatasetError, match="multiple of 16") as err:
        OxfordRadarRobotCar(root=str(root)).split()
    assert str(path) in str(err.value)


def test_unreadable_velodyne_bin_named(root: Path) -> None:
    path = root / DB / "velodyne_left" / f"{T0 + 10_000}.bin"
    path.unlink()
    path.mkdir()  # a folder where the scan should be
    with pytest.raises(DatasetError, match="cannot read Velodyne scan") as err:
        read_velodyne_bin(path)
    assert str(path) in str(err.value)
    path.rmdir()
    path.write_bytes(b"")
    with pytest.raises(DatasetError, match="empty file"):
        read_velodyne_bin(path)
