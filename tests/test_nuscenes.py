"""nuScenes reader: fixture datasets written in the real formats, read back and checked."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from fixtures.nuscenes_writer import (
    MOUNTS,
    RADAR_CHANNELS,
    NuScenesWriter,
    radar_pcd_bytes,
    radar_records,
    write_lidar_bin,
    write_radar_pcd,
)
from mpr_nuscenes.dataset import NuScenesDataset
from mpr_nuscenes.files import read_radar_pcd

import mpr
from mpr.errors import DatasetError

T0 = 1_533_000_000.0


def rz(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def pose(t: float) -> tuple[float, float, float]:
    """A curving drive: 8 m/s, turning at 0.1 rad/s."""
    dt = t - T0
    return (100.0 + 8.0 * dt, 50.0 + 0.5 * dt * dt, 0.3 + 0.1 * dt)


class Scene:
    """One scene of 4 keyframes; remembers every radar record it wrote."""

    def __init__(self, root: Path, version: str = "v1.0-mini", location: str = "boston-seaport"):
        self.rng = np.random.default_rng(0)
        self.lidar_points: list[np.ndarray] = []
        self.radar_written: dict[int, tuple[str, float, np.ndarray]] = {}
        self.writer = NuScenesWriter(root, version)
        self.times = [T0 + 0.5 * i for i in range(4)]
        self.tokens = self.writer.add_scene(
            "scene-0001", location, self.times, pose, self.lidar, self.radar, radar_sweeps=2
        )
        self.writer.write()

    def lidar(self, i: int) -> np.ndarray:
        pts = np.zeros((50, 5), dtype=np.float32)
        pts[:, :3] = self.rng.uniform(-40, 40, (50, 3))
        pts[:3, :2] = [[0.5, -0.5], [0.9, 0.2], [-0.3, 0.99]]  # |x| < 1 and |y| < 1: dropped
        pts[:, 3] = self.rng.uniform(0, 255, 50)
        pts[:, 4] = np.arange(50) % 32
        self.lidar_points.append(pts)
        return pts

    def radar(self, channel: str, t: float) -> np.ndarray:
        marker = len(self.radar_written)
        rec = radar_records(
            5,
            x=[10.0, 20.0, 30.0, 40.0, 50.0],
            y=[1.0, -2.0, 3.0, 0.0, 0.0],
            z=[0.2, 0.0, 0.0, 0.0, 0.0],
            rcs=[marker, -1, -1, -1, -1],
            vx=[1.0, 0, 0, 0, 0],
            vy=[2.0, 0, 0, 0, 0],
            vx_comp=[0.5, 0, 0, 0, 0],
            vy_comp=[-0.25, 0, 0, 0, 0],
            dyn_prop=[1, 7, 0, 0, 2],  # record 1: dyn_prop 7 is filtered
            invalid_state=[0, 0, 1, 0, 0],  # record 2 filtered
            ambig_state=[3, 3, 3, 2, 3],  # record 3 filtered
        )
        if channel == "RADAR_FRONT":  # record 4 lands on the LiDAR origin: removed as close
            t_l, yaw_l = MOUNTS["LIDAR_TOP"]
            t_r, yaw_r = MOUNTS["RADAR_FRONT"]
            p = rz(-yaw_r) @ (np.array(t_l) - np.array(t_r))
            rec["x"][4], rec["y"][4], rec["z"][4] = p
        self.radar_written[marker] = (channel, t, rec[0])
        return rec


def expected_in_lidar(channel: str, t_sweep: float, t_ref: float, p: np.ndarray) -> np.ndarray:
    """Radar point at t_sweep -> LIDAR_TOP frame at t_ref, by hand."""
    t_r, yaw_r = MOUNTS[channel]
    t_l, yaw_l = MOUNTS["LIDAR_TOP"]
    xs, ys, yaws = pose(t_sweep)
    xr, yr, yawr = pose(t_ref)
    world = rz(yaws) @ (rz(yaw_r) @ p + np.array(t_r)) + np.array([xs, ys, 0.0])
    ego_ref = rz(-yawr) @ (world - np.array([xr, yr, 0.0]))
    return rz(-yaw_l) @ (ego_ref - np.array(t_l))


@pytest.fixture
def scene(tmp_path: Path) -> Scene:
    return Scene(tmp_path)


def make(root: Path, **kw) -> NuScenesDataset:
    return NuScenesDataset(root=str(root), versions=["v1.0-mini"], **kw)


def test_registered_and_built_from_a_config(scene: Scene, tmp_path: Path) -> None:
    ds = mpr.get_registries().datasets.build(
        {"name": "nuscenes", "root": str(tmp_path), "versions": ["v1.0-mini"]}
    )
    assert isinstance(ds, NuScenesDataset)
    assert ds.sensors == {"lidar": "points", "radar": "points"}


def test_lidar_points_pose_and_timestamp(scene: Scene, tmp_path: Path) -> None:
    ds = make(tmp_path)
    frame = ds.load(scene.tokens[1])
    lidar = frame.sensors["lidar"]
    assert lidar.fields == ("x", "y", "z", "intensity", "ring")
    assert len(lidar) == 47  # three close points dropped
    np.testing.assert_allclose(lidar.points, scene.lidar_points[1][3:], rtol=0, atol=0)
    x, y, yaw = pose(scene.times[1])
    assert frame.pose.x == pytest.approx(x)
    assert frame.pose.y == pytest.approx(y)
    assert frame.pose.yaw == pytest.approx(yaw)
    assert frame.timestamp == pytest.approx(scene.times[1])
    assert frame.id == scene.tokens[1]
    assert any(s.endswith(".pcd.bin") for s in frame.sources)


@pytest.mark.parametrize("sweeps", [1, 3, 7])
def test_radar_sweeps_filters_and_motion_compensation(
    scene: Scene, tmp_path: Path, sweeps: int
) -> None:
    ds = make(tmp_path, radar_sweeps=sweeps)
    k = 2
    frame = ds.load(scene.tokens[k])
    radar = frame.sensors["radar"]
    for name in ("x", "y", "z", "rcs", "vx_comp", "vy_comp", "dyn_prop", "time_lag", "channel"):
        assert name in radar.fields
    # each channel's chain up to keyframe k holds 3 (k + 1) records; one valid point each
    per_channel = min(sweeps, 3 * (k + 1))
    markers = radar.column("rcs")
    t_ref = scene.times[k]
    # records 0 and 4 pass the filters; FRONT's record 4 sits on the LiDAR origin at its own
    # time, so it is removed as close only while the car has moved less than 1 m since
    front_times = sorted(
        (t for ch, t, _ in scene.radar_written.values() if ch == "RADAR_FRONT" and t <= t_ref),
        reverse=True,
    )[:sweeps]
    t_l = np.array(MOUNTS["LIDAR_TOP"][0])
    p4 = rz(-MOUNTS["RADAR_FRONT"][1]) @ (t_l - np.array(MOUNTS["RADAR_FRONT"][0]))
    close = [
        (np.abs(expected_in_lidar("RADAR_FRONT", t, t_ref, p4)[:2]) < 1.0).all()
        for t in front_times
    ]
    assert 0 < sum(close) <= len(close)
    assert len(radar) == 5 * per_channel * 2 - sum(close)
    assert (radar.column("dyn_prop") != 7).all()
    checked = 0
    for row in radar.points[markers >= 0]:
        channel, t_sweep, rec = scene.radar_written[int(row[radar.fields.index("rcs")])]
        p = np.array([rec["x"], rec["y"], rec["z"]], dtype=np.float64)
        np.testing.assert_allclose(
            row[:3], expected_in_lidar(channel, t_sweep, t_ref, p), atol=2e-3
        )
        yaw_total = MOUNTS[channel][1] + pose(t_sweep)[2] - pose(t_ref)[2] - MOUNTS["LIDAR_TOP"][1]
        v = rz(yaw_total) @ np.array([0.5, -0.25, 0.0])
        assert row[radar.fields.index("vx_comp")] == pytest.approx(v[0], abs=1e-4)
        assert row[radar.fields.index("vy_comp")] == pytest.approx(v[1], abs=1e-4)
        assert row[radar.fields.index("time_lag")] == pytest.approx(t_ref - t_sweep, abs=1e-5)
        assert RADAR_CHANNELS[int(row[radar.fields.index("channel")])] == channel
        checked += 1
    assert checked == 5 * per_channel
    assert len([s for s in frame.sources if s.endswith(".pcd")]) == 5 * per_channel


def test_radar_filters_are_settings(scene: Scene, tmp_path: Path) -> None:
    ds = make(tmp_path, radar_sweeps=1, dynprop_states=list(range(8)), ambig_states=[2, 3])
    radar = ds.load(scene.tokens[0]).sensors["radar"]
    assert len(radar) == 5 * 4 - 1  # only invalid_state 1 filtered, FRONT close point removed


def test_pcd_trailing_bytes_and_nan_first_point(tmp_path: Path) -> None:
    rec = radar_records(3, x=[5.0, 6.0, 7.0])
    path = write_radar_pcd(tmp_path / "a.pcd", rec, trailing=b"\x00\xff garbage")
    assert len(read_radar_pcd(path)) == 3
    rec["x"][0] = np.nan
    assert len(read_radar_pcd(write_radar_pcd(tmp_path / "b.pcd", rec))) == 0
    empty = write_radar_pcd(tmp_path / "c.pcd", radar_records(0))
    assert len(read_radar_pcd(empty)) == 0


@pytest.mark.parametrize(
    "mangle, problem",
    [
        (lambda b: b.replace(b"VERSION 0.7\n", b""), "missing VERSION"),
        (lambda b: b.replace(b"DATA binary", b"DATA ascii"), "DATA 'ascii'"),
        (lambda b: b.replace(b"POINTS 3", b"POINTS x"), "must be integers"),
        (lambda b: b.replace(b"SIZE 4 4 4 1", b"SIZE 4 4 4"), "must all match"),
        (lambda b: b.replace(b"WIDTH 3", b"WIDTH 5"), "must equal POINTS"),
        (lambda b: b[:-60], "truncated radar file"),
        (lambda b: b.replace(b"VIEWPOINT", b"BOGUS"), "unknown line"),
    ],
)
def test_malformed_pcd_names_the_file(tmp_path: Path, mangle, problem: str) -> None:
    path = tmp_path / "bad.pcd"
    path.write_bytes(mangle(radar_pcd_bytes(radar_records(3, x=[5.0, 6.0, 7.0]), trailing=b"")))
    with pytest.raises(DatasetError, match=problem) as info:
        read_radar_pcd(path)
    assert str(path) in str(info.value)


def test_bad_radar_sweep_raises_or_is_skipped(scene: Scene, tmp_path: Path) -> None:
    sd = json.loads((tmp_path / "v1.0-mini" / "sample_data.json").read_text())
    bad = max(
        (r for r in sd if "sweeps/RADAR_FRONT/" in r["filename"]), key=lambda r: r["timestamp"]
    )
    path = tmp_path / bad["filename"]
    path.write_bytes(b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y\n")
    with pytest.raises(DatasetError) as info:
        make(tmp_path).load(scene.tokens[3])
    assert str(path) in str(info.value)
    ds = make(tmp_path, on_error="skip")
    frame = ds.load(scene.tokens[3])
    assert str(path) not in frame.sources
    assert [s.item for s in ds.skipped] == [str(path)]


def test_truncated_lidar_raises_or_is_skipped(scene: Scene, tmp_path: Path) -> None:
    path = next((tmp_path / "samples" / "LIDAR_TOP").glob("*.bin"))
    path.write_bytes(path.read_bytes()[:-3])
    ds = make(tmp_path, edge_samples=0, day_cut=1000.0)
    with pytest.raises(DatasetError, match="truncated LiDAR file") as info:
        for t in scene.tokens:
            ds.load(t)
    assert str(path) in str(info.value)
    skip = make(tmp_path, edge_samples=0, day_cut=1000.0, on_error="skip")
    split = skip.split()
    assert len(split.all_frames()) == 3
    assert [s.item for s in skip.skipped] == [str(path)]
    assert split.meta["skipped_frames"] == 1


def test_nan_lidar_point_names_the_file(scene: Scene, tmp_path: Path) -> None:
    path = sorted((tmp_path / "samples" / "LIDAR_TOP").glob("*.bin"))[0]
    pts = np.fromfile(path, dtype="<f4").reshape(-1, 5)
    pts[7, 1] = np.inf
    write_lidar_bin(path, pts)
    with pytest.raises(DatasetError, match="NaN/Inf") as info:
        make(tmp_path).load(scene.tokens[0])
    assert str(path) in str(info.value)


def test_table_referencing_a_missing_file(scene: Scene, tmp_path: Path) -> None:
    path = sorted((tmp_path / "samples" / "LIDAR_TOP").glob("*.bin"))[0]
    path.unlink()
    with pytest.raises(DatasetError, match="sample_data.json") as info:
        make(tmp_path).load(scene.tokens[0])
    assert str(path) in str(info.value)


def test_table_referencing_a_missing_record(scene: Scene, tmp_path: Path) -> None:
    table = tmp_path / "v1.0-mini" / "ego_pose.json"
    table.write_text(json.dumps(json.loads(table.read_text())[1:]))
    with pytest.raises(DatasetError) as info:
        make(tmp_path).split()
    assert "ego_pose.json" in str(info.value)


def test_check_shows_the_expected_layout(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="samples/LIDAR_TOP"):
        make(tmp_path / "nowhere").check()
    Scene(tmp_path)
    with pytest.raises(DatasetError, match="v1.0-trainval") as info:
        NuScenesDataset(root=str(tmp_path)).check()
    assert "v1.0-mini" in str(info.value)  # what is there
    (tmp_path / "v1.0-mini" / "scene.json").unlink()
    with pytest.raises(DatasetError, match=r"scene\.json"):
        make(tmp_path).check()


def test_bad_settings(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="valid: boston-seaport"):
        make(tmp_path, split="boston")
    with pytest.raises(DatasetError, match="location"):
        make(tmp_path, split="generic")
    with pytest.raises(DatasetError, match="on_error"):
        make(tmp_path, on_error="ignore")


def test_unknown_location_lists_the_present_ones(scene: Scene, tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="locations present: boston-seaport"):
        make(tmp_path, split="singapore-onenorth").split()


def test_versions_are_read_in_order_and_not_twice(tmp_path: Path) -> None:
    Scene(tmp_path, "v1.0-trainval")
    Scene(tmp_path, "v1.0-test")
    ds = NuScenesDataset(root=str(tmp_path), edge_samples=0, day_cut=1000.0)
    assert len(ds.split().database) >= 2
    twice = NuScenesDataset(root=str(tmp_path), versions=["v1.0-test", "v1.0-test"])
    with pytest.raises(DatasetError, match="also in"):
        twice.split()
