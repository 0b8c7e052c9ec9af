"""The descriptor memo: evaluations of one network inside ``remembered_descriptors`` compute
each descriptor once, a weighted twin gets the model's own weighted descriptors bit for bit,
and other weights, views or settings never hit."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from test_evaluate import checkpoint_for, make_recipe, spec, toys, world  # noqa: F401 (fixtures)

import mpr
import mpr.inference
from mpr.evaluation import evaluate
from mpr.evaluation.descriptor_memo import (
    active_memo,
    memo_descriptors,
    network_of,
    remembered_descriptors,
    shared_descriptors,
    source_key,
)
from mpr.evaluation.variants import parse_weather, variant_memo_key, variant_view, weather_variant
from mpr.views import View, ViewImages

WEATHER = "evaltest_dropout:fraction=0.6"


@pytest.fixture
def calls(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """The frame count of every descriptor computation (``compute_descriptors`` goes through
    ``compute_branch_descriptors`` too)."""
    seen: list[int] = []
    original = mpr.inference.compute_branch_descriptors

    def counting(model: Any, source: Any, ids: Any, *args: Any, **kwargs: Any) -> Any:
        seen.append(len(list(ids)))
        return original(model, source, ids, *args, **kwargs)

    monkeypatch.setattr(mpr.inference, "compute_branch_descriptors", counting)
    return seen


def two_branch_recipe(world: Path, tmp: Path, **eval_settings: Any) -> dict:  # noqa: F811
    recipe = make_recipe(world, tmp)
    recipe["branches"]["aux"] = {"inputs": ["lidar"],
                                 "aggregator": {"name": "evaltest_project", "dim": 24}}
    recipe["descriptor"] = ["main", "aux"]
    recipe["eval"].update(eval_settings)
    return recipe


def weighted(recipe: dict, weight: float = 0.3) -> dict:
    branches = {**recipe["branches"], "main": {**recipe["branches"]["main"], "weight": weight}}
    return {**recipe, "branches": branches}


def run(recipe: dict, ckpt: Path, out: Path) -> Any:
    return evaluate(spec(recipe), checkpoint=ckpt, rotate=[60], weather=[WEATHER], splits=["A"],
                    track=False, output_dir=out)


def same_results(a: Any, b: Any) -> None:
    assert a.metrics() == b.metrics()
    for x, y in zip(a.results, b.results, strict=True):
        assert x.key == y.key
        assert np.array_equal(x.neighbours.indices, y.neighbours.indices)
        assert np.array_equal(x.neighbours.distances, y.neighbours.distances)


def test_the_same_checkpoint_evaluated_twice_computes_its_descriptors_once(
        world: Path, tmp_path: Path, calls: list[int]) -> None:  # noqa: F811
    recipe = two_branch_recipe(world, tmp_path, database_rotations=[60])
    ckpt = checkpoint_for(recipe, tmp_path / "model.pt")
    with remembered_descriptors() as memo:
        first = run(recipe, ckpt, tmp_path / "first")
        # database, database turned, queries clear, rot 60 and under the weather
        assert len(calls) == 5 and memo.misses == 5 and memo.hits == 0
        again = run(recipe, ckpt, tmp_path / "again")
        assert len(calls) == 5 and memo.hits == 5
        # the database turns are a retrieval setting too: only the turned copy is new
        plain = {**recipe, "eval": {**recipe["eval"], "database_rotations": []}}
        run(plain, ckpt, tmp_path / "plain")
        assert len(calls) == 5
    same_results(first, again)


def test_a_weighted_twin_gets_the_descriptors_the_weighted_model_computes(
        world: Path, tmp_path: Path, calls: list[int]) -> None:  # noqa: F811
    recipe = two_branch_recipe(world, tmp_path)
    ckpt = checkpoint_for(recipe, tmp_path / "model.pt")
    alone = run(weighted(recipe), ckpt, tmp_path / "alone")  # no memo: the model weighs
    computed = len(calls)
    with remembered_descriptors():
        run(recipe, ckpt, tmp_path / "unweighted")
        assert len(calls) == 2 * computed
        twin = run(weighted(recipe), ckpt, tmp_path / "twin")
        assert len(calls) == 2 * computed  # every descriptor came from the unweighted row
    same_results(alone, twin)

    # the descriptors themselves, against the weighted model's forward
    from mpr.data.pipeline import DataPipeline
    from mpr.evaluation.loading import load_model
    from mpr.inference import compute_descriptors

    plain_model, _, _ = load_model(spec(recipe), ckpt)
    heavy_model, heavy_spec, _ = load_model(spec(weighted(recipe)), ckpt)
    assert heavy_model.descriptor_weights == {"main": 0.3}
    pipeline = DataPipeline(heavy_spec, recipe["data"]["test"]["A"])
    variant = weather_variant(parse_weather(WEATHER))
    source = ViewImages(pipeline, variant_view(variant, mpr.get_registries()), 0,
                        memo_key=variant_memo_key(variant))
    ids = [f.id for f in pipeline.split.test_query]

    def gather(compute: Any) -> np.ndarray:
        return compute(ids)

    with remembered_descriptors():
        memo_descriptors(network_of(plain_model), plain_model, source, ids, 4, "cpu", "fp32",
                         gather, lambda: None)
        count = len(calls)
        got = memo_descriptors(network_of(heavy_model), heavy_model, source, ids, 4, "cpu",
                               "fp32", gather, lambda: None)
        assert len(calls) == count
    want = compute_descriptors(heavy_model, source, ids, 4, "cpu", "fp32")
    assert got is not None and got.dtype == np.float32
    assert np.array_equal(got, want)
    unweighted = compute_descriptors(plain_model, source, ids, 4, "cpu", "fp32")
    assert not np.array_equal(got, unweighted)
    assert np.array_equal(got[:, 48:], unweighted[:, 48:])  # aux is weighted 1


def test_other_weights_views_or_settings_never_hit(
        world: Path, tmp_path: Path, calls: list[int]) -> None:  # noqa: F811
    from mpr.checkpoint import load_checkpoint, save_checkpoint
    from mpr.data.pipeline import DataPipeline

    recipe = two_branch_recipe(world, tmp_path)
    ckpt = checkpoint_for(recipe, tmp_path / "model.pt")
    doc = load_checkpoint(ckpt)
    doc["model"] = {k: v + 1e-3 if v.is_floating_point() else v for k, v in doc["model"].items()}
    other = save_checkpoint(tmp_path / "other.pt", doc)
    with remembered_descriptors() as memo:
        run(recipe, ckpt, tmp_path / "one")
        computed = len(calls)
        run(recipe, other, tmp_path / "other")  # another checkpoint: nothing is shared
        assert len(calls) == 2 * computed and memo.hits == 0
        batch = {**recipe, "eval": {**recipe["eval"], "batch_size": 3}}
        run(batch, ckpt, tmp_path / "batch")
        assert len(calls) == 3 * computed and memo.hits == 0

    pipeline = DataPipeline(spec(recipe), recipe["data"]["test"]["A"])
    cartesian = DataPipeline(spec(make_recipe(world, tmp_path, "evaltest_cartesian")),
                             recipe["data"]["test"]["A"])
    dropout = variant_view(weather_variant(parse_weather(WEATHER)), mpr.get_registries())
    keys = [source_key(pipeline), source_key(cartesian),
            source_key(ViewImages(pipeline, View(angle=1.0))),
            source_key(ViewImages(pipeline, View(angle=2.0))),
            source_key(ViewImages(pipeline, dropout, 0, memo_key="drop")),
            source_key(ViewImages(pipeline, dropout, 1, memo_key="drop")),
            source_key(ViewImages(pipeline, dropout, 0, memo_key="drop more"))]
    assert len(set(keys)) == len(keys)
    assert source_key(ViewImages(pipeline, View())) == source_key(pipeline)
    turn = View(angle=1.0)  # without augmentations the seed plays no part
    assert source_key(ViewImages(pipeline, turn, 0, "t")) == source_key(
        ViewImages(pipeline, turn, 1, "t"))
    assert source_key(ViewImages(pipeline, dropout, 0)) is None  # unnamed augmentations
    # the network: the retrieval weights play no part in its digest; its weights and
    # descriptor layout do
    first = network_of(build(recipe))
    assert network_of(build(recipe)).digest == first.digest
    assert network_of(build(weighted(recipe))).digest == first.digest
    assert network_of(build(weighted(recipe))).weights == (("main", 0.3),)
    assert network_of(build({**recipe, "descriptor": ["aux", "main"]})).digest != first.digest
    changed = build(recipe)
    with torch.no_grad():
        changed.aggregators["aux"].fc.weight[0, 0] += 1.0
    assert network_of(changed).digest != first.digest


def build(recipe: dict) -> Any:
    from mpr.model import build_model

    return build_model(spec(recipe))


def test_without_the_block_nothing_is_kept(
        world: Path, tmp_path: Path, calls: list[int],  # noqa: F811
        monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib

    module = importlib.import_module("mpr.evaluation.evaluate")  # the module, not the function

    def no_digest(*_: Any) -> Any:
        raise AssertionError("outside the block the weights are not hashed")

    monkeypatch.setattr(module, "network_of", no_digest)
    recipe = two_branch_recipe(world, tmp_path)
    ckpt = checkpoint_for(recipe, tmp_path / "model.pt")
    assert active_memo() is None
    first = run(recipe, ckpt, tmp_path / "first")
    computed = len(calls)
    second = run(recipe, ckpt, tmp_path / "second")
    assert len(calls) == 2 * computed
    same_results(first, second)


def test_the_memo_keeps_within_its_bound_and_blocks_share_the_outer_one(
        world: Path, tmp_path: Path, calls: list[int]) -> None:  # noqa: F811
    recipe = two_branch_recipe(world, tmp_path)
    ckpt = checkpoint_for(recipe, tmp_path / "model.pt")
    with remembered_descriptors(max_bytes=0) as memo:
        run(recipe, ckpt, tmp_path / "one")
        computed = len(calls)
        run(recipe, ckpt, tmp_path / "two")
        assert len(calls) == 2 * computed and memo.bytes == 0
    with shared_descriptors() as outer, shared_descriptors() as inner:
        assert inner is outer and active_memo() is outer
    assert active_memo() is None


TORCHRUN_SCRIPT = """
import json
import sys
import tempfile

