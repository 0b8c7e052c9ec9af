"""MulRan split protocols (the reference's ``gen_index.py``), and a generic one.

Sejong (EgoNN regions): test region = within ``test_radius`` (500 m) of any of four centres,
training region = farther than ``test_radius + train_boundary`` (550 m) from every centre.
``part: train``: database = training queries = every Sejong01 and Sejong02 frame in the training
region (the reference trains on both sequences as database and queries at once; a query's own
frame must not count as its positive). ``part: test``: database = Sejong01 frames in the test
region, queries = Sejong02 frames in the test region with a database frame closer than 9 m.
Riverside / DCC (test only): database = sequence 01 greedily subsampled at 1 m / 10 m, queries
= sequence 02 greedily subsampled at the same distance and kept if a database frame is closer
than 9 m / 5 m. Greedy subsampling runs in time order; distances are strict as in the
reference (``dis > d`` keeps, ``dis < r`` is a neighbour). Every named protocol takes the pose
nearest in time to each radar scan, as the reference does; the generic one interpolates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.distance import cdist

from mpr.data.split import SplitFrame, greedy_subsample, has_neighbour

SEJONG_CENTRES: tuple[tuple[float, float], ...] = (
    (345090.0743, 4037591.323),
    (345090.483, 4044700.04),
    (350552.0308, 4041000.71),
    (349252.0308, 4044800.71),
)


@dataclass(frozen=True)
class Protocol:
    """Sequences, distances and (optional) regions of one MulRan protocol."""

    database_sequences: tuple[str, ...]
    query_sequences: tuple[str, ...]
    database_distance: float = 0.0
    query_distance: float = 0.0
    query_radius: float = 9.0
    centres: tuple[tuple[float, float], ...] = ()
    training: bool = False
    pose_sync: str = "nearest"  # the reference's choice: the pose nearest in time


PROTOCOLS: dict[str, Protocol] = {
    "sejong": Protocol(("Sejong01",), ("Sejong02",), centres=SEJONG_CENTRES, training=True),
    "riverside": Protocol(("Riverside01",), ("Riverside02",), 1.0, 1.0, 9.0),
    "dcc": Protocol(("DCC01",), ("DCC02",), 10.0, 10.0, 5.0),
}
GENERIC = "generic"
#: The base of the generic protocol (sequences come from the settings).
GENERIC_PROTOCOL = Protocol((), (), training=True, pose_sync="interpolate")


def _xy(frames: list[SplitFrame]) -> np.ndarray:
    return np.array([(f.x, f.y) for f in frames], dtype=np.float64).reshape(-1, 2)


def in_test_region(xy: np.ndarray, centres: np.ndarray, radius: float) -> np.ndarray:
    """Within ``radius`` (strictly) of any centre."""
    if len(xy) == 0:
        return np.zeros(0, dtype=bool)
    return (cdist(xy, centres) < radius).any(axis=1)


def in_train_region(
    xy: np.ndarray, centres: np.ndarray, radius: float, boundary: float
) -> np.ndarray:
    """Farther than ``radius + boundary`` (strictly) from every centre."""
    if len(xy) == 0:
        return np.zeros(0, dtype=bool)
    return (cdist(xy, centres) > radius + boundary).all(axis=1)


def _greedy(frames: list[SplitFrame], distance: float) -> list[SplitFrame]:
    if distance <= 0 or not frames:
        return list(frames)
    return [frames[i] for i in greedy_subsample(_xy(frames), distance)]


def _where(frames: list[SplitFrame], mask: np.ndarray) -> list[SplitFrame]:
    return [f for f, ok in zip(frames, mask, strict=True) if ok]


def hold_out_tail(
    frames: list[SplitFrame], fraction: float
) -> tuple[list[SplitFrame], list[SplitFrame]]:
    """(kept, held out): the last ``fraction`` of every sequence's frames (in the given time
    order) held out; a frame's sequence is its session (else its id up to the first "/")."""
    if fraction <= 0 or not frames:
        return list(frames), []
    by_sequence: dict[str, list[SplitFrame]] = {}
    for f in frames:
        by_sequence.setdefault(f.session or f.id.split("/", 1)[0], []).append(f)
    kept: list[SplitFrame] = []
    held: list[SplitFrame] = []
    for seq in by_sequence.values():
        cut = len(seq) - int(round(fraction * len(seq)))
        kept += seq[:cut]
        held += seq[cut:]
    return kept, held


def mulran_roles(
    database: list[SplitFrame],
    queries: list[SplitFrame],
    protocol: Protocol,
    part: str,
    test_radius: float,
    train_boundary: float,
    val_fraction: float = 0.0,
) -> dict[str, list[SplitFrame]]:
    """The roles of ``part`` ("train" | "test") from the database and query sequences' frames
    (each in time order).

    ``val_fraction`` (train part): the last fraction of each query sequence's frames (in time)
    are held out as validation queries: neither training queries nor database frames, and kept
    only where a database frame is closer than the protocol's query radius.
    """
    centres = np.array(protocol.centres, dtype=np.float64).reshape(-1, 2)
    if part == "train":
        if len(centres):
            inside = in_train_region(_xy(database), centres, test_radius, train_boundary)
            database = _where(database, inside)
            inside = in_train_region(_xy(queries), centres, test_radius, train_boundary)
            queries = _where(queries, inside)
        queries, held_out = hold_out_tail(queries, val_fraction)
        pool = database + queries
        db = _greedy(pool, protocol.database_distance)
        radius = float(np.nextafter(protocol.query_radius, 0.0))
        val = _where(held_out, has_neighbour(_xy(held_out), _xy(db), radius)) if db else []
        return {"database": db, "train_query": pool, "val_query": val, "test_query": []}
    if len(centres):
        database = _where(database, in_test_region(_xy(database), centres, test_radius))
        queries = _where(queries, in_test_region(_xy(queries), centres, test_radius))
    db = _greedy(database, protocol.database_distance)
    qs = _greedy(queries, protocol.query_distance)
    radius = float(np.nextafter(protocol.query_radius, 0.0))
    keep = has_neighbour(_xy(qs), _xy(db), radius)
    return {
        "database": db,
        "train_query": [],
        "val_query": [],
        "test_query": _where(qs, keep),
    }
