"""A nuScenes-format writer: JSON tables, LIDAR_TOP ``.pcd.bin`` and radar ``.pcd`` files.

Usage::

    w = NuScenesWriter(root, version="v1.0-trainval")
    log = w.add_log("simworld-day0", "2023-11-14", location="simworld")
    scene = w.add_scene(log, "scene-0001")
    w.add_sample(scene, t_us, ego_pose, lidar_points,
                 radar={"RADAR_FRONT": [(t_us, ego_pose, records), ...]})  # oldest first
    w.write()

``ego_pose`` is (x, y, yaw) of the ego vehicle in the map frame; LiDAR points are N x 5 float32
in the LIDAR_TOP frame; radar records are ``radar_chip.RADAR_DTYPE`` arrays in the radar's
frame, the last sweep of each list being the keyframe one.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..radar_chip import RADAR_DTYPE

_PCD_SIZES = {"f4": ("4", "F"), "i1": ("1", "I"), "i2": ("2", "I")}
#: The devkit's tables that mpr's reader does not need; written so the official devkit loads.
_EXTRA_TABLES = ("category", "attribute", "instance", "sample_annotation")


def yaw_quaternion(yaw: float) -> list[float]:
    """[w, x, y, z] of a rotation by ``yaw`` about z."""
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def radar_pcd_bytes(records: np.ndarray, trailing: bytes = b"\n") -> bytes:
    """A PCD v0.7 binary file of ``RADAR_DTYPE`` records (an empty cloud: one NaN point)."""
    records = np.asarray(records, RADAR_DTYPE)
    if len(records) == 0:
        records = np.zeros(1, RADAR_DTYPE)
        records["x"] = np.nan
    names = RADAR_DTYPE.names or ()
    sizes, types = zip(
        *(_PCD_SIZES[RADAR_DTYPE[n].str.lstrip("<|")] for n in names), strict=True
    )
    n = len(records)
    header = "\n".join(
        [
            "# .PCD v0.7 - Point Cloud Data file format",
            "VERSION 0.7",
            "FIELDS " + " ".join(names),
            "SIZE " + " ".join(sizes),
            "TYPE " + " ".join(types),
            "COUNT " + " ".join("1" for _ in names),
            f"WIDTH {n}",
            "HEIGHT 1",
            "VIEWPOINT 0 0 0 1 0 0 0",
            f"POINTS {n}",
            "DATA binary",
        ]
    )
    return header.encode("ascii") + b"\n" + records.tobytes() + trailing


def _token(*parts: object) -> str:
    return hashlib.md5("/".join(map(str, parts)).encode()).hexdigest()


class NuScenesWriter:
    """Streams samples to disk and writes the tables on ``write()``."""

    LIDAR = "LIDAR_TOP"

    def __init__(
        self,
        root: str | Path,
        version: str = "v1.0-trainval",
        lidar_mount: tuple[float, float, float, float] = (0.943713, 0.0, 1.84023, -math.pi / 2),
        radar_mounts: Mapping[str, tuple[float, float, float, float]] | None = None,
        namespace: str = "simworld",
    ) -> None:
        """``*_mount``: (x, y, z, yaw) of each sensor on the ego vehicle (sensor -> ego)."""
        self.root = Path(root)
        self.version = version
        self.ns = namespace
        self.tables: dict[str, list[dict[str, Any]]] = {
            t: []
            for t in ("scene", "log", "sample", "sample_data", "ego_pose", "calibrated_sensor",
                      "sensor", "map", "visibility", *_EXTRA_TABLES)
        }  # fmt: skip
        self.tables["visibility"] = [
            {"token": str(i + 1), "level": lvl, "description": f"visibility of {lvl}"}
            for i, lvl in enumerate(("v0-40", "v40-60", "v60-80", "v80-100"))
        ]
        self._calib: dict[str, str] = {}
        mounts = {self.LIDAR: lidar_mount, **(radar_mounts or {})}
        for channel, (x, y, z, yaw) in mounts.items():
            sensor = _token(self.ns, "sensor", channel)
            modality = "lidar" if channel.startswith("LIDAR") else "radar"
            self.tables["sensor"].append({"token": sensor, "channel": channel,
                                          "modality": modality})
            calib = _token(self.ns, "calibrated_sensor", channel)
            self.tables["calibrated_sensor"].append(
                {"token": calib, "sensor_token": sensor, "translation": [x, y, z],
                 "rotation": yaw_quaternion(yaw), "camera_intrinsic": []}
            )  # fmt: skip
            self._calib[channel] = calib
        self._scene_samples: dict[str, list[str]] = {}
        self._chains: dict[tuple[str, str], list[str]] = {}
        self._records: dict[str, dict[str, Any]] = {}

    def add_log(self, name: str, date_captured: str, location: str = "simworld") -> str:
        token = _token(self.ns, "log", name)
        self.tables["log"].append(
            {"token": token, "logfile": name, "vehicle": "sim", "date_captured": date_captured,
             "location": location}
        )  # fmt: skip
        return token

    def add_scene(self, log_token: str, name: str, description: str = "") -> str:
        token = _token(self.ns, "scene", name)
        self.tables["scene"].append(
            {"token": token, "log_token": log_token, "name": name, "description": description,
             "nbr_samples": 0, "first_sample_token": "", "last_sample_token": ""}
        )  # fmt: skip
        self._scene_samples[token] = []
        return token

    def _ego_pose(self, t_us: int, pose: Sequence[float], key: str) -> str:
        token = _token(self.ns, "ego_pose", key, t_us)
        self.tables["ego_pose"].append(
            {"token": token, "timestamp": int(t_us), "rotation": yaw_quaternion(pose[2]),
             "translation": [float(pose[0]), float(pose[1]), 0.0]}
        )  # fmt: skip
        return token

    def _sample_data(
        self, scene: str, sample: str, channel: str, t_us: int, pose: Sequence[float],
        data: bytes, key_frame: bool, log_name: str,
    ) -> str:  # fmt: skip
        ext = "pcd.bin" if channel == self.LIDAR else "pcd"
        folder = "samples" if key_frame else "sweeps"
        rel = f"{folder}/{channel}/{log_name}__{channel}__{int(t_us)}.{ext}"
        path = self.root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
        token = _token(self.ns, "sample_data", channel, log_name, t_us)
        rec = {
            "token": token, "sample_token": sample,
            "ego_pose_token": self._ego_pose(t_us, pose, f"{channel}/{log_name}"),
            "calibrated_sensor_token": self._calib[channel], "timestamp": int(t_us),
            "fileformat": "pcd", "is_key_frame": key_frame, "height": 0, "width": 0,
            "filename": rel, "prev": "", "next": "",
        }  # fmt: skip
        self.tables["sample_data"].append(rec)
        self._records[token] = rec
        self._chains.setdefault((scene, channel), []).append(token)
        return token

    def add_sample(
        self,
        scene: str,
        t_us: int,
        ego_pose: Sequence[float],
        lidar: np.ndarray,
        radar: Mapping[str, Sequence[tuple[int, Sequence[float], np.ndarray]]],
        log_name: str = "simworld",
    ) -> str:
        """One keyframe: the LiDAR scan at ``t_us`` and each radar's sweeps (oldest first)."""
        token = _token(self.ns, "sample", scene, t_us)
        self.tables["sample"].append(
            {"token": token, "timestamp": int(t_us), "scene_token": scene, "prev": "", "next": ""}
        )
        self._scene_samples[scene].append(token)
        self._sample_data(scene, token, self.LIDAR, t_us, ego_pose,
                          np.ascontiguousarray(lidar, "<f4").tobytes(), True, log_name)
        for channel, sweeps in radar.items():
            for i, (ts, pose, rec) in enumerate(sweeps):
                self._sample_data(scene, token, channel, ts, pose, radar_pcd_bytes(rec),
                                  i == len(sweeps) - 1, log_name)
        return token

    def write(self, map_png: bytes | None = None) -> Path:
        """Link prev/next, fill the scene records and write every table; returns the root."""
        samples = {s["token"]: s for s in self.tables["sample"]}
        for scene in self.tables["scene"]:
            toks = self._scene_samples[scene["token"]]
            for a, b in zip(toks[:-1], toks[1:], strict=True):
                samples[a]["next"], samples[b]["prev"] = b, a
            scene.update(nbr_samples=len(toks), first_sample_token=toks[0] if toks else "",
                         last_sample_token=toks[-1] if toks else "")
        for chain in self._chains.values():
            chain.sort(key=lambda t: self._records[t]["timestamp"])
            for a, b in zip(chain[:-1], chain[1:], strict=True):
                self._records[a]["next"], self._records[b]["prev"] = b, a
        map_token = _token(self.ns, "map")
        map_rel = f"maps/{map_token}.png"
        (self.root / "maps").mkdir(parents=True, exist_ok=True)
        (self.root / map_rel).write_bytes(map_png or _blank_png())
        self.tables["map"] = [
            {"token": map_token, "log_tokens": [r["token"] for r in self.tables["log"]],
             "category": "semantic_prior", "filename": map_rel}
        ]  # fmt: skip
        folder = self.root / self.version
        folder.mkdir(parents=True, exist_ok=True)
        for name, rows in self.tables.items():
            (folder / f"{name}.json").write_text(json.dumps(rows, indent=0))
        return self.root


def _blank_png() -> bytes:
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.new("L", (8, 8)).save(buf, format="png")
    return buf.getvalue()
