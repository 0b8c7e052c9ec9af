"""Multi-sweep radar aggregation into the keyframe LIDAR_TOP frame, as the devkit does it.

For each radar channel the keyframe sample_data is followed back through ``prev`` for up to
``sweeps`` records. In each sweep, points with |x| < d and |y| < d in the radar's own frame are
dropped first (devkit ``remove_close``, which runs before the transform since the devkit's 2020
fix "points close to ego vehicle were filtered after transformation"); the rest go through
``inv(lidar->ego) @ inv(ego->global at LiDAR time) @ (ego->global at sweep time) @ (radar->ego)``;
velocities get the rotation only; each point keeps its time lag (reference time minus sweep
time, seconds).

Sweeps that cannot be used are reported as ``DroppedSweep`` records (a reason and how many
sweeps), never left out silently: a chain that ends early (start of a scene), and under
``skip`` a missing or unreadable file, a channel without a keyframe record or a ``prev`` record
absent from the table.
"""

from __future__ import annotations

import functools
import os
import stat
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mpr.errors import DatasetError

from .files import EMPTY_FILE, read_radar_pcd
from .geometry import transform_matrix
from .tables import VersionTables

RADAR_OUT_FIELDS: tuple[str, ...] = (
    "x", "y", "z", "rcs", "vx", "vy", "vx_comp", "vy_comp",
    "dyn_prop", "ambig_state", "invalid_state", "pdh0", "time_lag", "channel",
)  # fmt: skip

#: Why radar sweeps were left out of a frame (the keys of ``NuScenesDataset.dropped_sweeps``).
DROP_SHORT_CHAIN = "fewer sweeps than radar_sweeps before the keyframe"
DROP_MISSING_FILE = "sweep file missing"
DROP_UNREADABLE_FILE = "sweep file unreadable"
DROP_NO_KEYFRAME = "channel without a keyframe record"
DROP_BROKEN_CHAIN = "prev record missing from sample_data"
DROP_REASONS: tuple[str, ...] = (
    DROP_SHORT_CHAIN, DROP_MISSING_FILE, DROP_UNREADABLE_FILE, DROP_NO_KEYFRAME, DROP_BROKEN_CHAIN,
)  # fmt: skip


@dataclass(frozen=True)
class DroppedSweep:
    """``count`` radar sweeps left out of a frame for ``reason`` (one of ``DROP_REASONS``).

    ``key`` names the case (a file, or a keyframe record and channel) so that a case met twice
    counts once; ``item`` and ``problem`` say where and what went wrong (``problem`` is None
    when no file or record is at fault, as for a chain that starts with its scene).
    """

    key: str
    reason: str
    count: int
    item: str
    problem: str | None = None


@dataclass
class RadarSweeps:
    """Every channel's aggregated sweeps of one keyframe."""

    points: np.ndarray  # N x len(RADAR_OUT_FIELDS) float32, LIDAR_TOP frame
    sources: list[str] = field(default_factory=list)  # the sweep files read
    dropped: list[DroppedSweep] = field(default_factory=list)


@dataclass(frozen=True)
class RadarFilter:
    """Which radar points are kept (the devkit's defaults: invalid 0, dyn_prop 0-6, ambig 3)."""

    invalid_states: tuple[int, ...] = (0,)
    dynprop_states: tuple[int, ...] = tuple(range(7))
    ambig_states: tuple[int, ...] = (3,)

    def mask(self, records: np.ndarray) -> np.ndarray:
        return (
            _member(records["invalid_state"], self.invalid_states)
            & _member(records["dyn_prop"], self.dynprop_states)
            & _member(records["ambig_state"], self.ambig_states)
        )


def _member(values: np.ndarray, allowed: tuple[int, ...]) -> np.ndarray:
    """``np.isin(values, allowed)`` for small non-negative integer states, by table lookup
    (one radar sweep is filtered by three of these; np.isin cost a fifth of loading a frame)."""
    if values.dtype.kind not in "iub":
        return np.isin(values, allowed)
    table = _state_table(allowed)
    ints = values.astype(np.int64, copy=False)
    inside = (ints >= 0) & (ints < len(table))
    return inside & table[np.where(inside, ints, 0)]


@functools.lru_cache(maxsize=64)
def _state_table(allowed: tuple[int, ...]) -> np.ndarray:
    table = np.zeros(max((a for a in allowed if a >= 0), default=0) + 1, dtype=bool)
    table[[a for a in allowed if a >= 0]] = True
    table.setflags(write=False)
    return table


