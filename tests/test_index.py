"""Using a model: mpr.load, describe, place databases from sessions, queries through the API
and the CLI against mpr eval, calibration, loop-closure mode and the loop example (toys)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from toys import training as toys
from typer.testing import CliRunner

import mpr
from mpr.checkpoint import save_checkpoint
from mpr.cli import app
from mpr.data.split import Split
from mpr.errors import MprError
from mpr.evaluation import evaluate
from mpr.frames import PointCloud
from mpr.indexing import (
    build_database,
    calibrate_on_session,
    open_session,
    query_session,
    revisits,
)
from mpr.model import build_model
from mpr.placedb import PlaceDatabase
from mpr.validate import build_spec

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "loop_closure.py"


class LoopWithQueries(toys.LoopDataset):
    """The toy loop with lap 1 as test queries (mpr eval needs them)."""

    def split(self) -> Split:
        s = super().split()
        s.test_query, s.train_query, s.val_query = s.train_query + s.val_query, [], []
        s.test_query.sort(key=lambda f: f.timestamp)
        return s


class DriveLoop(toys.LoopDataset):
    """One drive round the loop twice: both laps in the database, in time order."""

    def split(self) -> Split:
        s = super().split()
        s.database = sorted(s.database + s.train_query + s.val_query, key=lambda f: f.timestamp)
        s.train_query, s.val_query = [], []
        return s


@pytest.fixture(autouse=True)
def _toys() -> None:
    reg = mpr.get_registries()
    toys.register(reg)
    if "index_loop" not in reg.datasets:
        reg.datasets.register("index_loop", LoopWithQueries, plugin="index-tests")
        reg.datasets.register("index_drive", DriveLoop, plugin="index-tests")


def toy_recipe(tmp: Path) -> dict:
    recipe = toys.recipe(tmp)
    recipe["data"]["test"] = {
        "loop": {"name": "index_loop", "frames": 24},
        "drive": {"name": "index_drive", "frames": 24},
        "other": {"name": "index_drive", "frames": 24, "seed": 3},
    }
    return recipe


@pytest.fixture()
def checkpoint(tmp_path: Path) -> Path:
    """A checkpoint of the toy model with seeded random weights."""
    spec = build_spec(toy_recipe(tmp_path), mpr.get_registries())
    torch.manual_seed(7)
    network = build_model(spec)
    return save_checkpoint(tmp_path / "toy.pt", {"recipe": spec.to_mapping(),
                                                  "model": network.state_dict(), "epoch": 1})


def test_load_reads_a_checkpoint_a_recipe_and_a_run_folder(
    checkpoint: Path, tmp_path: Path
) -> None:
    model = mpr.load(checkpoint, device="cpu")
    assert model.trained and model.epoch == 1 and model.recipe_name == "toy-training"
    assert [s.name for s in model.inputs] == ["lidar", "radar"]
    assert model.contract()["output"] == {"name": "descriptor", "dim": 8, "dtype": "float32",
                                          "parts": {"fusion": 8}}
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "last.pt").write_bytes(checkpoint.read_bytes())
    assert mpr.load(run).trained
    recipe = tmp_path / "toy.yaml"
    recipe.write_text(yaml.safe_dump(toy_recipe(tmp_path)))
    untrained = mpr.load(recipe)
    assert not untrained.trained and untrained.descriptor_dim == 8
    with pytest.raises(MprError, match="neither an MLflow model"):
        mpr.load(tmp_path / "cache" if (tmp_path / "cache").is_dir() else tmp_path)


def test_a_compiled_model_describes_as_the_eager_one(checkpoint: Path) -> None:
    frame = toys.LoopDataset(frames=24).load("0-003")
    want = mpr.load(checkpoint).describe(frame)
    compiled = mpr.load(checkpoint, compile=True)
    got = compiled.describe(frame)
    note = compiled._runner.compile_note
    if "failed" in note:
        pytest.skip(note)
    assert note.startswith("torch.compile") and compiled.compile
    np.testing.assert_allclose(got, want, atol=1e-5)


def test_describe_takes_frames_sensor_dicts_and_point_arrays(checkpoint: Path) -> None:
    model = mpr.load(checkpoint)
    frame = toys.LoopDataset(frames=24).load("0-003")
    d = model.describe(frame)
    assert d.dtype == np.float32 and d.shape == (8,)
    assert np.isclose(np.linalg.norm(d), 1.0, atol=1e-5)  # one L2-normalised part
    sensors = frame.sensors
    as_dict = model.describe({"lidar": sensors["lidar"].points, "radar": sensors["radar"]})
    np.testing.assert_allclose(as_dict, d, atol=1e-6)
    batch = model.describe_batch([frame, frame], batch_size=1)
    np.testing.assert_allclose(batch, np.stack([d, d]), atol=1e-6)
    rendered = model.render(frame)
    np.testing.assert_allclose(model.describe_images(rendered)[0], d, atol=1e-6)
    with pytest.raises(MprError, match="no data for sensor 'radar'"):
        model.describe({"lidar": frame.sensors["lidar"]})
    with pytest.raises(MprError, match="cannot read an array of shape"):
        model.describe({"lidar": np.zeros((4, 2)), "radar": frame.sensors["radar"]})
    with pytest.raises(MprError, match="must be N x 1 x 8 x 16"):
        model.describe_images({"lidar": np.zeros((1, 2, 8, 16)), "radar": rendered["radar"]})
    assert isinstance(model.frame_of({"lidar": PointCloud(np.zeros((3, 3))),
                                      "radar": frame.sensors["radar"]}).sensors["lidar"],
                      PointCloud)


def test_database_from_a_session_answers_like_mpr_eval(checkpoint: Path, tmp_path: Path) -> None:
    model = mpr.load(checkpoint)
    db_session = open_session(model.spec, "loop", "database")
    db = build_database(model, db_session, chunk=5)  # streamed in chunks of 5 frames
    assert len(db) == 24 and db.session["split"] == "loop"
    assert db.descriptors.shape == (24, 8)
    queries = open_session(model.spec, "loop", "queries")
    report = query_session(db, model, queries, k=3)
    found = evaluate(checkpoint=checkpoint, registries=mpr.get_registries(), splits=["loop"],
                     track=False, output_dir=tmp_path / "eval")
    result = found.result("loop")
    db_ids = db_session.ids
    top1 = result.neighbours.indices[:, 0]
    assert [r.top.id for r in report.results] == [db_ids[i] for i in top1]
    assert report.metrics()["ar1"] == pytest.approx(result.metrics.recall[1])
    # the threshold chosen on the same queries is mpr eval's max-F1 threshold
    chosen = calibrate_on_session(db, model, queries)
    assert chosen.f1 == pytest.approx(result.metrics.max_f1)
    assert chosen.distance == pytest.approx(result.metrics.curve.best_threshold)
    assert chosen.source == "loop:test_query"
    # a saved and loaded database answers the same
    back = PlaceDatabase.load(db.save(tmp_path / "map.mprdb"))
    assert back.threshold == db.threshold and back.session == db.session
    assert back.calibration == db.calibration
    np.testing.assert_array_equal(back.descriptors, db.descriptors)
    before = query_session(db, model, queries, k=3)
    again = query_session(back, model, queries, k=3)
    assert [r.matches for r in again.results] == [r.matches for r in before.results]


def test_chunks_and_progress(checkpoint: Path) -> None:
    model = mpr.load(checkpoint)
    session = open_session(model.spec, "loop", "database")
    ticks: list[tuple[int, int]] = []
    small = build_database(model, session, chunk=7, progress=lambda d, t: ticks.append((d, t)))
    whole = build_database(model, session, chunk=1000)
    np.testing.assert_allclose(small.descriptors, whole.descriptors, atol=1e-6)
    assert ticks[-1] == (24, 24) and all(t == 24 for _, t in ticks)
    assert [d for d, _ in ticks] == sorted(d for d, _ in ticks)


def test_loop_closure_mode_on_a_drive_that_revisits_itself(checkpoint: Path) -> None:
    model = mpr.load(checkpoint)
    session = open_session(model.spec, "drive", "database")
    db = build_database(model, session)
    report = query_session(db, model, session, k=2, radius=3.0, exclude_recent_s=500.0)
    lap0 = [r for r in report.results if r.id.startswith("0-")]
    lap1 = [r for r in report.results if r.id.startswith("1-")]
    assert all(not r.matches and not r.revisit for r in lap0)  # nothing old enough yet
    assert all(r.revisit for r in lap1)  # lap 1 passes 1 m outside lap 0
    for r in lap1:  # only scans at least 500 s older are matched
        assert r.matches and all(m.stamp <= r.stamp - 500.0 for m in r.matches)
    m = report.metrics()
    loops = [r for r in report.results if r.loop]
    assert m["loops"] == len(loops) and m["revisits"] == 24
    assert m["true_loops"] == sum(r.correct for r in loops)
    if loops:
        assert m["precision"] == pytest.approx(m["true_loops"] / m["loops"])
    assert m["recall"] == pytest.approx(m["true_loops"] / 24)
    # without the window every scan finds itself
    plain = query_session(db, model, session, k=1, radius=3.0)
    assert all(r.top.id == r.id and r.loop for r in plain.results)


def test_revisits_respect_the_window() -> None:
    db = PlaceDatabase()
    db.add(np.eye(3, dtype=np.float32), pose=[[0, 0, 0], [10, 0, 0], [0, 0.5, 0]],
           stamp=[0.0, 5.0, 50.0])
    seen = revisits(db, np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 0.0]]), [60.0, 60.0, 20.0],
                    radius=1.0, exclude_recent_s=30.0)
    assert seen.tolist() == [True, True, False]  # at 20 s nothing is 30 s old yet
    seen = revisits(db, np.array([[0.0, 0.5]]), [55.0], radius=0.2, exclude_recent_s=30.0)
    assert seen.tolist() == [False]  # only entry 2 is that close, and it is too recent


def test_cli_build_query_and_info(checkpoint: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "map.mprdb"
    done = runner.invoke(app, ["index", "build", str(checkpoint), "--split", "loop", "-o",
                               str(out), "--calibrate", "loop:queries", "--quiet"])
    assert done.exit_code == 0, done.output
    assert f"wrote {out}: 24 entries of 8 dimensions from loop:database" in done.output
    assert "match threshold: distance <" in done.output
    done = runner.invoke(app, ["index", "query", str(out), "--split", "loop", "--json", "-k", "2"])
    assert done.exit_code == 0, done.output
    doc = json.loads(done.stdout)
    model = mpr.load(checkpoint)
    api = query_session(PlaceDatabase.load(out), model, open_session(model.spec, "loop", "queries"))
    assert [q["matches"][0]["id"] for q in doc["queries"]] == [r.top.id for r in api.results]
    assert doc["threshold"]["source"] == "loop:test_query"
    assert doc["metrics"]["loops"] == len(doc["loops"]) == len(api.loops)
    assert all(len(q["matches"]) == 2 for q in doc["queries"])
    table = runner.invoke(app, ["index", "query", str(out), "--split", "loop"],
                          env={"COLUMNS": "200"})
    assert table.exit_code == 0, table.output
    assert "24 queries, 24 revisits within 6 m" in table.output
    done = runner.invoke(app, ["index", "info", str(out), "--json"])
    info = json.loads(done.stdout)
    assert info["entries"] == 24 and info["dim"] == 8 and info["recipe"] == "toy-training"
    assert info["model"] == str(checkpoint.resolve()) and info["session"]["part"] == "database"
    assert info["threshold"]["queries"] == 24
    text = runner.invoke(app, ["index", "info", str(out)], env={"COLUMNS": "200"})
    assert "match threshold" in text.output and "loop:database" in text.output


def test_cli_errors_are_one_line(checkpoint: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    bad = runner.invoke(app, ["index", "build", str(checkpoint), "--split", "nope", "-o",
                              str(tmp_path / "x.mprdb")])
    assert bad.exit_code == 1
    assert "--split 'nope' is not a dataset of the recipe; valid: loop, drive, other, train" in (
        bad.output)
    bad = runner.invoke(app, ["index", "build", str(checkpoint), "--part", "queries!", "-o",
                              str(tmp_path / "x.mprdb")])
    assert "is not a split role" in bad.output and bad.exit_code == 1
    bad = runner.invoke(app, ["index", "info", str(tmp_path)])
    assert "not a place database" in bad.output and bad.exit_code == 1


def _example():
    spec = importlib.util.spec_from_file_location("loop_closure_example", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(module)
    return module


def test_loop_closure_example_with_another_model(checkpoint: Path, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "loops.png"
    code = _example().main(["--recipe", str(checkpoint), "--split", "drive", "--validation",
                            "other", "--exclude-recent", "500", "--radius", "3", "--out",
                            str(out)])
    assert code == 0
    text = capsys.readouterr().out
    assert "48 scans of drive:database; threshold: distance <" in text
    assert "(chosen on other:database)" in text and "24 scans revisit a place" in text
    assert out.stat().st_size > 10_000 and out.read_bytes()[:4] == b"\x89PNG"
