"""The prepared cache: rendered representations as memory-mapped arrays, keyed by settings.

Layout under the cache directory (``data.cache``, default ``.mpr-cache``)::

    <dataset name>-<hash of the dataset config>/
        config.json                  the dataset config (for people; not read back)
        split.json                   the dataset's split (mpr.data.split.Split.save)
        <sensor>-<representation>-<hash of its settings>/
            meta.json                ids (row order), shape, dtype, representation settings
            images.npy               N x C x H x W, float16 (or the representation's cache_dtype)
            rows.jsonl               one line per finished row: id and its source-file stamps

A row counts as done only when ``rows.jsonl`` has a line for it whose source stamps (path,
size, modification time in ns) still match the files on disk. Lines are appended only after
``images.npy`` has been fsync'ed, so a killed prepare never leaves a half-written row marked
done; a torn last line is ignored.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..components import Representation
from ..errors import DatasetError, MprError

CACHE_FORMAT = "mpr-render-cache"
CACHE_VERSION = 1
#: dtypes a representation may ask for through an optional ``cache_dtype`` attribute.
CACHE_DTYPES: tuple[str, ...] = ("float16", "float32", "uint8")
DEFAULT_DTYPE = "float16"
FLOAT16_MAX = float(np.finfo(np.float16).max)

Stamp = tuple[str, int, int]


def _canonical(value: Any) -> Any:
    """A JSON-serialisable, order-independent form of a settings value."""
    if isinstance(value, Mapping):
        return {str(k): _canonical(v) for k, v in sorted(value.items(), key=lambda kv: str(kv[0]))}
    if isinstance(value, (list, tuple)):
        return [_canonical(v) for v in value]
    if isinstance(value, np.ndarray):
        digest = hashlib.sha256(np.ascontiguousarray(value).tobytes()).hexdigest()
        return {"ndarray": list(value.shape), "dtype": str(value.dtype), "sha256": digest}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    if isinstance(value, Path):
        return str(value)
    return repr(value)


def config_hash(value: Any, length: int = 12) -> str:
    """A short stable hash of a JSON-like value (dict key order does not matter)."""
    text = json.dumps(_canonical(value), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:length]


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name) or "_"


def dataset_dir(cache_root: str | Path, dataset_config: Mapping[str, Any]) -> Path:
    """The directory of one dataset config: its split and its rendered entries."""
    name = _safe(str(dataset_config.get("name", "dataset")))
    return Path(cache_root) / f"{name}-{config_hash(dict(dataset_config))}"


def stamp_sources(paths: Iterable[str]) -> list[Stamp]:
    """(absolute path, size, mtime in ns) of each source file; -1, -1 for a missing one."""
    out: list[Stamp] = []
    for p in paths:
        path = os.path.abspath(str(p))
        try:
            st = os.stat(path)
            out.append((path, int(st.st_size), int(st.st_mtime_ns)))
        except OSError:
            out.append((path, -1, -1))
    return out


def stamps_current(stamps: Sequence[Sequence[Any]]) -> bool:
    """Do the recorded stamps still describe the files on disk?"""
    recorded = [(str(p), int(s), int(m)) for p, s, m in stamps]
    return stamp_sources(p for p, _, _ in recorded) == recorded


def representation_dtype(rep: Representation) -> str:
    """The cache dtype of a representation (optional ``cache_dtype`` attribute, else float16)."""
    dtype = str(getattr(rep, "cache_dtype", DEFAULT_DTYPE))
    if dtype not in CACHE_DTYPES:
        raise MprError(
            f"representation {type(rep).__name__}: cache_dtype '{dtype}' is not one of "
            f"{', '.join(CACHE_DTYPES)}"
        )
    return dtype


def entry_key(name: str, rep: Representation) -> dict[str, Any]:
    """Everything that changes an entry's rendered rows."""
    return {
        "representation": name,
        "class": f"{type(rep).__module__}.{type(rep).__qualname__}",
        "settings": _canonical(rep.settings_key()),
        "shape": [int(x) for x in rep.output_shape],
        "dtype": representation_dtype(rep),
    }