def pose_matrix(vt: VersionTables, sd: dict, inverse: bool = False) -> np.ndarray:
    """ego -> global (or its inverse) at the time of a sample_data record."""
    pose = vt.get("ego_pose", sd["ego_pose_token"], f"sample_data {sd['token']}")
    return _record_transform(vt, "ego_pose", pose, inverse)


def calib_matrix(vt: VersionTables, sd: dict, inverse: bool = False) -> np.ndarray:
    """sensor -> ego (or its inverse) of a sample_data record (remembered per calibration:
    every sweep of a channel shares one)."""
    key = (sd["calibrated_sensor_token"], inverse)
    matrix = vt.calibrations.get(key)
    if matrix is None:
        cs = vt.get("calibrated_sensor", sd["calibrated_sensor_token"],
                    f"sample_data {sd['token']}")
        matrix = _record_transform(vt, "calibrated_sensor", cs, inverse)
        matrix.setflags(write=False)
        vt.calibrations[key] = matrix
    return matrix


def _record_transform(vt: VersionTables, table: str, record: dict, inverse: bool) -> np.ndarray:
    """The transform of a record's translation and [w, x, y, z] rotation; ``DatasetError``
    naming the table and record when they are missing or not 3 and 4 finite numbers."""
    try:
        translation, rotation = record["translation"], record["rotation"]
        if len(translation) != 3 or len(rotation) != 4:
            raise ValueError("wrong length")
        matrix = transform_matrix(translation, rotation, inverse=inverse)
    except (KeyError, TypeError, ValueError):
        matrix = None
    if matrix is None or not np.isfinite(matrix).all():
        raise DatasetError(
            vt.table_path(table),
            f"record '{record.get('token')}': 'translation' must be 3 numbers and 'rotation' a "
            f"non-zero [w, x, y, z] quaternion, got {record.get('translation')!r} and "
            f"{record.get('rotation')!r}",
        )
    return matrix


def sweep_chain(
    vt: VersionTables, keyframe_sd: str, sweeps: int, strict: bool = True
) -> tuple[list[dict], list[DroppedSweep]]:
    """The keyframe sample_data record and up to ``sweeps - 1`` predecessors (newest first),
    and the sweeps that are missing from the chain: it ends early (the scene starts), or a
    ``prev`` record is absent from the table (``DatasetError`` when ``strict``)."""
    out: list[dict] = []
    token = keyframe_sd
    key = f"{vt.version}/sample_data/{keyframe_sd}"
    while token and len(out) < sweeps:
        try:
            sd = vt.get("sample_data", token, f"the prev chain of sample_data {keyframe_sd}")
        except DatasetError as exc:
            if strict:
                raise
            missing = sweeps - len(out)
            return out, [DroppedSweep(key, DROP_BROKEN_CHAIN, missing, exc.path, exc.problem)]
        out.append(sd)
        token = sd["prev"]
    if len(out) < sweeps:
        return out, [DroppedSweep(key, DROP_SHORT_CHAIN, sweeps - len(out), key)]
    return out, []


def remove_close(records: np.ndarray, min_distance: float) -> np.ndarray:
    """The records outside the square |x| < d, |y| < d around the sensor, in the sensor's own
    frame (devkit ``remove_close``)."""
    close = (np.abs(records["x"]) < min_distance) & (np.abs(records["y"]) < min_distance)
    return records[~close]


def transform_sweep(
    records: np.ndarray, matrix: np.ndarray, time_lag: float, channel: int
) -> np.ndarray:
    """Filtered radar records of one sweep -> K x len(RADAR_OUT_FIELDS) float32 in the reference
    frame."""
    rot, t = matrix[:3, :3], matrix[:3, 3]
    n = len(records)
    xyz = np.empty((n, 3))
    for i, k in enumerate(("x", "y", "z")):
        xyz[:, i] = records[k]
    planar = np.empty((n, 4))  # (vx, vy, vx_comp, vy_comp): velocities have z = 0
    for i, k in enumerate(("vx", "vy", "vx_comp", "vy_comp")):
        planar[:, i] = records[k]
    out = np.empty((n, 14), dtype=np.float32)
    out[:, 0:3] = xyz @ rot.T + t
    out[:, 3] = records["rcs"]
    out[:, 4:6] = planar[:, 0:2] @ rot[:2, :2].T
    out[:, 6:8] = planar[:, 2:4] @ rot[:2, :2].T
    for i, k in enumerate(("dyn_prop", "ambig_state", "invalid_state", "pdh0"), start=8):
        out[:, i] = records[k]
    out[:, 12] = time_lag
    out[:, 13] = channel
    return out


