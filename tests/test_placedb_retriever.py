"""PlaceDatabase searches with the recipe's retriever (as ``mpr eval``) and keeps it on disk."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mpr_scancontext.distance import shift_distances

from mpr.api import PlaceModel, load
from mpr.placedb import INDEX_FILE, META_FILE, PlaceDatabase, PlaceDatabaseError

RINGS, SECTORS = 20, 60


@pytest.fixture(scope="module")
def scan_context() -> PlaceModel:
    return load("methods/scan_context", device="cpu")


def grids(seed: int = 0, n: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """A database of random grids and queries that are its rows turned by whole sectors
    (plus noise): the column-shift distance finds them, L2 on the flat grids mostly not."""
    rng = np.random.default_rng(seed)
    db = rng.uniform(0, 1, size=(n, RINGS, SECTORS)).astype(np.float32)
    picks = [1, 4, 7, 10]
    queries = np.stack([np.roll(db[i], 9 + 13 * j, axis=1) for j, i in enumerate(picks)])
    queries += rng.normal(0, 0.05, queries.shape).astype(np.float32)
    return db, queries


def brute_force_top1(db: np.ndarray, queries: np.ndarray) -> list[int]:
    return [int(np.argmin([shift_distances(q, d).min() for d in db])) for q in queries]


def flat(x: np.ndarray) -> np.ndarray:
    return x.reshape(len(x), -1)


def test_a_scan_context_database_ranks_by_the_column_shift_distance(
    scan_context: PlaceModel,
) -> None:
    db_grids, queries = grids()
    db = PlaceDatabase(scan_context)
    assert db.retriever_config["name"] == "scan_context" and db.index_kind == "scan_context"
    db.add(flat(db_grids))
    found = db.query_batch(flat(queries), k=3)
    top1 = [m[0].index for m in found]
    assert top1 == brute_force_top1(db_grids, queries) == [1, 4, 7, 10]
    # the expected distance is Scan Context's, not squared L2
    best = shift_distances(queries[0], db_grids[1]).min()
    assert found[0][0].distance == pytest.approx(best, abs=1e-5)
    # the test can tell: an L2 database of the same grids gets other top-1s
    l2 = PlaceDatabase(scan_context, index="flat")
    l2.add(flat(db_grids))
    assert [m[0].index for m in l2.query_batch(flat(queries), k=1)] != top1


def test_the_top_1_is_the_one_mpr_eval_gets(scan_context: PlaceModel) -> None:
    from mpr.retrievers import build_retriever, chosen_retriever

    rng = np.random.default_rng(4)
    db_grids = rng.uniform(0, 1, size=(60, RINGS, SECTORS)).astype(np.float32)
    queries = rng.uniform(0, 1, size=(30, RINGS, SECTORS)).astype(np.float32)
    spec = scan_context.spec
    k_eval = max([*spec.eval.recall_at, spec.eval.top_k_saved])
    assert k_eval > 10  # more rows than the recipe's ring-key candidates
    retriever = build_retriever(spec.registries, chosen_retriever(spec.eval))
    evaluated = retriever.search(flat(db_grids), flat(queries), k_eval).indices[:, 0]
    db = PlaceDatabase(scan_context)
    db.add(flat(db_grids))
    for k in (1, 5):
        assert [m[0].index for m in db.query_batch(flat(queries), k=k)] == evaluated.tolist()
    # the candidates matter here: the exhaustive search finds other top-1s
    assert brute_force_top1(db_grids, queries) != evaluated.tolist()


def test_the_exclusion_window_works_with_a_retriever_of_its_own(
    scan_context: PlaceModel,
) -> None:
    db_grids, queries = grids(seed=1)
    db = PlaceDatabase(scan_context)
    db.add(flat(db_grids), stamp=np.arange(len(db_grids), dtype=float))
    # entry 10 (the true match of query 3) is too recent: the next best by shift distance
    found = db.query_batch(flat(queries[3:]), k=2, stamps=[12.0], exclude_recent_s=2.5)[0]
    assert all(m.stamp is not None and m.stamp <= 9.5 for m in found)
    dists = [shift_distances(queries[3], d).min() for d in db_grids[:10]]
    assert found[0].index == int(np.argmin(dists))


def test_save_and_load_keep_the_retriever(scan_context: PlaceModel, tmp_path: Path) -> None:
    db_grids, queries = grids(seed=2)
    db = PlaceDatabase(scan_context)
    db.add(flat(db_grids), id=[f"s{i}" for i in range(len(db_grids))])
    out = db.save(tmp_path / "sc.mprdb")
    meta = json.loads((out / META_FILE).read_text())
    assert meta["retriever"] == {
        "name": "scan_context",
        "rings": 20,
        "sectors": 60,
        "candidates": 10,
    }
    assert not (out / INDEX_FILE).exists()
    back = PlaceDatabase.load(out)  # no model: the retriever comes from meta.json
    assert back.retriever_config == db.retriever_config and back.index_kind == "scan_context"
    assert back.info()["retriever"]["name"] == "scan_context"
    before = [m[0].id for m in db.query_batch(flat(queries), k=1)]
    assert [m[0].id for m in back.query_batch(flat(queries), k=1)] == before
    assert before == [f"s{i}" for i in brute_force_top1(db_grids, queries)]


def test_a_database_saved_without_a_retriever_field_loads_as_faiss_flat(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    x = rng.normal(size=(20, 8)).astype(np.float32)
    db = PlaceDatabase(dim=8)
    assert db.retriever_config == {"name": "faiss_flat"} and db.index_kind == "flat"
    db.add(x)
    out = db.save(tmp_path / "old.mprdb")
    meta = json.loads((out / META_FILE).read_text())
    del meta["retriever"]  # as written before the field existed
    (out / META_FILE).write_text(json.dumps(meta))
    back = PlaceDatabase.load(out)
    assert back.retriever_config == {"name": "faiss_flat"} and back.index_kind == "flat"
    assert [m[0].index for m in back.query_batch(x[[3, 11]], k=1)] == [3, 11]


def test_bad_retriever_choices_are_named(scan_context: PlaceModel, tmp_path: Path) -> None:
    with pytest.raises(PlaceDatabaseError, match="index 'hnsw' and retriever 'scan_context'"):
        PlaceDatabase(scan_context, index="hnsw", retriever="scan_context")
    with pytest.raises(Exception, match="retriever.*faiss_flat"):
        PlaceDatabase(retriever={"name": "no_such_retriever"})
    db = PlaceDatabase(scan_context)
    db.add(np.zeros((2, RINGS * SECTORS), dtype=np.float32))
    out = db.save(tmp_path / "bad.mprdb")
    meta = json.loads((out / META_FILE).read_text())
    meta["retriever"] = {"name": "scan_context", "rungs": 3}
    (out / META_FILE).write_text(json.dumps(meta))
    with pytest.raises(PlaceDatabaseError, match=r"meta\.json.*no setting 'rungs'"):
        PlaceDatabase.load(out)
