"""Multi-sweep radar aggregation into the keyframe LIDAR_TOP frame, as the devkit does it.

For each radar channel the keyframe sample_data is followed back through ``prev`` for up to
``sweeps`` records. Each sweep's points go through
``inv(lidar->ego) @ inv(ego->global at LiDAR time) @ (ego->global at sweep time) @ (radar->ego)``;
velocities get the rotation only; points with |x| < d and |y| < d in the reference frame are
dropped afterwards (devkit ``remove_close``); each point keeps its time lag (reference time
minus sweep time, seconds).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mpr.errors import DatasetError

from .files import read_radar_pcd
from .geometry import transform_matrix
from .tables import VersionTables

RADAR_OUT_FIELDS: tuple[str, ...] = (
    "x", "y", "z", "rcs", "vx", "vy", "vx_comp", "vy_comp",
    "dyn_prop", "ambig_state", "invalid_state", "pdh0", "time_lag", "channel",
)  # fmt: skip


@dataclass(frozen=True)
class RadarFilter:
    """Which radar points are kept (the devkit's defaults: invalid 0, dyn_prop 0-6, ambig 3)."""

    invalid_states: tuple[int, ...] = (0,)
    dynprop_states: tuple[int, ...] = tuple(range(7))
    ambig_states: tuple[int, ...] = (3,)

    def mask(self, records: np.ndarray) -> np.ndarray:
        return (
            np.isin(records["invalid_state"], self.invalid_states)
            & np.isin(records["dyn_prop"], self.dynprop_states)
            & np.isin(records["ambig_state"], self.ambig_states)
        )


def pose_matrix(vt: VersionTables, sd: dict, inverse: bool = False) -> np.ndarray:
    """ego -> global (or its inverse) at the time of a sample_data record."""
    pose = vt.get("ego_pose", sd["ego_pose_token"], f"sample_data {sd['token']}")
    return transform_matrix(pose["translation"], pose["rotation"], inverse=inverse)


def calib_matrix(vt: VersionTables, sd: dict, inverse: bool = False) -> np.ndarray:
    """sensor -> ego (or its inverse) of a sample_data record."""
    cs = vt.get("calibrated_sensor", sd["calibrated_sensor_token"], f"sample_data {sd['token']}")
    return transform_matrix(cs["translation"], cs["rotation"], inverse=inverse)


def sweep_chain(vt: VersionTables, keyframe_sd: str, sweeps: int) -> list[dict]:
    """The keyframe sample_data record and up to ``sweeps - 1`` predecessors (newest first)."""
    out: list[dict] = []
    token = keyframe_sd
    while token and len(out) < sweeps:
        sd = vt.get("sample_data", token, f"the prev chain of sample_data {keyframe_sd}")
        out.append(sd)
        token = sd["prev"]
    return out


def transform_sweep(
    records: np.ndarray, matrix: np.ndarray, time_lag: float, channel: int, min_distance: float
) -> np.ndarray:
    """Filtered radar records of one sweep -> K x len(RADAR_OUT_FIELDS) float32 in the reference
    frame."""
    rot, t = matrix[:3, :3], matrix[:3, 3]
    xyz = np.stack([records[k].astype(np.float64) for k in ("x", "y", "z")], axis=1) @ rot.T + t
    zeros = np.zeros(len(records))
    vel = np.stack([records["vx"], records["vy"], zeros], axis=1) @ rot.T
    vel_c = np.stack([records["vx_comp"], records["vy_comp"], zeros], axis=1) @ rot.T
    out = np.column_stack(
        [
            xyz,
            records["rcs"],
            vel[:, :2],
            vel_c[:, :2],
            records["dyn_prop"],
            records["ambig_state"],
            records["invalid_state"],
            records["pdh0"],
            np.full(len(records), time_lag),
            np.full(len(records), channel),
        ]
    ).astype(np.float32)
    close = (np.abs(xyz[:, 0]) < min_distance) & (np.abs(xyz[:, 1]) < min_distance)
    return out[~close]


def require_file(vt: VersionTables, path: Path, token: str) -> None:
    """Raise ``DatasetError`` if the file of sample_data ``token`` is missing."""
    if not path.is_file():
        raise DatasetError(
            path,
            f"missing file (referenced by sample_data {token} in {vt.table_path('sample_data')})",
        )


def aggregate_radar(
    vt: VersionTables,
    root: Path,
    lidar_sd: dict,
    radar_keyframes: Sequence[tuple[int, str]],
    sweeps: int,
    radar_filter: RadarFilter,
    min_distance: float,
    on_bad_file: Callable[[Path, Exception], None] | None = None,
) -> tuple[np.ndarray, list[str]]:
    """All channels' sweeps in the LIDAR_TOP frame of ``lidar_sd``.

    ``radar_keyframes`` lists (channel number, keyframe sample_data token). Returns the points
    (N x len(RADAR_OUT_FIELDS)) and the files read. ``on_bad_file`` (when given) is told about a
    unreadable sweep, which is then left out; otherwise the error propagates.
    """
    ref_from_global = calib_matrix(vt, lidar_sd, inverse=True) @ pose_matrix(
        vt, lidar_sd, inverse=True
    )
    ref_time = 1e-6 * lidar_sd["timestamp"]
    parts: list[np.ndarray] = [np.zeros((0, len(RADAR_OUT_FIELDS)), dtype=np.float32)]
    sources: list[str] = []
    for channel, token in radar_keyframes:
        for sd in sweep_chain(vt, token, sweeps):
            path = root / sd["filename"]
            try:
                require_file(vt, path, sd["token"])
                records = read_radar_pcd(path)
            except DatasetError as exc:
                if on_bad_file is None:
                    raise
                on_bad_file(path, exc)
                continue
            sources.append(str(path))
            records = records[radar_filter.mask(records)]
            matrix = ref_from_global @ pose_matrix(vt, sd) @ calib_matrix(vt, sd)
            lag = ref_time - 1e-6 * sd["timestamp"]
            parts.append(transform_sweep(records, matrix, lag, channel, min_distance))
    return np.concatenate(parts, axis=0), sources
