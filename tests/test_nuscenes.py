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
        """Six records per sweep: 0 and 5 pass every filter (rcs = marker, marker + 0.5)."""
        marker = len(self.radar_written)
        rec = radar_records(
            6,
            x=[10.0, 20.0, 30.0, 40.0, 0.6, 60.0],
            y=[1.0, -2.0, 3.0, 0.0, -0.4, 5.0],
            z=[0.2, 0.0, 0.0, 0.0, 0.0, 0.0],
            rcs=[marker, -1, -1, -1, -1, marker + 0.5],
            vx=[1.0, 0, 0, 0, 0, 0],
            vy=[2.0, 0, 0, 0, 0, 0],
            vx_comp=[0.5, 0, 0, 0, 0, 0.5],
            vy_comp=[-0.25, 0, 0, 0, 0, -0.25],
            dyn_prop=[1, 7, 0, 0, 2, 3],  # record 1: dyn_prop 7 is filtered
            invalid_state=[0, 0, 1, 0, 0, 0],  # record 2 filtered
            ambig_state=[3, 3, 3, 2, 3, 3],  # record 3 filtered
        )
        # record 4 lies within 1 m of its radar (|x|, |y| < 1 in the radar frame): removed as
        # close, although it is 2-4 m from the LiDAR. FRONT's record 5 lands on the LiDAR
        # origin at its own time but is 2.47 m ahead of the radar: close to the LiDAR, kept.
        if channel == "RADAR_FRONT":
            t_l, yaw_l = MOUNTS["LIDAR_TOP"]
            t_r, yaw_r = MOUNTS["RADAR_FRONT"]
            p = rz(-yaw_r) @ (np.array(t_l) - np.array(t_r))
            rec["x"][5], rec["y"][5], rec["z"][5] = p
        self.radar_written[marker] = (channel, t, rec)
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
    # each channel's chain up to keyframe k holds 3 (k + 1) records; in each, records 0 and 5
    # pass the filters, record 4 is close to its radar and removed
    per_channel = min(sweeps, 3 * (k + 1))
    assert len(radar) == 5 * per_channel * 2
    assert (radar.column("dyn_prop") != 7).all()
    t_ref = scene.times[k]
    rcs = radar.column("rcs")
    seen: set[tuple[int, int]] = set()
    for row, value in zip(radar.points, rcs, strict=True):
        marker, which = int(value), 5 if value % 1 else 0
        channel, t_sweep, rec = scene.radar_written[marker]
        p = np.array([rec["x"][which], rec["y"][which], rec["z"][which]], dtype=np.float64)
        np.testing.assert_allclose(
            row[:3], expected_in_lidar(channel, t_sweep, t_ref, p), atol=2e-3
        )
        yaw_total = MOUNTS[channel][1] + pose(t_sweep)[2] - pose(t_ref)[2] - MOUNTS["LIDAR_TOP"][1]
        v = rz(yaw_total) @ np.array([0.5, -0.25, 0.0])
        assert row[radar.fields.index("vx_comp")] == pytest.approx(v[0], abs=1e-4)
        assert row[radar.fields.index("vy_comp")] == pytest.approx(v[1], abs=1e-4)
        assert row[radar.fields.index("time_lag")] == pytest.approx(t_ref - t_sweep, abs=1e-5)
        assert RADAR_CHANNELS[int(row[radar.fields.index("channel")])] == channel
        seen.add((marker, which))
    assert len(seen) == 5 * per_channel * 2
    # FRONT's record 5 of the keyframe sweep sits on the LiDAR origin and was kept
    front_key = [r for r, v in zip(radar.points, rcs, strict=True) if v % 1
                 and scene.radar_written[int(v)][:2] == ("RADAR_FRONT", t_ref)]  # fmt: skip
    assert len(front_key) == 1
    np.testing.assert_allclose(front_key[0][:3], [0.0, 0.0, 0.0], atol=2e-3)
    assert len([s for s in frame.sources if s.endswith(".pcd")]) == 5 * per_channel


