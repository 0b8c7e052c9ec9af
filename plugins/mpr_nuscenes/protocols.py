"""nuScenes split protocols: the AutoPlace day cut, and imports of published index files.

Day-cut protocol (AutoPlace; used for Boston Seaport, Singapore OneNorth and Queenstown, and
for any location with its own cut): keyframes of one location in version order, scene-table
order, then sample order; the first and last ``edge`` samples of every scene are dropped;
day = (t - t_min) / 86400 s with t_min over all of the location's keyframes. day < cut:
database = greedy subsampling at ``database_distance``, training queries = the rest; day >= cut:
queries. Queries of both kinds need a database frame closer than ``query_radius`` (strictly,
as AutoPlace's ``dis < 9``). Validation = a random ``val_fraction`` of the late queries drawn as
AutoPlace draws it: ``np.random.seed(seed); np.random.choice(n, int(n * fraction),
replace=False)``; the remaining test queries keep their order.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mpr.data.split import SplitFrame, greedy_subsample, has_neighbour
from mpr.errors import DatasetError

SECONDS_PER_DAY = 86400.0
INDEX_ROLES: dict[str, tuple[str, ...]] = {
    # role -> accepted file names: AutoPlace's CSVs, then LRFusionPR's copies as .npy
    "database": ("database.csv", "bs_db.npy"),
    "train_query": ("train.csv", "bs_train_query.npy"),
    "val_query": ("val.csv", "bs_val_query.npy"),
    "test_query": ("test.csv", "bs_test_query.npy"),
}


@dataclass(frozen=True)
class Protocol:
    """A named nuScenes protocol: location, day cut, validation share, training or test only."""

    location: str
    day_cut: float
    val_fraction: float
    training: bool


PROTOCOLS: dict[str, Protocol] = {
    "boston-seaport": Protocol("boston-seaport", 105.0, 0.2, True),
    "singapore-onenorth": Protocol("singapore-onenorth", 30.0, 0.0, False),
    "singapore-queenstown": Protocol("singapore-queenstown", 15.0, 0.0, False),
}
GENERIC = "generic"


def strict_neighbour(query_xy: np.ndarray, db_xy: np.ndarray, radius: float) -> np.ndarray:
    """Has each query a database frame closer than ``radius`` (strictly)?"""
    return has_neighbour(query_xy, db_xy, float(np.nextafter(radius, 0.0)))


def autoplace_validation(n: int, fraction: float, seed: int) -> np.ndarray:
    """Indices of the validation queries among ``n``, in AutoPlace's draw order."""
    size = int(n * fraction)
    if size <= 0:
        return np.zeros(0, dtype=np.int64)
    return np.random.RandomState(seed).choice(n, size=size, replace=False).astype(np.int64)


def day_cut_roles(
    frames: list[SplitFrame],
    days: np.ndarray,
    usable: np.ndarray,
    day_cut: float,
    database_distance: float,
    query_radius: float,
    val_fraction: float,
    val_seed: int,
    training: bool,
) -> dict[str, list[SplitFrame]]:
    """The four roles of a day-cut protocol over ``frames`` (``usable``: not an edge sample)."""
    xy = np.array([(f.x, f.y) for f in frames], dtype=np.float64).reshape(-1, 2)
    early = np.flatnonzero(usable & (days < day_cut))
    late = np.flatnonzero(usable & (days >= day_cut))
    db = early[greedy_subsample(xy[early], database_distance)] if len(early) else early
    db_xy = xy[db]
    train = np.setdiff1d(early, db) if training else np.zeros(0, dtype=np.int64)
    train = train[strict_neighbour(xy[train], db_xy, query_radius)]
    late = late[strict_neighbour(xy[late], db_xy, query_radius)]
    val_pick = autoplace_validation(len(late), val_fraction, val_seed)
    test_mask = np.ones(len(late), dtype=bool)
    test_mask[val_pick] = False
    return {
        "database": [frames[i] for i in db],
        "train_query": [frames[i] for i in train],
        "val_query": [frames[i] for i in late[val_pick]],
        "test_query": [frames[i] for i in late[test_mask]],
    }


def read_index_rows(path: Path) -> np.ndarray:
    """K x 3 float64 rows (frame index, x, y) of one AutoPlace CSV or LRFusionPR ``.npy``."""
    try:
        if path.suffix == ".npy":
            rows = np.asarray(np.load(path, allow_pickle=False), dtype=np.float64)
        else:
            with path.open(newline="") as fh:
                reader = csv.DictReader(fh)
                missing = {"index", "x", "y"} - set(reader.fieldnames or ())
                if missing:
                    raise DatasetError(
                        path,
                        f"index CSV lacks column(s) {', '.join(sorted(missing))}; "
                        "expected header 'index,x,y'",
                    )
                rows = np.array(
                    [(float(r["index"]), float(r["x"]), float(r["y"])) for r in reader],
                    dtype=np.float64,
                )
    except DatasetError:
        raise
    except (OSError, ValueError) as exc:
        raise DatasetError(path, f"not a readable index file ({exc})") from exc
    rows = rows.reshape(-1, rows.shape[-1] if rows.ndim == 2 else 3)
    if rows.shape[1] < 3:
        raise DatasetError(path, f"index rows need (index, x, y); got {rows.shape[1]} columns")
    return rows[:, :3]


def imported_roles(
    folder: Path, frames: list[SplitFrame], tolerance: float = 0.05
) -> dict[str, list[SplitFrame]]:
    """Roles from published index files in ``folder``.

    ``index`` counts frames in AutoPlace's order (the location's keyframes of v1.0-trainval,
    then v1.0-test, every scene from its first sample, edges included): the order of
    ``frames``. Each row's x, y must match that frame within ``tolerance`` metres, which
    catches a different version set or table order.
    """
    if not folder.is_dir():
        raise DatasetError(folder, "autoplace_index must be a folder of index files")
    out: dict[str, list[SplitFrame]] = {}
    for role, names in INDEX_ROLES.items():
        path = next((folder / n for n in names if (folder / n).is_file()), None)
        if path is None:
            if role == "train_query" or role == "val_query":
                out[role] = []
                continue
            raise DatasetError(folder, f"no {' or '.join(names)} for the {role} role")
        rows = read_index_rows(path)
        picked: list[SplitFrame] = []
        for row_no, (index, x, y) in enumerate(rows):
            i = int(index)
            if not 0 <= i < len(frames):
                raise DatasetError(
                    path,
                    f"row {row_no + 1}: index {i} outside 0..{len(frames) - 1} "
                    "(does 'versions' list the versions the index was made from?)",
                )
            f = frames[i]
            if abs(f.x - x) > tolerance or abs(f.y - y) > tolerance:
                raise DatasetError(
                    path,
                    f"row {row_no + 1}: index {i} is at ({x:.2f}, {y:.2f}) but frame "
                    f"{f.id} is at ({f.x:.2f}, {f.y:.2f}); the index was made from other tables",
                )
            picked.append(f)
        out[role] = picked
    return out