import mpr
from toys.data import register_toys

from mpr import distributed
from mpr.evaluation import evaluate
from mpr.evaluation.descriptor_memo import remembered_descriptors
from mpr.validate import build_spec

registries = mpr.get_registries()
register_toys(registries)
recipes = json.loads(open(sys.argv[1]).read())
distributed.init("gloo", "cpu")
with remembered_descriptors() as memo, tempfile.TemporaryDirectory() as out:
    for n, recipe in enumerate(recipes):
        report = evaluate(build_spec(recipe, registries), output_dir=f"{out}/{n}", track=False)
if distributed.is_main():
    print(json.dumps({"metrics": report.metrics(), "hits": memo.hits, "misses": memo.misses}))
distributed.teardown()
"""


@pytest.mark.slow
def test_under_torchrun_the_gathered_descriptors_are_kept(tmp_path: Path) -> None:
    import json
    import os
    import subprocess
    import sys

    from test_ddp_eval import free_port
    from toys.data import register_toys, toy_recipe, write_toy_dataset

    from mpr.validate import build_spec

    root = write_toy_dataset(tmp_path / "ds", frames=60)
    recipe = toy_recipe(root, tmp_path / "cache")
    recipe["tracking"] = {"enabled": False}
    recipe["branches"]["lid"] = {"inputs": ["lidar"], "aggregator": {"name": "toy_agg"}}
    recipe["descriptor"] = ["fusion", "lid"]
    twin = {**recipe, "branches": {**recipe["branches"],
                                   "fusion": {**recipe["branches"]["fusion"], "weight": 0.3}}}
    registries = mpr.get_registries()
    if "toy_dataset" not in registries.datasets:
        register_toys(registries)
    alone = evaluate(build_spec(twin, registries), output_dir=tmp_path / "one", track=False)
    (tmp_path / "recipes.json").write_text(json.dumps([recipe, twin]))
    (tmp_path / "run.py").write_text(TORCHRUN_SCRIPT)
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc-per-node=2",
           "--master-addr=127.0.0.1", f"--master-port={free_port()}", str(tmp_path / "run.py"),
           str(tmp_path / "recipes.json")]
    done = subprocess.run(cmd, cwd=tmp_path, env={**os.environ, "OMP_NUM_THREADS": "1"},
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    two = json.loads(done.stdout)
    assert two["misses"] > 0 and two["hits"] == two["misses"]  # the twin computed nothing
    assert two["metrics"] == pytest.approx(alone.metrics())
