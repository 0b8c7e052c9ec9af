"""Readers for nuScenes' LIDAR_TOP ``.pcd.bin`` and radar ``.pcd`` (PCD v0.7 binary) files."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mpr.data.readers import read_float32_records
from mpr.errors import DatasetError

LIDAR_FIELDS: tuple[str, ...] = ("x", "y", "z", "intensity", "ring")
RADAR_FIELDS_REQUIRED: tuple[str, ...] = (
    "x", "y", "z", "dyn_prop", "rcs", "vx", "vy", "vx_comp", "vy_comp",
    "ambig_state", "invalid_state", "pdh0",
)  # fmt: skip
_HEADER_KEYS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "POINTS", "DATA")
_OPTIONAL_KEYS = ("VIEWPOINT",)
_MAX_HEADER_LINES = 32
EMPTY_FILE = "empty file"
_NUMPY_TYPES = {
    ("F", 4): "<f4", ("F", 8): "<f8", ("F", 2): "<f2",
    ("I", 1): "i1", ("I", 2): "<i2", ("I", 4): "<i4", ("I", 8): "<i8",
    ("U", 1): "u1", ("U", 2): "<u2", ("U", 4): "<u4", ("U", 8): "<u8",
}  # fmt: skip


def read_lidar_bin(path: str | Path) -> np.ndarray:
    """N x 5 float32 (x, y, z, intensity, ring) from a headerless LIDAR_TOP ``.pcd.bin``."""
    path = Path(path)
    records = read_float32_records(path, 5, "LiDAR file", "float32 x, y, z, intensity, ring")
    pts = records.astype(np.float32)
    _check_finite(path, pts[:, :3])
    return pts


@dataclass(frozen=True)
class PcdHeader:
    """The parsed ASCII header of a PCD file."""

    fields: tuple[str, ...]
    dtype: np.dtype
    points: int
    data: str
    data_offset: int


def parse_pcd_header(path: str | Path, raw: bytes) -> PcdHeader:
    """Parse the header lines of a PCD file held in ``raw``; DatasetError names the problem."""
    values: dict[str, list[str]] = {}
    offset = 0
    for _ in range(_MAX_HEADER_LINES):
        end = raw.find(b"\n", offset)
        if end < 0:
            raise DatasetError(path, "malformed PCD header: no 'DATA' line before end of file")
        try:
            line = raw[offset:end].decode("ascii").strip()
        except UnicodeDecodeError:
            raise DatasetError(
                path, f"malformed PCD header: non-ASCII bytes at offset {offset}"
            ) from None
        offset = end + 1
        if not line or line.startswith("#"):
            continue
        key, *rest = line.split()
        if key not in _HEADER_KEYS + _OPTIONAL_KEYS:
            raise DatasetError(
                path,
                f"malformed PCD header: unknown line '{line[:60]}'; "
                f"valid keys: {', '.join(_HEADER_KEYS + _OPTIONAL_KEYS)}",
            )
        values[key] = rest
        if key == "DATA":
            break
    else:
        raise DatasetError(
            path, f"malformed PCD header: no 'DATA' line in {_MAX_HEADER_LINES} lines"
        )
    missing = [k for k in _HEADER_KEYS if k not in values]
    if missing:
        raise DatasetError(path, f"malformed PCD header: missing {', '.join(missing)} line(s)")
    fields, sizes, types, counts = (values[k] for k in ("FIELDS", "SIZE", "TYPE", "COUNT"))
    if not (len(fields) == len(sizes) == len(types) == len(counts)):
        raise DatasetError(
            path,
            f"malformed PCD header: {len(fields)} FIELDS, {len(sizes)} SIZE, {len(types)} TYPE "
            f"and {len(counts)} COUNT entries (must all match)",
        )
    if any(c != "1" for c in counts):
        raise DatasetError(path, f"unsupported PCD header: COUNT {' '.join(counts)} (only 1s)")
    try:
        width, height, n = (int(values[k][0]) for k in ("WIDTH", "HEIGHT", "POINTS"))
        formats = [_NUMPY_TYPES[(t, int(s))] for t, s in zip(types, sizes, strict=True)]
    except (ValueError, IndexError, KeyError):
        raise DatasetError(
            path,
            f"malformed PCD header: WIDTH/HEIGHT/POINTS must be integers and SIZE/TYPE pairs one "
            f"of {sorted(_NUMPY_TYPES)} (got SIZE {' '.join(sizes)}, TYPE {' '.join(types)})",
        ) from None
    if height != 1 or width < 0 or width * height != n:
        raise DatasetError(
            path,
            f"malformed PCD header: WIDTH {width} x HEIGHT {height} must equal POINTS {n} "
            "with HEIGHT 1",
        )
    data = values["DATA"][0] if values["DATA"] else ""
    if data != "binary":
        raise DatasetError(path, f"unsupported PCD header: DATA '{data}' (only 'binary')")
    dtype = np.dtype({"names": fields, "formats": formats})  # packed: no padding
    return PcdHeader(tuple(fields), dtype, n, data, offset)


#: Parsed headers by their bytes: nuScenes' radar files share a handful of headers (they differ
#: only in WIDTH / POINTS), so most reads skip the parse.
_HEADERS: dict[bytes, PcdHeader] = {}
_HEADERS_MAX = 256


def _header(path: str | Path, raw: bytes) -> PcdHeader:
    data_line = raw.find(b"\nDATA", 0, 4096)
    end = raw.find(b"\n", data_line + 1) if data_line >= 0 else -1
    if end < 0:
        return parse_pcd_header(path, raw)
    key = raw[: end + 1]
    header = _HEADERS.get(key)
    if header is None:
        header = parse_pcd_header(path, raw)
        if header.data_offset == len(key) and len(_HEADERS) < _HEADERS_MAX:
            _HEADERS[key] = header
    return header


def read_radar_pcd(path: str | Path, max_padding: int | None = None) -> np.ndarray:
    """The radar points of a nuScenes ``.pcd`` as a structured array (one record per point).

    Up to ``max_padding`` bytes after the records are padding and ignored (None: anything
    shorter than one record, as real files carry a few); more means the header's POINTS
    undercounts the data, which is an error. A NaN in the first record means an empty cloud
    (as in the devkit).
    """
    try:
        with open(path, "rb") as handle:  # str paths stay str: a Path costs more than the read
            raw = handle.read()
    except OSError as exc:
        raise DatasetError(path, f"cannot read radar file ({exc.strerror or exc})") from exc
    if not raw:
        raise DatasetError(path, EMPTY_FILE)
    header = _header(path, raw)
    missing = [f for f in RADAR_FIELDS_REQUIRED if f not in header.fields]
    if missing:
        raise DatasetError(
            path, f"radar PCD lacks field(s) {', '.join(missing)}; has {' '.join(header.fields)}"
        )
    need = header.points * header.dtype.itemsize
    have = len(raw) - header.data_offset
    if have < need:
        raise DatasetError(
            path,
            f"truncated radar file: POINTS {header.points} x {header.dtype.itemsize} bytes needs "
            f"{need} bytes of data, found {have}",
        )
    limit = header.dtype.itemsize - 1 if max_padding is None else max_padding
    if have - need > limit:
        raise DatasetError(
            path,
            f"PCD header says POINTS {header.points} ({need} bytes of {header.dtype.itemsize}-byte "
            f"records) but {have} bytes of data follow: {have - need} bytes after the records, "
            f"more than the {limit} bytes of padding allowed (does POINTS/WIDTH undercount the "
            "points? radar_max_padding sets the limit)",
        )
    records = np.frombuffer(raw, dtype=header.dtype, count=header.points, offset=header.data_offset)
    if len(records) == 0:
        return records.copy()
    if any(v != v for v in records[:1].tolist()[0]):  # a NaN: the devkit's empty cloud
        return records[:0].copy()
    finite = np.isfinite(records["x"]) & np.isfinite(records["y"]) & np.isfinite(records["z"])
    if not finite.all():
        _check_finite(path, np.stack([records[k] for k in ("x", "y", "z")], axis=1))
    return records.copy()


def _check_finite(path: str | Path, xyz: np.ndarray) -> None:
    bad = ~np.isfinite(xyz).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise DatasetError(
            path, f"{int(bad.sum())} point(s) with NaN/Inf coordinates (first at index {i})"
        )