def encode_image(image: np.ndarray, dtype: str, where: str) -> np.ndarray:
    """Convert a float32 render to the cache dtype, refusing anything lossy beyond float16."""
    if dtype == "uint8":
        exact = np.all(image == np.round(image))
        if image.size and (image.min() < 0 or image.max() > 255 or not exact):
            raise MprError(f"{where}: cache_dtype uint8 needs integer values in 0..255")
        return image.astype(np.uint8)
    if dtype == "float16" and image.size and np.abs(image).max() > FLOAT16_MAX:
        raise MprError(
            f"{where}: values up to {float(np.abs(image).max()):g} overflow float16; "
            "set cache_dtype = 'float32' on the representation"
        )
    return image.astype(dtype)


@dataclass
class CacheEntry:
    """One (dataset, sensor, representation settings) entry of the prepared cache."""

    path: Path
    ids: list[str]
    shape: tuple[int, int, int]
    dtype: str
    key: dict[str, Any] = field(default_factory=dict)
    _stamps: dict[int, list[Stamp]] | None = field(default=None, repr=False)
    _valid: np.ndarray | None = field(default=None, repr=False)
    _array: np.ndarray | None = field(default=None, repr=False)
    _rows: dict[str, int] | None = field(default=None, repr=False)

    @property
    def images_path(self) -> Path:
        return self.path / "images.npy"

    @property
    def journal_path(self) -> Path:
        return self.path / "rows.jsonl"

    @property
    def rows(self) -> dict[str, int]:
        """id -> row index."""
        if self._rows is None:
            self._rows = {fid: i for i, fid in enumerate(self.ids)}
        return self._rows

    @property
    def row_bytes(self) -> int:
        return int(np.prod(self.shape)) * np.dtype(self.dtype).itemsize

    def data_offset(self) -> int:
        """Byte offset of row 0 in images.npy (after the .npy header)."""
        return int(np.load(self.images_path, mmap_mode="r").offset)

    # ---- opening and creating -------------------------------------------------------------

    @classmethod
    def open_or_create(
        cls, path: Path, ids: Sequence[str], key: Mapping[str, Any], create: bool = True
    ) -> CacheEntry | None:
        """The entry at ``path``; created (all rows pending) when absent or inconsistent."""
        shape = tuple(int(x) for x in key["shape"])
        dtype = str(key["dtype"])
        meta_path = path / "meta.json"
        if meta_path.is_file():
            try:
                meta = json.loads(meta_path.read_text())
                same = (
                    meta.get("format") == CACHE_FORMAT
                    and meta.get("version") == CACHE_VERSION
                    and meta.get("ids") == list(ids)
                    and tuple(meta.get("shape", ())) == shape
                    and meta.get("dtype") == dtype
                )
            except (OSError, ValueError):
                same = False
            if same and (path / "images.npy").is_file():
                return cls(path, list(ids), shape, dtype, dict(key))  # type: ignore[arg-type]
        if not create:
            return None
        return cls.create(path, ids, key)

    @classmethod
    def create(cls, path: Path, ids: Sequence[str], key: Mapping[str, Any]) -> CacheEntry:
        shape = tuple(int(x) for x in key["shape"])
        dtype = str(key["dtype"])
        path.mkdir(parents=True, exist_ok=True)
        for stale in ("meta.json", "rows.jsonl", "images.npy"):
            (path / stale).unlink(missing_ok=True)
        tmp = path / "images.npy.tmp"
        arr = np.lib.format.open_memmap(tmp, mode="w+", dtype=dtype, shape=(len(ids), *shape))
        arr.flush()
        del arr
        tmp.replace(path / "images.npy")
        meta = {
            "format": CACHE_FORMAT,
            "version": CACHE_VERSION,
            **dict(key),
            "shape": list(shape),
            "ids": list(ids),
        }
        tmp_meta = path / "meta.json.tmp"
        tmp_meta.write_text(json.dumps(meta, indent=1))
        tmp_meta.replace(path / "meta.json")  # meta last: its presence means images.npy exists
        return cls(path, list(ids), shape, dtype, dict(key))  # type: ignore[arg-type]

    # ---- the journal of finished rows -----------------------------------------------------

    def read_journal(self) -> dict[int, list[Stamp]]:
        """Row -> source stamps of every finished row (the last line for a row wins)."""
        out: dict[int, list[Stamp]] = {}
        try:
            text = self.journal_path.read_text()
        except OSError:
            return out
        for line in text.splitlines():
            try:
                doc = json.loads(line)
                row, fid = int(doc["row"]), str(doc["id"])
                stamps = [(str(p), int(s), int(m)) for p, s, m in doc["sources"]]
            except (ValueError, KeyError, TypeError):
                continue  # a torn line written when a prepare was killed
            if 0 <= row < len(self.ids) and self.ids[row] == fid:
                out[row] = stamps
        return out

    def append_journal(self, rows: Iterable[tuple[int, Sequence[Stamp]]]) -> None:
        """Record finished rows; call only after their data is on disk (see ``sync_images``)."""
        lines = [
            json.dumps({"row": r, "id": self.ids[r], "sources": [list(s) for s in stamps]})
            for r, stamps in rows
        ]
        if not lines:
            return
        with open(self.journal_path, "a", encoding="utf-8") as fh:
            fh.write("".join(line + "\n" for line in lines))
            fh.flush()
            os.fsync(fh.fileno())
        self._stamps = self._valid = None

    def compact_journal(self) -> None:
        """Rewrite the journal sorted by row, one line per row (atomic)."""
        stamps = self.read_journal()
        tmp = self.journal_path.with_suffix(".jsonl.tmp")
        with open(tmp, "w", encoding="utf-8") as fh:
            for r in sorted(stamps):
                doc = {"row": r, "id": self.ids[r], "sources": [list(s) for s in stamps[r]]}
                fh.write(json.dumps(doc) + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        tmp.replace(self.journal_path)
        self._stamps = self._valid = None

    def sync_images(self) -> None:
        """fsync images.npy: rows written by any process reach the disk."""
        fd = os.open(self.images_path, os.O_RDWR)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)

    # ---- validity and reading ------------------------------------------------------------

    def valid_rows(self, refresh: bool = False) -> np.ndarray:
        """Boolean mask of rows that are done and whose source files are unchanged."""
        if self._valid is None or refresh:
            self._stamps = self.read_journal()
            valid = np.zeros(len(self.ids), dtype=bool)
            for row, stamps in self._stamps.items():
                valid[row] = stamps_current(stamps)
            self._valid = valid
        return self._valid

    def array(self) -> np.ndarray:
        """The memory-mapped N x C x H x W array (read-only)."""
        if self._array is None:
            try:
                self._array = np.load(self.images_path, mmap_mode="r")
            except (OSError, ValueError) as exc:
                raise DatasetError(self.images_path, f"unreadable cache array ({exc})") from exc
        return self._array

    def read(self, rows: Sequence[int] | np.ndarray) -> np.ndarray:
        """float32 images of the given rows, in the given order."""
        rows = np.asarray(rows, dtype=np.int64)
        return np.asarray(self.array()[rows], dtype=np.float32)

    def write_row(self, fd: int, offset: int, row: int, image: np.ndarray) -> None:
        """Write one encoded row with ``pwrite`` through an open descriptor of images.npy."""
        data = np.ascontiguousarray(image, dtype=self.dtype).tobytes()
        if len(data) != self.row_bytes:
            raise MprError(f"{self.path}: row of {len(data)} bytes, expected {self.row_bytes}")
        os.pwrite(fd, data, offset + row * self.row_bytes)

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_array"] = None  # a memmap would be pickled as a full copy
        return state
