"""Rendered views on disk: one sensor's image of one frame under one view, kept in a folder so
that other processes (a study's workers, a resumed study) read it instead of rendering again.

Layout under the folder::

    <hash of the group key>/
        key.json          the group key, for people (view key, seed, prepared entry)
        <frame id>.f32z   the image that rendering would give: float32 C x H x W (the
                          representation's output shape), zlib-compressed (level 1)

A group is everything of a key but the frame id. Files are written through a temporary name
and renamed into place, so a reader never sees half a file; one that does not load (or has
the wrong size) counts as missing and is rendered again. A write that fails (a full disk, a
read-only folder) warns once and the store goes on in memory only: nothing is lost but time.
On the study town a LiDAR polar BEV compresses 15 to 70 times (most cells are empty), a radar
one 1.45 times.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
import zlib
from collections.abc import Hashable, Sequence
from pathlib import Path

import numpy as np

from .safeio import atomic_write, remove_orphans

FORMAT = "mpr-rendered-views 2"
#: the store's folder in a study's output folder
VIEWS_DIR = "views"


def _group_name(group: Sequence[Hashable]) -> str:
    return hashlib.sha1(repr((FORMAT, *group)).encode()).hexdigest()[:16]


def _frame_name(frame_id: str) -> str:
    """A file name for a frame id (ids hold '/'); distinct ids give distinct names."""
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in frame_id)
    digest = hashlib.sha1(frame_id.encode()).hexdigest()[:8]
    return f"{safe}-{digest}.f32z"


class ViewStore:
    """Images by (group key, frame id) in ``folder`` (created when first written)."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.writable = True
        self.reads = 0
        self.writes = 0
        self._written: set[tuple] = set()  # groups whose folder and key.json this wrote

    def _group(self, group: tuple, create: bool) -> Path:
        path = self.folder / _group_name(group)
        if create and group not in self._written:
            path.mkdir(parents=True, exist_ok=True)
            remove_orphans(path)
            text = json.dumps([str(g) for g in group]).encode()
            atomic_write(path / "key.json", lambda fh: fh.write(text), durable=False)
            self._written.add(group)
        return path

    def get(self, group: tuple, frame_id: str, shape: Sequence[int]) -> np.ndarray | None:
        """The stored image, or None when it is missing or is not a float32 ``shape`` array."""
        path = self._group(group, create=False) / _frame_name(frame_id)
        try:
            data = zlib.decompress(path.read_bytes())
        except (OSError, zlib.error):
            return None
        if len(data) != 4 * math.prod(shape):
            return None
        self.reads += 1
        return np.frombuffer(data, np.float32).reshape(tuple(shape)).copy()

    def put(self, group: tuple, frame_id: str, image: np.ndarray) -> None:
        """Keep ``image``; a failing write stops further writes (with one warning)."""
        if not self.writable:
            return
        try:
            folder = self._group(group, create=True)
            data = zlib.compress(np.ascontiguousarray(image, np.float32).tobytes(), 1)
            atomic_write(folder / _frame_name(frame_id), lambda fh: fh.write(data),
                         durable=False)
            self.writes += 1
        except OSError as exc:
            self.writable = False
            print(f"warning: rendered views are no longer kept in {self.folder} ({exc}); "
                  "they are rendered again where needed", file=sys.stderr, flush=True)
