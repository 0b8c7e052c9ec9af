"""The ``mulran`` dataset: Ouster OS1-64 points and Navtech polar scans in the radar frame."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mpr.components import SkippingDataset
from mpr.data.split import Split, SplitFrame
from mpr.data.sync import nearest
from mpr.errors import DatasetError
from mpr.frames import Frame, PointCloud, PolarScan, Pose2D

from .extrinsics import ouster_to_radar
from .files import (
    OUSTER_FIELDS,
    ouster_size_problem,
    polar_size_problem,
    read_global_pose,
    read_ouster_bin,
    read_polar_png,
    stamps_in,
)
from .protocols import GENERIC, GENERIC_PROTOCOL, PROTOCOLS, Protocol, mulran_roles
from .sync import interpolate, planar

FAULTY_SCANS = [1566279795718079314]  # an Ouster scan the reference code leaves out
LAYOUT = """expected layout (either form per sequence):
  <root>/<Sequence>/global_pose.csv
  <root>/<Sequence>/sensor_data/Ouster/<ns>.bin
  <root>/<Sequence>/sensor_data/radar/polar/<ns>.png
or
  <root>/<Sequence>/Ouster/<ns>.bin
  <root>/<Sequence>/polar/<ns>.png"""
_LIDAR_DIRS = ("sensor_data/Ouster", "Ouster")
_RADAR_DIRS = ("sensor_data/radar/polar", "polar")


@dataclass
class SequenceIndex:
    """One sequence's synchronised frames: radar stamp, files and interpolated pose."""

    name: str
    radar_stamps: np.ndarray
    radar_files: list[Path]
    lidar_files: list[Path]
    poses: np.ndarray  # K x 3 (x, y, yaw) of base_link


def sensor_folders(sequence: Path) -> tuple[Path | None, Path | None]:
    """(Ouster folder, polar folder) of a sequence in either layout."""
    lidar = next((sequence / d for d in _LIDAR_DIRS if (sequence / d).is_dir()), None)
    radar = next((sequence / d for d in _RADAR_DIRS if (sequence / d).is_dir()), None)
    return lidar, radar


