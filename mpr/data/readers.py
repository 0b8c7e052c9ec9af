"""Readers of plain binary files shared by dataset plugins."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import DatasetError


def read_float32_records(path: str | Path, width: int, what: str, layout: str) -> np.ndarray:
    """The N x ``width`` little-endian float32 records of a headerless file (a read-only view).

    ``what`` names the file in errors (e.g. "scan"), ``layout`` lists a record's values; a
    file that cannot be read or is not a whole number of records raises ``DatasetError``.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise DatasetError(path, f"cannot read {what} ({exc.strerror or exc})") from exc
    record = 4 * width
    if len(raw) % record:
        raise DatasetError(
            path,
            f"truncated {what}: {len(raw)} bytes is not a whole number of {record}-byte points "
            f"({layout})",
        )
    return np.frombuffer(raw, dtype="<f4").reshape(-1, width)