def test_close_radar_points_are_removed_in_the_radar_frame(scene: Scene, tmp_path: Path) -> None:
    # the devkit's remove_close runs on each sweep in its sensor's frame before the transform
    # ("points close to ego vehicle were filtered after transformation", fixed in 2020)
    k = 1
    keep_all = make(tmp_path, radar_sweeps=1, radar_min_distance=0.0).load(scene.tokens[k])
    default = make(tmp_path, radar_sweeps=1).load(scene.tokens[k])
    assert len(keep_all.sensors["radar"]) == 5 * 3  # records 0, 4 and 5 of each channel
    assert len(default.sensors["radar"]) == 5 * 2  # record 4 (0.6, -0.4) m from its radar: gone
    t = scene.times[k]
    close = []
    for ch in RADAR_CHANNELS:
        p = expected_in_lidar(ch, t, t, np.array([0.6, -0.4, 0.0]))
        assert (np.abs(p[:2]) >= 1.0).any()  # far from the LiDAR: only the radar frame says close
        close.append(p)
    pts = keep_all.sensors["radar"].points[:, :3]
    for p in close:
        assert np.abs(pts - p).max(axis=1).min() < 2e-3
        assert np.abs(default.sensors["radar"].points[:, :3] - p).max(axis=1).min() > 0.5


def test_radar_filters_are_settings(scene: Scene, tmp_path: Path) -> None:
    ds = make(tmp_path, radar_sweeps=1, dynprop_states=list(range(8)), ambig_states=[2, 3])
    radar = ds.load(scene.tokens[0]).sensors["radar"]
    assert len(radar) == 5 * 4  # invalid_state 1 filtered, record 4 close to its radar removed


def test_pcd_trailing_bytes_and_nan_first_point(tmp_path: Path) -> None:
    rec = radar_records(3, x=[5.0, 6.0, 7.0])
    path = write_radar_pcd(tmp_path / "a.pcd", rec, trailing=b"\x00\xff garbage")
    assert len(read_radar_pcd(path)) == 3
    rec["x"][0] = np.nan
    assert len(read_radar_pcd(write_radar_pcd(tmp_path / "b.pcd", rec))) == 0
    empty = write_radar_pcd(tmp_path / "c.pcd", radar_records(0))
    assert len(read_radar_pcd(empty)) == 0


def test_pcd_files_sharing_a_header_are_each_read_and_checked(tmp_path: Path) -> None:
    rec = radar_records(3, x=[5.0, 6.0, 7.0])
    first = read_radar_pcd(write_radar_pcd(tmp_path / "a.pcd", rec))
    rec["x"] = [8.0, 9.0, 10.0]
    second = read_radar_pcd(write_radar_pcd(tmp_path / "b.pcd", rec))  # same header bytes
    assert first["x"].tolist() == [5.0, 6.0, 7.0] and second["x"].tolist() == [8.0, 9.0, 10.0]
    rec["y"][2] = np.inf
    bad = write_radar_pcd(tmp_path / "c.pcd", rec)
    with pytest.raises(DatasetError, match=r"1 point\(s\) with NaN/Inf .*index 2") as info:
        read_radar_pcd(bad)
    assert str(bad) in str(info.value)
    other = read_radar_pcd(write_radar_pcd(tmp_path / "d.pcd", radar_records(5)))
    assert len(other) == 5  # another POINTS line: another header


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


RECORD = 43  # bytes of one radar record (spec: 3 x f4, i1, i2, 5 x f4, 8 x i1)


@pytest.mark.parametrize(
    "header_points, trailing, ok",
    [
        (3, b"", True),
        (3, b"\n", True),
        (3, b"\x00" * (RECORD - 1), True),  # padding shorter than a record is legal
        (3, b"\x00" * RECORD, False),  # one whole record more than the header says
        (2, b"\n", False),  # POINTS and WIDTH 2, but 3 records of data
        (1, b"", False),
    ],
    ids=["exact", "newline", "42-byte-padding", "43-byte-padding", "points-2", "points-1"],
)
def test_pcd_points_must_match_the_data_size(
    tmp_path: Path, header_points: int, trailing: bytes, ok: bool
) -> None:
    raw = radar_pcd_bytes(radar_records(3, x=[5.0, 6.0, 7.0]), trailing=trailing)
    raw = raw.replace(b"WIDTH 3\n", f"WIDTH {header_points}\n".encode())
    raw = raw.replace(b"POINTS 3\n", f"POINTS {header_points}\n".encode())
    path = tmp_path / "radar.pcd"
    path.write_bytes(raw)
    if ok:
        assert len(read_radar_pcd(path)) == header_points
        return
    extra = (3 - header_points) * RECORD + len(trailing)
    with pytest.raises(DatasetError, match=f"POINTS {header_points} .*{extra} bytes after") as info:
        read_radar_pcd(path)
    assert str(path) in str(info.value)