class MulRanDataset(SkippingDataset):
    """MulRan sequences; one frame per radar scan, synchronised with the nearest Ouster scan.

    Frame id ``<Sequence>/<radar ns>``. ``radar``: PolarScan of the polar PNG transposed to one
    row per azimuth; the Navtech turns clockwise seen from above and column i lies at i/N turns
    from the radar's forward axis, so row i gets azimuth -2 pi i / N (+ ``azimuth_offset``),
    counter-clockwise from +x. ``lidar``: Ouster points (x, y, z, intensity, ring) moved into
    the radar frame with the spec's extrinsics (radar <- base <- Ouster), so both share one
    x-forward, y-left, z-up frame. Pose: base_link x, y (UTM) and yaw at the radar time.
    Synchronisation: Ouster scan nearest in time within ``lidar_tolerance``; pose within
    ``pose_tolerance`` of a pose: the nearest pose (the paper's protocols, as the reference
    does) or interpolated linearly between the bracketing poses (``pose_sync: interpolate``,
    the generic protocol's default). Scans of impossible size (empty files, Ouster scans that
    are not whole 64-beam columns) are found while indexing.
    """

    def __init__(
        self,
        root: str = "data/mulran",
        split: str = "sejong",
        part: str = "test",
        on_error: str = "raise",
        database_sequences: list[str] | None = None,
        query_sequences: list[str] | None = None,
        database_distance: float | None = None,
        query_distance: float | None = None,
        query_radius: float | None = None,
        test_centres: list[list[float]] | None = None,
        test_radius: float = 500.0,
        train_boundary: float = 50.0,
        val_fraction: float = 0.0,
        lidar_tolerance: float = 0.05,
        pose_tolerance: float = 1.0,
        pose_sync: str | None = None,
        range_resolution: float = 0.0595,
        azimuth_offset: float = 0.0,
        azimuth_clockwise: bool = True,
        apply_extrinsics: bool = True,
        beams: int = 64,
        exclude_scans: list[int] = FAULTY_SCANS,
    ) -> None:
        """
        Args:
            root: folder holding the sequence folders (Sejong01, Riverside02, ...).
            split: protocol: sejong | riverside | dcc | generic.
            part: "test" (database + test queries) or "train" (database + training queries;
                sejong and generic only).
            on_error: "raise" on a bad file or unsynchronised scan, or "skip" it (listed in
                ``skipped``).
            database_sequences: database sequences (generic; overrides a protocol's).
            query_sequences: query sequences (generic; overrides a protocol's).
            database_distance: greedy subsampling of the database (m; 0 = none; None:
                protocol's).
            query_distance: greedy subsampling of the queries (m; 0 = none; None: protocol's).
            query_radius: a test query needs a database frame closer than this (m; None:
                protocol's).
            test_centres: region centres [[x, y], ...] in UTM metres (None: protocol's; [] for
                no regions).
            test_radius: test region = closer than this to a centre (m).
            train_boundary: training region = farther than test_radius + this from every
                centre (m).
            val_fraction: ``part: train``: the last fraction of every query sequence (in time)
                held out as validation queries (validation AR@1 per epoch, ``best.pt``);
                0 = none, as the paper's MulRan protocol.
            lidar_tolerance: largest radar-to-Ouster time gap (s).
            pose_tolerance: largest radar-to-pose time gap (s).
            pose_sync: "nearest" or "interpolate" (None: the protocol's; nearest for sejong,
                riverside and dcc as in the paper, interpolate for generic).
            range_resolution: metres per range bin (row) of the polar image.
            azimuth_offset: radians added to every azimuth (a mounting correction).
            azimuth_clockwise: columns advance clockwise seen from above (Navtech).
            apply_extrinsics: move the Ouster points into the radar frame (False: keep the
                Ouster frame, as the reference does).
            beams: Ouster beams per stored column (ring = index % beams).
            exclude_scans: Ouster scan stamps (ns) never used.
        """
        if on_error not in ("raise", "skip"):
            raise DatasetError(root, f"on_error must be 'raise' or 'skip', got '{on_error}'")
        if split != GENERIC and split not in PROTOCOLS:
            valid = ", ".join([*PROTOCOLS, GENERIC])
            raise DatasetError(root, f"unknown MulRan split '{split}'; valid: {valid}")
        if part not in ("train", "test"):
            raise DatasetError(root, f"part must be 'train' or 'test', got '{part}'")
        if not 0.0 <= float(val_fraction) < 1.0:
            raise DatasetError(root, f"val_fraction must be in [0, 1), got {val_fraction}")
        if float(val_fraction) > 0 and part != "train":
            raise DatasetError(root, "val_fraction holds out training queries: set part: train")
        if pose_sync not in (None, "interpolate", "nearest"):
            raise DatasetError(
                root, f"pose_sync must be 'nearest' or 'interpolate', got '{pose_sync}'"
            )
        base = PROTOCOLS.get(split, GENERIC_PROTOCOL)
        self.protocol = Protocol(
            tuple(database_sequences)
            if database_sequences is not None
            else base.database_sequences,
            tuple(query_sequences) if query_sequences is not None else base.query_sequences,
            base.database_distance if database_distance is None else float(database_distance),
            base.query_distance if query_distance is None else float(query_distance),
            base.query_radius if query_radius is None else float(query_radius),
            tuple((float(c[0]), float(c[1])) for c in test_centres)
            if test_centres is not None
            else base.centres,
            base.training,
            base.pose_sync if pose_sync is None else pose_sync,
        )
        if not self.protocol.database_sequences or not self.protocol.query_sequences:
            raise DatasetError(
                root, f"split '{split}' needs 'database_sequences' and 'query_sequences'"
            )
        if part == "train" and not self.protocol.training:
            raise DatasetError(root, f"split '{split}' is test only; set part: test")
        super().__init__(on_error)
        self.root = str(root)
        self.split_name = split
        self.part = part
        self.test_radius = float(test_radius)
        self.train_boundary = float(train_boundary)
        self.val_fraction = float(val_fraction)
        self.lidar_tolerance = float(lidar_tolerance)
        self.pose_tolerance = float(pose_tolerance)
        self.pose_sync = self.protocol.pose_sync
        self.range_resolution = float(range_resolution)
        self.azimuth_offset = float(azimuth_offset)
        self.azimuth_clockwise = bool(azimuth_clockwise)
        self.apply_extrinsics = bool(apply_extrinsics)
        self.beams = int(beams)
        self.exclude_scans = {int(s) for s in exclude_scans}
        self._sequences: dict[str, SequenceIndex] = {}
        self._frames: dict[str, tuple[str, int]] = {}
        self._lidar_to_radar = ouster_to_radar()

    # ------------------------------------------------------------------ contract
    @property
    def sensors(self) -> dict[str, str]:
        return {"lidar": "points", "radar": "polar_scan"}

    def sequences(self) -> tuple[str, ...]:
        """The sequences this split reads (database first)."""
        seen = dict.fromkeys(self.protocol.database_sequences + self.protocol.query_sequences)
        return tuple(seen)

    def check(self) -> None:
        root = Path(self.root)
        if not root.is_dir():
            raise DatasetError(root, f"MulRan root does not exist\n{LAYOUT}")
        for name in self.sequences():
            seq = root / name
            if not seq.is_dir():
                present = sorted(
                    p.name for p in root.iterdir() if (p / "global_pose.csv").is_file()
                )
                raise DatasetError(
                    seq,
                    f"missing sequence folder (sequences present: {', '.join(present) or 'none'})"
                    f"\n{LAYOUT}",
                )
            if not (seq / "global_pose.csv").is_file():
                raise DatasetError(seq / "global_pose.csv", f"missing poses\n{LAYOUT}")
            lidar, radar = sensor_folders(seq)
            if lidar is None:
                raise DatasetError(seq, f"no Ouster folder\n{LAYOUT}")
            if radar is None:
                raise DatasetError(seq, f"no radar polar folder\n{LAYOUT}")

    def split(self) -> Split:
        db = [f for s in self.protocol.database_sequences for f in self._split_frames(s)]
        qs = [f for s in self.protocol.query_sequences for f in self._split_frames(s)]
        roles = mulran_roles(
            db,
            qs,
            self.protocol,
            self.part,
            self.test_radius,
            self.train_boundary,
            self.val_fraction,
        )
        meta = {
            "dataset": "mulran",
            "protocol": self.split_name,
            "part": self.part,
            "database_sequences": list(self.protocol.database_sequences),
            "query_sequences": list(self.protocol.query_sequences),
            "database_distance": self.protocol.database_distance,
            "query_distance": self.protocol.query_distance,
            "query_radius": self.protocol.query_radius,
            "region_centres": [list(c) for c in self.protocol.centres],
            "test_radius": self.test_radius,
            "train_boundary": self.train_boundary,
            "val_fraction": self.val_fraction,
            "queries_in_database": self.part == "train",
            "pose_sync": self.pose_sync,
            "skipped_frames": len(self._skipped),
        }
        return Split(name=f"mulran/{self.split_name}/{self.part}", meta=meta, **roles)

    def load(self, frame_id: str) -> Frame:
        seq_name = frame_id.split("/", 1)[0]
        if seq_name in self.sequences():
            self._sequence(seq_name)
        if frame_id not in self._frames:
            raise DatasetError(
                self.root,
                f"unknown frame id '{frame_id}' (expected '<Sequence>/<radar ns>' of a "
                f"synchronised scan in {', '.join(self.sequences())})",
            )
        name, i = self._frames[frame_id]
        seq = self._sequences[name]
        radar_path, lidar_path = seq.radar_files[i], seq.lidar_files[i]
        with self._listing_failures():
            image = read_polar_png(radar_path)
            points = read_ouster_bin(lidar_path, self.beams)
        if self.apply_extrinsics:
            m = self._lidar_to_radar
            points = points.copy()
            points[:, :3] = (points[:, :3].astype(np.float64) @ m[:3, :3].T + m[:3, 3]).astype(
                np.float32
            )
        n = image.shape[1]
        turns = np.arange(n, dtype=np.float64) * (2 * math.pi / n)
        azimuths = np.mod((-turns if self.azimuth_clockwise else turns) + self.azimuth_offset,
                          2 * math.pi)  # fmt: skip
        x, y, yaw = seq.poses[i]
        return Frame(
            id=frame_id,
            timestamp=int(seq.radar_stamps[i]) * 1e-9,
            pose=Pose2D(float(x), float(y), float(yaw)),
            sensors={
                "lidar": PointCloud(points, OUSTER_FIELDS),
                "radar": PolarScan(np.ascontiguousarray(image.T), self.range_resolution, azimuths),
            },
            sources=(str(radar_path), str(lidar_path)),
        )

    # ------------------------------------------------------------------ index
    def _split_frames(self, name: str) -> list[SplitFrame]:
        seq = self._sequence(name)
        return [
            SplitFrame(
                f"{name}/{int(t)}", float(p[0]), float(p[1]), float(p[2]), int(t) * 1e-9, name
            )
            for t, p in zip(seq.radar_stamps, seq.poses, strict=True)
        ]

    def _sequence(self, name: str) -> SequenceIndex:
        """Synchronise one sequence once (file names and poses only; no scan is read)."""
        if name in self._sequences:
            return self._sequences[name]
        self.check()
        folder = Path(self.root) / name
        lidar_dir, radar_dir = sensor_folders(folder)
        assert lidar_dir is not None and radar_dir is not None
        pose_t, poses = read_global_pose(folder / "global_pose.csv")
        radar_t, radar_files = stamps_in(radar_dir, ".png")
        lidar_t, lidar_files = stamps_in(lidar_dir, ".bin")
        keep_l = ~np.isin(lidar_t, list(self.exclude_scans))
        lidar_t = lidar_t[keep_l]
        lidar_files = [p for p, k in zip(lidar_files, keep_l, strict=True) if k]
        # A tie goes to the later stamp, as in the reference's ``find_nearest_ndx``.
        li, l_gap = nearest(lidar_t, radar_t, later_on_tie=True)
        pi, p_gap = nearest(pose_t, radar_t, later_on_tie=True)
        ok_l = l_gap <= round(self.lidar_tolerance * 1e9)
        ok_p = p_gap <= round(self.pose_tolerance * 1e9)
        for j in np.flatnonzero(~(ok_l & ok_p)):
            if not ok_l[j]:
                what = "Ouster scan" if len(lidar_t) else "Ouster scan (the folder has none)"
                gap, tol = l_gap[j], self.lidar_tolerance
            else:
                what, gap, tol = "pose in global_pose.csv", p_gap[j], self.pose_tolerance
            far = f"nearest {gap * 1e-9:.3f} s away" if gap < np.iinfo(np.int64).max else "none"
            problem = f"no {what} within {tol} s of this radar scan ({far})"
            if self.on_error == "raise":
                raise DatasetError(radar_files[j], problem + "; set on_error: skip to leave it out")
            self._skip(radar_files[j], problem)
        synced = np.flatnonzero(ok_l & ok_p)
        sized = [self._files_ok(radar_files[j], lidar_files[li[j]]) for j in synced]
        good = synced[np.array(sized, dtype=bool)]
        planar_poses = planar(poses)
        if self.pose_sync == "nearest":
            xyyaw = planar_poses[pi[good]]
        else:
            xyyaw = interpolate(radar_t[good], pose_t, planar_poses)
        seq = SequenceIndex(
            name,
            radar_t[good],
            [radar_files[j] for j in good],
            [lidar_files[li[j]] for j in good],
            xyyaw,
        )
        self._sequences[name] = seq
        for i, t in enumerate(seq.radar_stamps):
            self._frames[f"{name}/{int(t)}"] = (name, i)
        return seq

    def _files_ok(self, radar_path: Path, lidar_path: Path) -> bool:
        """A stat of both files: one of impossible size raises, or under ``skip`` is listed and
        its frame left out."""
        for path, problem_of in (
            (radar_path, polar_size_problem),
            (lidar_path, lambda size: ouster_size_problem(size, self.beams)),
        ):
            try:
                problem = problem_of(path.stat().st_size)
            except OSError as exc:
                problem = f"cannot read file ({exc.strerror or exc})"
            if problem:
                self._fail(path, problem)
                return False
        return True