def missing_file(vt: VersionTables, token: str) -> str:
    """The problem of a missing file of sample_data ``token``."""
    return f"missing file (referenced by sample_data {token} in {vt.table_path('sample_data')})"


def require_file(vt: VersionTables, path: Path, token: str) -> None:
    """Raise ``DatasetError`` if the file of sample_data ``token`` is missing."""
    if not path.is_file():
        raise DatasetError(path, missing_file(vt, token))


def sweep_file(root: Path, sd: dict) -> str:
    """The file of a sample_data record (also the key its reports are counted under)."""
    return os.path.join(root, sd["filename"])


def missing_keyframe(
    vt: VersionTables, sample: str, channel: str, sweeps: int, strict: bool
) -> DroppedSweep:
    """The report of a radar channel without a keyframe record in ``sample`` (``DatasetError``
    when ``strict``)."""
    if strict:
        raise DatasetError(
            vt.table_path("sample_data"), f"no {channel} keyframe record for sample {sample}"
        )
    item = f"{sample}/{channel}"
    return DroppedSweep(item, DROP_NO_KEYFRAME, sweeps, item, "no keyframe record")


def file_dropped(path: str | Path, reason: str, problem: str) -> DroppedSweep:
    """The report of one sweep file left out."""
    return DroppedSweep(str(path), reason, 1, str(path), problem)


def survey_sweeps(
    vt: VersionTables,
    root: Path,
    radar_keyframes: Sequence[tuple[int, str]],
    sweeps: int,
    strict: bool,
) -> list[DroppedSweep]:
    """What ``aggregate_radar`` will leave out, from the tables and (unless ``strict``) a stat
    of each sweep file (missing or empty), without reading any file."""
    dropped: list[DroppedSweep] = []
    for _, token in radar_keyframes:
        chain, gaps = sweep_chain(vt, token, sweeps, strict)
        dropped += gaps
        if strict:
            continue
        for sd in chain:
            name = sweep_file(root, sd)
            try:
                st = os.stat(name)  # one system call per file: real datasets hold millions
            except OSError:
                st = None
            if st is None or not stat.S_ISREG(st.st_mode):
                dropped.append(file_dropped(name, DROP_MISSING_FILE, missing_file(vt, sd["token"])))
            elif st.st_size == 0:
                dropped.append(file_dropped(name, DROP_UNREADABLE_FILE, EMPTY_FILE))
    return dropped


def aggregate_radar(
    vt: VersionTables,
    root: Path,
    lidar_sd: dict,
    radar_keyframes: Sequence[tuple[int, str]],
    sweeps: int,
    radar_filter: RadarFilter,
    min_distance: float,
    strict: bool = True,
    max_padding: int | None = None,
) -> RadarSweeps:
    """All channels' sweeps in the LIDAR_TOP frame of ``lidar_sd``.

    ``radar_keyframes`` lists (channel number, keyframe sample_data token). A sweep file that
    is missing or unreadable raises ``DatasetError`` when ``strict``; otherwise it is left out
    and reported in ``dropped``, as are sweeps missing from a chain. ``max_padding``: bytes
    allowed after a PCD file's records (``read_radar_pcd``).
    """
    ref_from_global = calib_matrix(vt, lidar_sd, inverse=True) @ pose_matrix(
        vt, lidar_sd, inverse=True
    )
    ref_time = 1e-6 * lidar_sd["timestamp"]
    parts: list[np.ndarray] = [np.zeros((0, len(RADAR_OUT_FIELDS)), dtype=np.float32)]
    out = RadarSweeps(parts[0])
    for channel, token in radar_keyframes:
        chain, gaps = sweep_chain(vt, token, sweeps, strict)
        out.dropped += gaps
        for sd in chain:
            name = sweep_file(root, sd)
            try:
                records = read_radar_pcd(name, max_padding)
            except DatasetError as exc:
                # the stat only on failure: a read is one system call less than stat + read
                missing = not os.path.isfile(name)
                error = DatasetError(Path(name), missing_file(vt, sd["token"])) if missing else exc
                if strict:
                    raise error from None
                reason = DROP_MISSING_FILE if missing else DROP_UNREADABLE_FILE
                out.dropped.append(file_dropped(name, reason, error.problem))
                continue
            out.sources.append(name)
            records = remove_close(records[radar_filter.mask(records)], min_distance)
            matrix = ref_from_global @ pose_matrix(vt, sd) @ calib_matrix(vt, sd)
            lag = ref_time - 1e-6 * sd["timestamp"]
            parts.append(transform_sweep(records, matrix, lag, channel))
    out.points = np.concatenate(parts, axis=0)
    return out