def test_pcd_padding_limit_is_a_setting(scene: Scene, tmp_path: Path) -> None:
    path = write_radar_pcd(tmp_path / "a.pcd", radar_records(2, x=[5.0, 6.0]), b"\0" * 100)
    with pytest.raises(DatasetError, match="radar_max_padding"):
        read_radar_pcd(path)
    assert len(read_radar_pcd(path, max_padding=100)) == 2
    with pytest.raises(DatasetError, match="radar_max_padding must be >= 0"):
        make(tmp_path, radar_max_padding=-1)
    ds = make(tmp_path, radar_sweeps=1, radar_max_padding=0)  # the fixture writes one "\n"
    with pytest.raises(DatasetError, match="1 bytes after the records"):
        ds.load(scene.tokens[0])


def test_empty_pcd_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "empty.pcd"
    path.write_bytes(b"")
    with pytest.raises(DatasetError, match="empty file") as info:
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
    assert ds.skipped[0].reason.startswith("radar sweep left out: malformed PCD header")
    assert ds.dropped_sweeps == {"sweep file unreadable": 1}
    ds.load(scene.tokens[3])  # loading the frame again does not count the file twice
    assert ds.dropped_sweeps == {"sweep file unreadable": 1} and len(ds.skipped) == 1


def _frame_sweeps(tmp_path: Path, sample: str, channel: str) -> list[dict]:
    """The sample_data records of ``channel`` up to ``sample``'s keyframe, newest first."""
    sd = json.loads((tmp_path / "v1.0-mini" / "sample_data.json").read_text())
    by_token = {r["token"]: r for r in sd}
    key = next(r for r in sd if r["sample_token"] == sample and r["is_key_frame"]
               and f"/{channel}/" in r["filename"])  # fmt: skip
    chain = [key]
    while chain[-1]["prev"]:
        chain.append(by_token[chain[-1]["prev"]])
    return chain


def test_short_sweep_chains_are_counted(scene: Scene, tmp_path: Path) -> None:
    # keyframe k is preceded by 3 k + 2 records of each radar (2 sweeps between keyframes),
    # so with 7 sweeps keyframe 0 lacks 4 and keyframe 1 lacks 1, in each of the 5 channels
    ds = make(tmp_path, edge_samples=0, day_cut=1000.0)
    split = ds.split()
    assert len(split.all_frames()) == 4
    short = 5 * (4 + 1)
    assert split.meta["radar_sweeps_dropped"] == {
        "fewer sweeps than radar_sweeps before the keyframe": short
    }
    assert ds.dropped_sweeps == split.meta["radar_sweeps_dropped"]
    assert ds.skipped == []  # nothing is wrong with the files
    radar = ds.load(scene.tokens[0]).sensors["radar"]
    assert len(radar) == 5 * 3 * 2  # 3 sweeps per channel, 2 points each
    assert ds.dropped_sweeps == split.meta["radar_sweeps_dropped"]  # already counted


def test_missing_and_empty_sweeps_are_found_while_indexing(scene: Scene, tmp_path: Path) -> None:
    chain = _frame_sweeps(tmp_path, scene.tokens[3], "RADAR_BACK_LEFT")
    missing, empty = tmp_path / chain[1]["filename"], tmp_path / chain[2]["filename"]
    missing.unlink()
    empty.write_bytes(b"")
    # on_error: raise indexes without reading the files and fails when the frame loads
    strict = make(tmp_path, edge_samples=0, day_cut=1000.0)
    assert len(strict.split().all_frames()) == 4
    with pytest.raises(DatasetError, match="missing file") as info:
        strict.load(scene.tokens[3])
    assert str(missing) in str(info.value)
    # on_error: skip finds both while indexing, keeps the frame and reports the two sweeps
    ds = make(tmp_path, edge_samples=0, day_cut=1000.0, on_error="skip")
    split = ds.split()
    assert len(split.all_frames()) == 4
    dropped = split.meta["radar_sweeps_dropped"]
    assert dropped["sweep file missing"] == 1 and dropped["sweep file unreadable"] == 1
    reasons = {s.item: s.reason for s in ds.skipped}
    assert set(reasons) == {str(missing), str(empty)}
    assert reasons[str(missing)].startswith("radar sweep left out: missing file")
    assert reasons[str(empty)] == "radar sweep left out: empty file"
    frame = ds.load(scene.tokens[3])
    assert str(missing) not in frame.sources and str(empty) not in frame.sources
    assert len(frame.sensors["radar"]) == (5 * 7 - 2) * 2
    assert len(ds.skipped) == 2  # found again while loading, listed once
    assert ds.dropped_sweeps == dropped


