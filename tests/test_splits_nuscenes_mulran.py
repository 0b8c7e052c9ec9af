"""Split protocols of nuScenes and MulRan on synthetic trajectories with known answers."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from fixtures.mulran_writer import write_sequence
from fixtures.nuscenes_writer import NuScenesWriter, radar_records
from mpr_mulran.dataset import MulRanDataset
from mpr_mulran.protocols import PROTOCOLS, SEJONG_CENTRES, Protocol, mulran_roles
from mpr_nuscenes.dataset import NuScenesDataset
from mpr_nuscenes.protocols import autoplace_validation, day_cut_roles, imported_roles

from mpr.data.split import SplitFrame
from mpr.errors import DatasetError

DAY = 86400.0


def frames_at(xs: list[float], ys: list[float] | None = None) -> list[SplitFrame]:
    ys = ys if ys is not None else [0.0] * len(xs)
    return [SplitFrame(f"f{i}", x, y) for i, (x, y) in enumerate(zip(xs, ys, strict=True))]


# ---------------------------------------------------------------- nuScenes day cut
def test_day_cut_greedy_database_and_query_filter() -> None:
    # early: 0, 0.5, 1.2, 1.6, 2.5 m on a line; late: 3 m (has db within 9), 20 m (none)
    frames = frames_at([0.0, 0.5, 1.2, 1.6, 2.5, 3.0, 20.0])
    days = np.array([0, 1, 2, 3, 4, 200, 201], dtype=float)
    usable = np.ones(7, dtype=bool)
    roles = day_cut_roles(frames, days, usable, 105, 1.0, 9.0, 0.0, 12345, True)
    assert [f.id for f in roles["database"]] == ["f0", "f2", "f4"]  # > 1 m from all kept
    assert [f.id for f in roles["train_query"]] == ["f1", "f3"]
    assert [f.id for f in roles["test_query"]] == ["f5"]
    assert roles["val_query"] == []


def test_query_radius_is_strict_and_edges_are_dropped() -> None:
    frames = frames_at([0.0, 9.0, 8.999, 4.0])
    days = np.array([0, 200, 200, 200], dtype=float)
    roles = day_cut_roles(frames, days, np.array([1, 1, 1, 0], bool), 105, 1.0, 9.0, 0, 1, True)
    assert [f.id for f in roles["test_query"]] == ["f2"]  # 9.0 exactly is out; f3 is an edge


def test_validation_is_autoplaces_seeded_draw() -> None:
    n = 50
    frames = frames_at([0.0] + [0.1 * i for i in range(n)])
    days = np.array([0.0] + [200.0] * n)
    roles = day_cut_roles(frames, days, np.ones(n + 1, bool), 105, 1.0, 9.0, 0.2, 12345, True)
    np.random.seed(12345)
    expected = np.random.choice(n, size=int(n * 0.2), replace=False)
    assert [f.id for f in roles["val_query"]] == [f"f{i + 1}" for i in expected]
    rest = sorted(set(range(n)) - set(expected.tolist()))
    assert [f.id for f in roles["test_query"]] == [f"f{i + 1}" for i in rest]
    assert len(autoplace_validation(7, 0.2, 0)) == 1  # int(), not round()


def test_test_only_protocol_has_no_training_queries() -> None:
    frames = frames_at([0.0, 0.5, 3.0])
    roles = day_cut_roles(
        frames, np.array([0.0, 0.0, 50.0]), np.ones(3, bool), 30, 1.0, 9.0, 0.0, 0, False
    )
    assert roles["train_query"] == [] and [f.id for f in roles["test_query"]] == ["f2"]


def _scene_writer(root: Path, version: str, location: str, days: list[float], x0: float):
    writer = NuScenesWriter(root, version)
    for s, day in enumerate(days):
        t0 = 1.5e9 + day * DAY

        def pose(t: float, t0: float = t0) -> tuple[float, float, float]:
            return (x0 + 3.0 * (t - t0), 0.0, 0.0)

        writer.add_scene(
            f"scene-{version[-4:]}-{s}", location, [t0 + 0.5 * i for i in range(7)], pose,
            lambda i: np.ones((3, 5), dtype=np.float32) * 5, lambda ch, t: radar_records(1),
            radar_sweeps=0,
        )  # fmt: skip
    writer.write()


def test_generic_nuscenes_protocol_on_a_written_dataset(tmp_path: Path) -> None:
    # days 0 and 1: database and training; days 40 and 41: queries; 1.5 m per sample
    _scene_writer(tmp_path, "v1.0-trainval", "simworld-town", [0.0, 1.0], 0.0)
    _scene_writer(tmp_path, "v1.0-test", "simworld-town", [40.0, 41.0], 0.3)
    ds = NuScenesDataset(
        root=str(tmp_path), split="generic", location="simworld-town", day_cut=30.0,
        val_fraction=0.5, val_seed=3,
    )  # fmt: skip
    split = ds.split()
    assert split.meta["keyframes"] == 28 and split.meta["edge_dropped"] == 16
    # 2 early scenes x 3 usable samples at x = 3, 4.5, 6: the second scene repeats them
    assert [f.x for f in split.database] == [3.0, 4.5, 6.0]
    assert len(split.train_query) == 3
    assert len(split.val_query) == 3 and len(split.test_query) == 3
    assert {f.session for f in split.database} == {"scene-nval-0"}
    assert split.name == "nuscenes/generic"


def test_importing_published_index_files(tmp_path: Path) -> None:
    frames = frames_at([0.0, 1.0, 2.0, 3.0], [5.0, 5.0, 5.0, 5.0])
    (tmp_path / "database.csv").write_text("index,x,y\n0,0.0,5.0\n2,2.0,5.0\n")
    (tmp_path / "train.csv").write_text("index,x,y\n1,1.0,5.0\n")
    (tmp_path / "val.csv").write_text("index,x,y\n")
    (tmp_path / "test.csv").write_text("index,x,y\n00003,3.0,5.0\n")
    roles = imported_roles(tmp_path, frames)
    assert [f.id for f in roles["database"]] == ["f0", "f2"]
    assert [f.id for f in roles["test_query"]] == ["f3"]
    (tmp_path / "test.csv").write_text("index,x,y\n3,30.0,5.0\n")
    with pytest.raises(DatasetError, match="row 1: index 3 is at") as info:
        imported_roles(tmp_path, frames)
    assert "test.csv" in str(info.value)
    np.save(tmp_path / "bs_test_query.npy", np.array([[3, 3.0, 5.0]], dtype=np.float32))
    (tmp_path / "test.csv").unlink()
    assert [f.id for f in imported_roles(tmp_path, frames)["test_query"]] == ["f3"]


# ---------------------------------------------------------------- MulRan
def test_sejong_regions() -> None:
    cx, cy = SEJONG_CENTRES[0]
    # database: inside (100 m), boundary gap (520 m), training region (600 m)
    db = frames_at([cx + 100, cx + 520, cx + 600], [cy, cy, cy])
    qs = [SplitFrame(f"q{i}", cx + d, cy) for i, d in enumerate([105.0, 130.0, 499.0, 700.0])]
    test = mulran_roles(db, qs, PROTOCOLS["sejong"], "test", 500.0, 50.0)
    assert [f.id for f in test["database"]] == ["f0"]
    assert [f.id for f in test["test_query"]] == ["q0"]  # q1 is 30 m from the database
    train = mulran_roles(db, qs, PROTOCOLS["sejong"], "train", 500.0, 50.0)
    assert [f.id for f in train["database"]] == ["f2", "q3"]
    assert train["database"] == train["train_query"]  # the reference trains on both sequences


def test_riverside_and_dcc_greedy_and_radius() -> None:
    db = frames_at([0.0, 0.6, 1.1, 1.5, 2.3, 40.0])
    qs = [SplitFrame(f"q{i}", x, 0.0) for i, x in enumerate([0.2, 0.9, 1.4, 9.5, 49.0])]
    river = mulran_roles(db, qs, PROTOCOLS["riverside"], "test", 500.0, 50.0)
    assert [f.id for f in river["database"]] == ["f0", "f2", "f4", "f5"]
    assert [f.id for f in river["test_query"]] == ["q0", "q2", "q3"]  # q4: 9 m exactly
    dcc = mulran_roles(db, qs, PROTOCOLS["dcc"], "test", 500.0, 50.0)
    assert [f.id for f in dcc["database"]] == ["f0", "f5"]  # greedy 10 m
    assert [f.id for f in dcc["test_query"]] == ["q0"]  # greedy 10 m then < 5 m: q3 is 9.5 m


def _sequence(root: Path, name: str, x0: float, flat: bool = False) -> None:
    t0 = 1_566_000_000 * 10**9
    radar_ns = [t0 + i * 250_000_000 for i in range(8)]
    write_sequence(
        root, name, radar_ns, radar_ns, radar_ns,
        lambda t: (x0 + 4.0 * (t - t0) / 1e9, 100.0, 0.0),
        lambda i: np.ones((64, 4), dtype=np.float32),
        lambda i: np.zeros((4, 400), dtype=np.uint8),
        flat=flat,
    )  # fmt: skip


def test_generic_mulran_protocol_on_written_sequences(tmp_path: Path) -> None:
    _sequence(tmp_path, "Town01", 0.0)
    _sequence(tmp_path, "Town02", 0.4, flat=True)
    ds = MulRanDataset(
        root=str(tmp_path), split="generic", database_sequences=["Town01"],
        query_sequences=["Town02"], database_distance=2.5, query_radius=1.0, test_centres=[],
    )  # fmt: skip
    split = ds.split()
    assert [f.x for f in split.database] == [0.0, 3.0, 6.0]  # 1 m apart, greedy 2.5 m
    # queries at 0.4 + i m: within 1 m of 0, 3 or 6 -> i = 0, 2, 3, 5, 6
    assert [round(f.x, 1) for f in split.test_query] == [0.4, 2.4, 3.4, 5.4, 6.4]
    assert split.meta["part"] == "test" and split.name == "mulran/generic/test"
    train = MulRanDataset(
        root=str(tmp_path), split="generic", part="train", database_sequences=["Town01"],
        query_sequences=["Town02"], test_centres=[[0.0, 100.0]], test_radius=2.0,
        train_boundary=1.0,
    ).split()  # fmt: skip
    assert min(math.hypot(f.x, f.y - 100.0) for f in train.train_query) > 3.0
    assert len(train.train_query) == 4 + 5  # Town01 x = 4..7, Town02 x = 3.4..7.4


def test_val_fraction_holds_out_the_end_of_each_query_sequence() -> None:
    db = frames_at([0.0, 2.0, 4.0, 6.0, 8.0, 60.0])
    qs = [SplitFrame(f"q{i}", x, 0.0, session="Q") for i, x in enumerate([0.5, 2.5, 4.5, 6.5])]
    qs.append(SplitFrame("q4", 80.0, 0.0, session="Q"))  # held out, but nothing within 9 m
    train = mulran_roles(db, qs, Protocol((), (), training=True), "train", 500.0, 50.0, 0.4)
    assert [f.id for f in train["val_query"]] == ["q3"]
    held = {"q3", "q4"}
    assert not held & {f.id for f in train["train_query"]}  # never trained on
    assert not held & {f.id for f in train["database"]}  # nor retrieved as themselves
    assert len(train["train_query"]) == len(db) + 3
    untouched = mulran_roles(db, qs, Protocol((), (), training=True), "train", 500.0, 50.0)
    assert untouched["val_query"] == [] and len(untouched["train_query"]) == len(db) + 5


def test_val_fraction_is_checked(tmp_path: Path) -> None:
    _sequence(tmp_path, "Town01", 0.0)
    _sequence(tmp_path, "Town02", 0.4)
    common = {"root": str(tmp_path), "split": "generic", "database_sequences": ["Town01"],
              "query_sequences": ["Town02"], "test_centres": []}  # fmt: skip
    with pytest.raises(DatasetError, match=r"val_fraction must be in \[0, 1\), got 1.5"):
        MulRanDataset(**common, part="train", val_fraction=1.5)
    with pytest.raises(DatasetError, match="set part: train"):
        MulRanDataset(**common, part="test", val_fraction=0.2)
    split = MulRanDataset(**common, part="train", val_fraction=0.25).split()
    assert [f.id.split("/")[0] for f in split.val_query] == ["Town02", "Town02"]
    assert split.meta["val_fraction"] == 0.25
