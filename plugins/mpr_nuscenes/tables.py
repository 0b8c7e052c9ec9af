"""nuScenes JSON tables read directly (no devkit): the keyframe index a dataset needs.

Only the tables that place recognition needs are read: scene, log, sample, sample_data,
ego_pose, calibrated_sensor and sensor. Camera sample_data records are dropped on load to keep
the in-memory index small.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mpr.errors import DatasetError

from .geometry import quaternion_yaw

TABLES: tuple[str, ...] = (
    "scene", "log", "sample", "sample_data", "ego_pose", "calibrated_sensor", "sensor",
)  # fmt: skip
LIDAR_CHANNEL = "LIDAR_TOP"
RADAR_CHANNELS: tuple[str, ...] = (
    "RADAR_BACK_LEFT", "RADAR_BACK_RIGHT", "RADAR_FRONT", "RADAR_FRONT_LEFT", "RADAR_FRONT_RIGHT",
)  # fmt: skip


@dataclass
class KeyFrame:
    """One keyframe sample: where and when it was taken, and its sensors' sample_data tokens."""

    token: str
    version: str
    scene: str
    location: str
    index_in_scene: int
    scene_length: int
    timestamp_us: int
    lidar: str
    radars: dict[str, str]
    x: float
    y: float
    yaw: float


@dataclass
class VersionTables:
    """The records of one version folder that frames are assembled from."""

    version: str
    folder: Path
    sample_data: dict[str, dict[str, Any]] = field(default_factory=dict)
    ego_pose: dict[str, dict[str, Any]] = field(default_factory=dict)
    calibrated_sensor: dict[str, dict[str, Any]] = field(default_factory=dict)
    keyframes: list[KeyFrame] = field(default_factory=list)
    problems: list[tuple[str, str]] = field(default_factory=list)  # (item, reason) left out
    #: (calibrated_sensor token, inverse) -> 4 x 4 transform, filled by ``calib_matrix``
    calibrations: dict[tuple[str, bool], Any] = field(default_factory=dict)

    def table_path(self, table: str) -> Path:
        return self.folder / f"{table}.json"

    def get(self, table: str, token: str, referrer: str) -> dict[str, Any]:
        """A record by token; DatasetError naming the table and the referring record."""
        records: dict[str, dict[str, Any]] = getattr(self, table)
        try:
            return records[token]
        except KeyError:
            raise DatasetError(
                self.table_path(table), f"no record with token '{token}' (referenced by {referrer})"
            ) from None


def read_table(path: Path) -> list[dict[str, Any]]:
    """One JSON table: a list of records that each carry a ``token``."""
    if not path.is_file():
        raise DatasetError(path, "missing nuScenes table")
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise DatasetError(path, f"not a readable JSON table ({exc})") from exc
    if not isinstance(doc, list) or not all(isinstance(r, dict) and "token" in r for r in doc):
        raise DatasetError(path, "a table must be a JSON list of records that each have a 'token'")
    return doc


def _field(path: Path, record: dict[str, Any], key: str) -> Any:
    try:
        return record[key]
    except KeyError:
        raise DatasetError(path, f"record '{record.get('token')}' lacks key '{key}'") from None


def load_version(root: Path, version: str, skip: bool) -> VersionTables:
    """Read one version's tables and build its keyframe index (scene order, then sample order).

    With ``skip`` a sample whose records are inconsistent is left out (listed in ``problems``);
    otherwise it raises ``DatasetError``.
    """
    folder = root / version
    raw = {t: read_table(folder / f"{t}.json") for t in TABLES}
    vt = VersionTables(version, folder)
    path = vt.table_path

    sensors = {r["token"]: r for r in raw["sensor"]}
    channel_of: dict[str, str] = {}
    for cs in raw["calibrated_sensor"]:
        st = _field(path("calibrated_sensor"), cs, "sensor_token")
        if st not in sensors:
            raise DatasetError(
                path("sensor"), f"no record '{st}' (referenced by calibrated_sensor {cs['token']})"
            )
        modality = sensors[st].get("modality", "")
        channel = _field(path("sensor"), sensors[st], "channel")
        if modality in ("lidar", "radar") or channel.startswith(("LIDAR", "RADAR")):
            channel_of[cs["token"]] = channel
            vt.calibrated_sensor[cs["token"]] = cs

    key_sd: dict[tuple[str, str], str] = {}
    for sd in raw["sample_data"]:
        channel = channel_of.get(_field(path("sample_data"), sd, "calibrated_sensor_token"))
        if channel is None:
            continue  # a camera record (or one of an unknown sensor)
        for key in ("ego_pose_token", "filename", "timestamp", "prev", "sample_token"):
            _field(path("sample_data"), sd, key)
        sd["channel"] = channel
        vt.sample_data[sd["token"]] = sd
        if sd.get("is_key_frame"):
            key_sd[(sd["sample_token"], channel)] = sd["token"]
    del raw["sample_data"]
    needed = {sd["ego_pose_token"] for sd in vt.sample_data.values()}
    vt.ego_pose = {r["token"]: r for r in raw["ego_pose"] if r["token"] in needed}

    samples = {r["token"]: r for r in raw["sample"]}
    logs = {r["token"]: r for r in raw["log"]}
    for scene in raw["scene"]:
        name = str(scene.get("name", scene["token"]))
        log = logs.get(_field(path("scene"), scene, "log_token"))
        if log is None:
            raise DatasetError(
                path("log"), f"no record '{scene['log_token']}' (referenced by scene {name})"
            )
        location = str(_field(path("log"), log, "location"))
        chain: list[dict[str, Any]] = []
        token = _field(path("scene"), scene, "first_sample_token")
        while token:
            if token not in samples:
                raise DatasetError(
                    path("sample"), f"no record '{token}' (in the sample chain of scene {name})"
                )
            if len(chain) > len(samples):
                raise DatasetError(path("sample"), f"the sample chain of scene {name} loops")
            chain.append(samples[token])
            token = samples[token].get("next", "")
        for i, sample in enumerate(chain):
            try:
                vt.keyframes.append(_keyframe(vt, key_sd, sample, name, location, i, len(chain)))
            except DatasetError as exc:
                if not skip:
                    raise
                vt.problems.append((f"{version}/sample/{sample['token']}", str(exc)))
    return vt


def _keyframe(
    vt: VersionTables,
    key_sd: dict[tuple[str, str], str],
    sample: dict[str, Any],
    scene: str,
    location: str,
    index: int,
    length: int,
) -> KeyFrame:
    token = sample["token"]
    lidar = key_sd.get((token, LIDAR_CHANNEL))
    if lidar is None:
        raise DatasetError(
            vt.table_path("sample_data"), f"no {LIDAR_CHANNEL} keyframe record for sample {token}"
        )
    radars = {ch: key_sd[(token, ch)] for ch in RADAR_CHANNELS if (token, ch) in key_sd}
    sd = vt.sample_data[lidar]
    pose = vt.get("ego_pose", sd["ego_pose_token"], f"sample_data {lidar}")
    translation = _field(vt.table_path("ego_pose"), pose, "translation")
    rotation = _field(vt.table_path("ego_pose"), pose, "rotation")
    return KeyFrame(
        token=token,
        version=vt.version,
        scene=scene,
        location=location,
        index_in_scene=index,
        scene_length=length,
        timestamp_us=int(_field(vt.table_path("sample"), sample, "timestamp")),
        lidar=lidar,
        radars=radars,
        x=float(translation[0]),
        y=float(translation[1]),
        yaw=quaternion_yaw(rotation),
    )