def test_channel_without_keyframe_record(scene: Scene, tmp_path: Path) -> None:
    table = tmp_path / "v1.0-mini" / "sample_data.json"
    sd = json.loads(table.read_text())
    gone = next(r for r in sd if r["sample_token"] == scene.tokens[2] and r["is_key_frame"]
                and "/RADAR_FRONT/" in r["filename"])  # fmt: skip
    gone["is_key_frame"] = False
    table.write_text(json.dumps(sd))
    with pytest.raises(DatasetError, match="no RADAR_FRONT keyframe record"):
        make(tmp_path, edge_samples=0, day_cut=1000.0).split()
    ds = make(tmp_path, edge_samples=0, day_cut=1000.0, on_error="skip", radar_sweeps=3)
    split = ds.split()
    assert split.meta["radar_sweeps_dropped"] == {"channel without a keyframe record": 3}
    assert [(s.item, s.reason) for s in ds.skipped] == [
        (f"{scene.tokens[2]}/RADAR_FRONT", "radar sweep left out: no keyframe record")
    ]
    radar = ds.load(scene.tokens[2]).sensors["radar"]
    assert len(radar) == 4 * 3 * 2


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


def test_nan_radar_point_names_the_file_or_drops_the_sweep(scene: Scene, tmp_path: Path) -> None:
    chain = _frame_sweeps(tmp_path, scene.tokens[1], "RADAR_FRONT_LEFT")
    path = tmp_path / chain[0]["filename"]
    rec = radar_records(3, x=[5.0, np.nan, 7.0])  # a NaN first point would mean "empty"
    write_radar_pcd(path, rec)
    with pytest.raises(DatasetError, match="NaN/Inf") as info:
        make(tmp_path).load(scene.tokens[1])
    assert str(path) in str(info.value)
    ds = make(tmp_path, on_error="skip")
    frame = ds.load(scene.tokens[1])
    assert len(frame.sensors["radar"]) == (5 * 6 - 1) * 2  # 6 records per chain, one left out
    assert ds.dropped_sweeps == {
        "sweep file unreadable": 1,
        "fewer sweeps than radar_sweeps before the keyframe": 5,  # 7 asked, 6 there
    }
    assert [s.item for s in ds.skipped] == [str(path)]


@pytest.mark.parametrize(
    "table, change",
    [
        ("ego_pose", {"rotation": [0.0, 0.0, 0.0, 0.0]}),
        ("ego_pose", {"translation": [1.0, float("nan"), 0.0]}),
        ("calibrated_sensor", {"rotation": [1.0, 0.0, 0.0]}),
    ],
)
def test_bad_pose_record_of_a_sweep_names_the_table(
    scene: Scene, tmp_path: Path, table: str, change: dict
) -> None:
    sweep = _frame_sweeps(tmp_path, scene.tokens[2], "RADAR_FRONT")[1]
    token = sweep["ego_pose_token" if table == "ego_pose" else "calibrated_sensor_token"]
    path = tmp_path / "v1.0-mini" / f"{table}.json"
    records = json.loads(path.read_text())
    next(r for r in records if r["token"] == token).update(change)
    path.write_text(json.dumps(records))
    with pytest.raises(DatasetError, match=f"record '{token}'") as info:
        make(tmp_path).load(scene.tokens[2])
    assert str(path) in str(info.value)


def test_radar_filter_states_match_isin() -> None:
    from mpr_nuscenes.sweeps import RadarFilter, _member

    rng = np.random.default_rng(0)
    for allowed in [(0,), tuple(range(7)), (3,), (), (5, 100)]:
        for dtype in (np.int8, np.uint8, np.int64, np.float32):
            values = rng.integers(-5, 120, 500).astype(dtype)
            assert np.array_equal(_member(values, allowed), np.isin(values, allowed))
    records = np.zeros(
        4, dtype=[("invalid_state", "i1"), ("dyn_prop", "i1"), ("ambig_state", "i1")]
    )
    records["ambig_state"] = [3, 3, 2, 3]
    records["dyn_prop"] = [0, 7, 0, 6]
    assert RadarFilter().mask(records).tolist() == [True, False, False, True]
