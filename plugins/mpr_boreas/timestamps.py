"""Boreas timestamps: file stems and ``GPSTime`` are UNIX time in us (16 digits) or ns (19)."""

from __future__ import annotations

import os
from pathlib import Path

#: Values at or above this are nanoseconds (1e17 ns is 1973; 1e17 us is year 5000).
NS_THRESHOLD = 10**17


def to_ns(value: int) -> int:
    """A us or ns UNIX stamp as integer nanoseconds."""
    return value if value >= NS_THRESHOLD else value * 1000


def stem_ns(name: str, suffix: str) -> int | None:
    """The ns stamp of ``<16 or 19 digits><suffix>``, else None."""
    if not name.endswith(suffix):
        return None
    stem = name[: -len(suffix)]
    if not stem.isdigit() or len(stem) not in (16, 19):
        return None
    return to_ns(int(stem))


def stamped_files(folder: Path, suffix: str) -> tuple[dict[int, Path], list[str]]:
    """(ns stamp -> file, names with the suffix whose stem is not a 16/19-digit stamp)."""
    found: dict[int, Path] = {}
    odd: list[str] = []
    with os.scandir(folder) as entries:
        for entry in entries:
            t = stem_ns(entry.name, suffix)
            if t is not None:
                found[t] = Path(entry.path)
            elif entry.name.endswith(suffix):
                odd.append(entry.path)
    return found, sorted(odd)
