"""A MulRan-format writer: Ouster ``.bin`` scans, Navtech polar ``.png`` images, poses, stamps.

Usage::

    w = MulRanWriter(root, "Sim01")
    w.add_pose(stamp_ns, x, y, yaw)          # base_link in the map (UTM-like) frame
    w.add_ouster(stamp_ns, points)            # (64 * columns) x 4 float32, column-major
    w.add_radar(stamp_ns, png_bytes_or_image) # rows = range bins, columns = 400 azimuths
    w.close()

Files: ``<root>/<seq>/global_pose.csv`` and ``<root>/<seq>/sensor_data/{data_stamp.csv,
ouster_front_stamp.csv, navtech_top_stamp.csv, gps.csv, Ouster/<ns>.bin, radar/polar/<ns>.png}``.
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
from PIL import Image


def polar_png_bytes(image: np.ndarray, compress_level: int = 6) -> bytes:
    """An 8-bit grayscale PNG of ``image`` (rows = range bins, columns = azimuths)."""
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image, np.uint8), mode="L").save(
        buf, format="png", compress_level=compress_level
    )
    return buf.getvalue()


class MulRanWriter:
    """Writes one MulRan sequence folder."""

    def __init__(self, root: str | Path, sequence: str) -> None:
        self.seq = Path(root) / sequence
        self.data = self.seq / "sensor_data"
        (self.data / "Ouster").mkdir(parents=True, exist_ok=True)
        (self.data / "radar" / "polar").mkdir(parents=True, exist_ok=True)
        self.poses: list[tuple[int, float, float, float]] = []
        self.ouster: list[int] = []
        self.radar: list[int] = []

    def add_pose(self, stamp_ns: int, x: float, y: float, yaw: float) -> None:
        self.poses.append((int(stamp_ns), float(x), float(y), float(yaw)))

    def add_ouster(self, stamp_ns: int, points: np.ndarray) -> Path:
        """A scan of ``beams * columns`` x 4 float32 points (x, y, z, intensity), column-major."""
        path = self.data / "Ouster" / f"{int(stamp_ns)}.bin"
        path.write_bytes(np.ascontiguousarray(points, "<f4").tobytes())
        self.ouster.append(int(stamp_ns))
        return path

    def add_radar(self, stamp_ns: int, image: np.ndarray | bytes) -> Path:
        """A polar image (rows = range bins, columns = azimuths) or its PNG bytes."""
        path = self.data / "radar" / "polar" / f"{int(stamp_ns)}.png"
        path.write_bytes(image if isinstance(image, bytes) else polar_png_bytes(image))
        self.radar.append(int(stamp_ns))
        return path

    def close(self, latlon_origin: tuple[float, float] = (36.5, 127.3)) -> Path:
        """Write the pose and stamp files; returns the sequence folder."""
        poses = sorted(self.poses)
        lines = []
        for t, x, y, yaw in poses:
            c, s = math.cos(yaw), math.sin(yaw)
            vals = [c, -s, 0.0, x, s, c, 0.0, y, 0.0, 0.0, 1.0, 0.0]
            lines.append(f"{t}," + ",".join(repr(float(v)) for v in vals))
        (self.seq / "global_pose.csv").write_text("\n".join(lines) + "\n")
        (self.data / "ouster_front_stamp.csv").write_text(
            "".join(f"{t}\n" for t in sorted(self.ouster))
        )
        (self.data / "navtech_top_stamp.csv").write_text(
            "".join(f"{t}\n" for t in sorted(self.radar))
        )
        # GPS fixes at the pose stamps (latitude / longitude of a local tangent plane).
        lat0, lon0 = latlon_origin
        x0, y0 = (poses[0][1], poses[0][2]) if poses else (0.0, 0.0)
        gps = []
        for t, x, y, _ in poses[::10]:
            lat = lat0 + (y - y0) / 111_132.0
            lon = lon0 + (x - x0) / (111_320.0 * math.cos(math.radians(lat0)))
            gps.append(f"{t},{lat:.9f},{lon:.9f},40.0,1.0,0,0,0,1.0,0,0,0,4.0")
        (self.data / "gps.csv").write_text("\n".join(gps) + ("\n" if gps else ""))
        events = (
            [(t, "ouster") for t in self.ouster]
            + [(t, "radar") for t in self.radar]
            + [(t, "gps") for t, *_ in poses[::10]]
        )
        (self.data / "data_stamp.csv").write_text(
            "".join(f"{t},{name}\n" for t, name in sorted(events))
        )
        return self.seq
