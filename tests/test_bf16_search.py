"""The bf16_exact retriever: a bf16 shortlist checked by its error bound gives FAISS flat's
exact answer, and falls back to it when the check fails."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from toys.data import register_toys, toy_recipe, write_toy_dataset

import mpr
from mpr import get_registries
from mpr.evaluation import evaluate
from mpr.evaluation.bf16_search import Bf16ExactIndex
from mpr.evaluation.retrieval import search
from mpr.retrievers import build_retriever
from mpr.validate import build_spec

PREFIX = "bf16toy"


def drive(n: int, dim: int, seed: int, unit: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Descriptors that change smoothly along a drive, and queries near random frames."""
    rng = np.random.default_rng(seed)
    walk = np.cumsum(rng.normal(0, 0.2, (n, dim)), axis=0)
    db = np.sin(walk) + rng.normal(0, 0.1, (n, dim))
    picks = rng.integers(0, n, 60)
    q = db[picks] + rng.normal(0, 0.2, (60, dim))
    if unit:
        db /= np.linalg.norm(db, axis=1, keepdims=True)
        q /= np.linalg.norm(q, axis=1, keepdims=True)
    else:
        db *= rng.uniform(0.5, 2.0, (n, 1))
    return db.astype(np.float32), q.astype(np.float32)


@pytest.mark.parametrize("unit", [True, False])
@pytest.mark.parametrize("k", [1, 10])
def test_it_finds_what_faiss_flat_finds(unit: bool, k: int) -> None:
    db, q = drive(3001, 64, seed=k + 2 * unit, unit=unit)  # not a multiple of the group
    index = Bf16ExactIndex(db, group=16, groups=8)
    assert index.bias is not unit  # rows of one length need no -|x|^2 / 2 column
    dist, rows = index.search(q, k)
    flat = search(db, q, k)
    np.testing.assert_array_equal(rows, flat.indices)
    np.testing.assert_allclose(dist, flat.distances, rtol=1e-4, atol=1e-4)
    assert index.stats.certified > 0.9 * len(q)  # the shortlist answered most queries


def test_the_error_bound_holds_for_every_score() -> None:
    for unit in (True, False):
        db, q = drive(2000, 96, seed=5, unit=unit)
        index = Bf16ExactIndex(db)
        qb = torch.zeros(len(q), index.bf16.shape[1])
        qb[:, :96] = torch.from_numpy(q)
        if index.bias:
            qb[:, 96] = 1.0
        approx = (qb.bfloat16() @ index.bf16[: len(db)].T).double().numpy()
        exact = q.astype(np.float64) @ db.T.astype(np.float64)
        if index.bias:
            exact -= 0.5 * (db.astype(np.float64) ** 2).sum(1)
        bound = index.error_bound(np.linalg.norm(q.astype(np.float64), axis=1))
        assert (np.abs(approx - exact) <= bound[:, None]).all()
        assert np.abs(approx - exact).max() > bound.min() / 20  # the bound is not vacuous


def test_near_ties_the_shortlist_cannot_settle_go_to_faiss_flat() -> None:
    rng = np.random.default_rng(0)
    centre = rng.normal(size=32)
    db = centre + rng.normal(0, 1e-3, (400, 32))  # rows closer together than bf16 resolves
    db /= np.linalg.norm(db, axis=1, keepdims=True)
    q = (db[:20] + rng.normal(0, 1e-4, (20, 32))).astype(np.float32)
    index = Bf16ExactIndex(db.astype(np.float32), group=1, groups=1)
    dist, rows = index.search(q, 1)
    assert index.stats.fallback > 0  # an unchecked shortlist would return wrong rows here
    np.testing.assert_array_equal(rows, search(db.astype(np.float32), q, 1).indices)


def test_the_retriever_from_the_registry_caps_k_and_orders_ties() -> None:
    retriever = build_retriever(get_registries(), {"name": "bf16_exact", "groups": 2})
    db = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]], dtype=np.float32)
    found = retriever.search(db, np.zeros((1, 2), np.float32), 50)
    assert found.indices.tolist() == [[0, 1, 2, 3]]  # equal distances by database row
    db, q = drive(500, 32, seed=1)
    found = retriever.search(db, q, 5)
    np.testing.assert_array_equal(found.indices, search(db, q, 5).indices)


def test_the_index_is_built_once_per_database(monkeypatch: pytest.MonkeyPatch) -> None:
    import mpr.evaluation.bf16_search as bf16_search

    built: list[int] = []
    real = bf16_search.Bf16ExactIndex.__init__

    def counting(self: Bf16ExactIndex, database: np.ndarray, *a: object) -> None:
        built.append(len(database))
        real(self, database, *a)

    monkeypatch.setattr(bf16_search.Bf16ExactIndex, "__init__", counting)
    retriever = build_retriever(get_registries(), {"name": "bf16_exact"})
    db, q = drive(300, 16, seed=3)
    for row in q[:3]:
        retriever.search(db, row[None], 1)  # one query at a time: one index
    assert built == [300]
    db[0] = db[1]  # changed in place: indexed again, and the change is seen
    assert retriever.search(db, db[1][None], 2).indices.tolist() == [[0, 1]]
    grown = np.concatenate([db, q[:1]])
    assert retriever.search(grown, q[:1], 1).indices.tolist() == [[300]]
    assert built == [300, 300, 301]


def test_bad_settings_are_named() -> None:
    with pytest.raises(Exception, match="bf16_exact: group and groups must be >= 1"):
        build_retriever(get_registries(), {"name": "bf16_exact", "group": 0})


def test_mpr_eval_with_it_gives_the_flat_search_metrics_and_says_which_ran(
    tmp_path: Path,
) -> None:
    reg = mpr.get_registries()
    if f"{PREFIX}_dataset" not in reg.datasets:
        register_toys(reg, PREFIX)
    recipe = toy_recipe(write_toy_dataset(tmp_path / "ds", frames=30), tmp_path / "cache",
                        prefix=PREFIX)  # fmt: skip
    recipe.update(device="cpu", eval={"batch_size": 4})
    recipe["data"]["workers"] = 0
    reports = {}
    for name in ("faiss_flat", "bf16_exact"):
        recipe["eval"]["retriever"] = {"name": name}
        spec = build_spec(recipe, reg)
        reports[name] = evaluate(spec, track=False, output_dir=tmp_path / name)
    flat, bf16 = reports["faiss_flat"], reports["bf16_exact"]
    recall = [k for k in flat.metrics() if ".ar" in k]
    assert recall and all(flat.metrics()[k] == bf16.metrics()[k] for k in recall)
    assert bf16.to_dict()["retriever"] == {"name": "bf16_exact"}
    assert bf16.precision_line().endswith("; retriever: bf16_exact")
