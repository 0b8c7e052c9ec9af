"""``mpr study``: suite validation, a two-recipe one-seed suite end to end into one MLflow
experiment on a tiny synthetic town, resuming after interruptions, and --render-only."""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path
from typing import Any

import pytest
import yaml
from typer.testing import CliRunner

from mpr.cli import app
from mpr.plugins import get_registries
from mpr.study import (
    STATE_FILE,
    SuiteError,
    _default_evaluate,
    _default_train,
    load_suite,
    parse_suite,
    run_study,
    study_plan,
    suite_argument,
    suite_names,
)

MINI_CONDITIONS = ["clear", {"fog": [50]}, {"rotate": [0, 180]}]


def _tiny_preset() -> Any:
    from mpr_simworld.presets import Preset, SessionSpec
    from mpr_simworld.world import WorldConfig

    drive = ((0.0, 1.0, 1),)
    return Preset(
        name="study-tiny",
        world=WorldConfig(blocks_x=2, blocks_y=1, block_min=60.0, block_max=70.0),
        route_length=150.0,
        sessions=(
            SessionSpec("Sim01", "database", 0, 9.0, ((0.0, 1.0, 0),), change=0.0, traffic=1),
            SessionSpec("Sim02", "train_query", 0, 15.0, drive, traffic=1),
            SessionSpec("Sim03", "test_query", 2, 10.0, drive, traffic=1),
        ),
        keyframe_every=10,
        ouster_azimuths=128,
        nuscenes_azimuths=90,
        radar_range_bins=600,
        radar_max_range=60.0,
        radar_sweeps=2,
    )


@pytest.fixture(scope="module")
def town(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from mpr_simworld import presets

    from mpr.quickstart import ensure_dataset

    root = tmp_path_factory.mktemp("study") / "town"
    with pytest.MonkeyPatch.context() as patch:
        patch.setitem(presets.PRESETS, "study-tiny", _tiny_preset())
        ensure_dataset(root, 0, get_registries(), preset="study-tiny")
    return root


def _suite_file(tmp: Path, town: Path) -> Path:
    data = {
        "name": "mini-study",
        "recipes": [{"recipe": "quickstart/lidar_only", "label": "lidar", "row": "LiDAR only",
                     "set": {"sensors.lidar.representation.rows": 32,
                             "sensors.lidar.representation.cols": 128}},
                    {"recipe": "methods/scan_context", "label": "scan_context"}],
        "seeds": [0],
        "conditions": MINI_CONDITIONS,
        "set": {"data.train.root": str(town), "data.test.town.root": str(town),
                "data.cache": str(tmp / "cache"), "train.output": str(tmp / "runs"),
                "tracking.uri": f"sqlite:///{tmp / 'mlflow.db'}", "device": "cpu",
                "train.epochs": 1, "train.max_steps_per_epoch": 2, "train.batch_size": 4,
                "train.negatives": 4},
        "tables": ["ablation", "modality", "fog", "rotation", "methods"],
    }
    path = tmp / "mini.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


class Interrupt(Exception):
    """Stands in for a kill in the middle of a study."""


def test_a_mini_suite_runs_end_to_end_and_resumes(town: Path, tmp_path: Path) -> None:
    suite = load_suite(_suite_file(tmp_path, town))
    out = tmp_path / "study"
    registries = get_registries()
    trains: list[str] = []
    evals: list[str] = []

    def killed_training(spec: Any, quiet: bool) -> Any:
        trains.append(spec.name)
        raise Interrupt("killed while training")

    # 1. killed in the middle of the first training: nothing finished
    with pytest.raises(Interrupt):
        run_study(suite, out, registries=registries, quiet=True, log=lambda _: None,
                  train_fn=killed_training)
    assert trains == ["quickstart-lidar-only"]

    def counting_train(spec: Any, quiet: bool) -> Any:
        trains.append(spec.name)
        return _default_train(spec, quiet)

    def evaluate_once(spec: Any, **kw: Any) -> Any:
        evals.append(spec.name)
        if len(evals) > 1:
            raise Interrupt("killed while evaluating")
        return _default_evaluate(spec, **kw)

    # 2. the half-finished training starts again; killed during the second evaluation
    lines: list[str] = []
    with pytest.raises(Interrupt):
        run_study(suite, out, registries=registries, quiet=True, log=lines.append,
                  train_fn=counting_train, evaluate_fn=evaluate_once)
    assert any("did not finish; training from the start" in line for line in lines)
    assert any("no trainable parameters" in line for line in lines)
    assert trains == ["quickstart-lidar-only"] * 2
    assert (out / STATE_FILE).exists() and (out / "results.csv").exists()

    # 3. resumed: the finished training and evaluation are not repeated
    trains.clear()
    lines.clear()
    result = run_study(suite, out, registries=registries, quiet=True, log=lines.append,
                       train_fn=counting_train)
    assert trains == []
    assert result.skipped == ["lidar/seed0"]
    assert any("not trainable; evaluating it as built" in line for line in lines)

    with open(out / "results.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    seen = {(r["recipe"], r["seed"], r["condition"], r["split"]) for r in rows}
    expected = {(label, "0", c, "town") for label in ("lidar", "scan_context")
                for c in ("clear", "fog50", "rot0", "rot180")}
    assert seen == expected
    ar1 = {(r["recipe"], r["condition"]): float(r["value"]) for r in rows if r["metric"] == "ar1"}
    assert ar1[("lidar", "rot0")] == ar1[("lidar", "clear")]
    assert all(0.0 <= v <= 100.0 for v in ar1.values())
    assert {r["modality"] for r in rows} == {"L"}
    for name in ("ablation.md", "modality.md", "fog.md", "rotation.md", "methods.md",
                 "fog.png", "rotation.png"):
        assert (out / name).stat().st_size > 0, name
    assert "| LiDAR only |" in (out / "ablation.md").read_text()

    import mlflow

    client = mlflow.tracking.MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    experiments = [e.name for e in client.search_experiments()]
    assert "mini-study" in experiments and "quickstart-lidar-only" not in experiments
    experiment = client.get_experiment_by_name("mini-study")
    runs = client.search_runs([experiment.experiment_id], "tags.`mpr.study.suite` = 'mini-study'")
    by_label = {r.data.tags["mpr.study.recipe"]: r for r in runs}
    assert set(by_label) == {"lidar", "scan_context"}
    assert all(r.data.tags["mpr.study.seed"] == "0" for r in runs)
    assert "train.loss" in by_label["lidar"].data.metrics
    assert "eval.town.fog_visibility_50.ar1" in by_label["lidar"].data.metrics
    assert "train.loss" not in by_label["scan_context"].data.metrics

    # the command on a finished study: nothing is trained or evaluated again
    suite_file = _suite_file(tmp_path, town)
    done = CliRunner().invoke(app, ["study", str(suite_file), "--output", str(out), "--quiet"],
                              env={"COLUMNS": "200"})
    assert done.exit_code == 0, done.output
    assert "0 trained, 2 done before" in done.output and "| LiDAR only |" in done.output
    # a changed setting of one recipe redoes that recipe only
    lidar, scan_context = suite.recipes
    changed = dataclasses.replace(scan_context, values={"eval.batch_size": 7})
    lines.clear()
    result = run_study(dataclasses.replace(suite, recipes=(lidar, changed)), out,
                       registries=registries, quiet=True, log=lines.append,
                       train_fn=counting_train)
    assert trains == [] and result.skipped == ["lidar/seed0"]
    assert any("scan_context seed 0: the recipe changed" in line for line in lines)
    # a changed setting that training ignores evaluates the trained model again
    relaxed = dataclasses.replace(lidar, values={**lidar.values, "eval.thresholds": 50})
    lines.clear()
    result = run_study(dataclasses.replace(suite, recipes=(relaxed, changed)), out,
                       registries=registries, quiet=True, log=lines.append,
                       train_fn=counting_train)
    assert trains == [] and result.skipped == ["scan_context/seed0"]
    assert any("lidar seed 0: only settings that training ignores changed" in line
               for line in lines)

    # --render-only re-renders from results.csv alone, and copies into another folder
    (out / "fog.md").unlink()
    docs = tmp_path / "docs"
    done = CliRunner().invoke(app, ["study", str(suite_file), "--output",
                                    str(out), "--render-only", "--into", str(docs)])
    assert done.exit_code == 0, done.output
    assert (out / "fog.md").exists() and (docs / "fog.md").exists()
    assert f"`mpr study {suite_file} --render-only`" in (out / "fog.md").read_text()
    assert (docs / "results.csv").read_text() == (out / "results.csv").read_text()


def test_an_interrupted_training_goes_on_from_its_checkpoint_to_the_same_weights(
        town: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import torch

    from mpr.checkpoint import load_checkpoint
    from mpr.training import TrainingInterrupted
    from mpr.training import trainer as trainer_module

    data = yaml.safe_load(_suite_file(tmp_path, town).read_text())
    data["recipes"] = data["recipes"][:1]
    data["conditions"] = ["clear"]
    data["set"]["train.epochs"] = 2
    suite = parse_suite(data, tmp_path / "mini.yaml")
    registries = get_registries()
    real_loss = trainer_module.total_loss
    calls = {"n": 0}

    def loss_killed_at_step_three(*args: Any, **kw: Any) -> Any:
        calls["n"] += 1
        if calls["n"] == 3:  # the first step of the second epoch
            raise KeyboardInterrupt
        return real_loss(*args, **kw)

    monkeypatch.setattr(trainer_module, "total_loss", loss_killed_at_step_three)
    out = tmp_path / "study"
    with pytest.raises(TrainingInterrupted):
        run_study(suite, out, registries=registries, quiet=True, log=lambda _: None)
    import json

    started = json.loads((out / STATE_FILE).read_text())["started"]["lidar/seed0"]
    assert Path(started["checkpoint"]).is_file()
    monkeypatch.setattr(trainer_module, "total_loss", real_loss)

    resumed_from: list[str | None] = []

    def recording_train(spec: Any, quiet: bool, resume: str | None = None) -> Any:
        resumed_from.append(resume)
        return _default_train(spec, quiet, resume)

    lines: list[str] = []
    resumed = run_study(suite, out, registries=registries, quiet=True, log=lines.append,
                        train_fn=recording_train)
    assert resumed_from == [started["checkpoint"]]
    assert any("going on with the training interrupted before" in line for line in lines)
    # the same suite trained in one go, in another folder, ends with the same weights
    data["set"]["train.output"] = str(tmp_path / "runs_once")
    once = run_study(parse_suite(data, tmp_path / "mini.yaml"), tmp_path / "once",
                     registries=registries, quiet=True, log=lambda _: None)
    states = [json.loads((folder / STATE_FILE).read_text())["trainings"]["lidar/seed0"]
              for folder in (out, tmp_path / "once")]
    weights = [load_checkpoint(Path(s["checkpoint"]))["model"] for s in states]
    assert weights[0].keys() == weights[1].keys()
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])
    ar1 = [[r["value"] for r in result.rows if r["metric"] == "ar1"]
           for result in (resumed, once)]
    assert ar1[0] == ar1[1]


def test_an_untrained_row_is_evaluated_as_built_and_never_trained(town: Path,
                                                                  tmp_path: Path) -> None:
    data = yaml.safe_load(_suite_file(tmp_path, town).read_text())
    data["recipes"] = [{**data["recipes"][0], "label": "lidar_untrained", "untrained": True}]
    data["conditions"] = ["clear"]
    suite = parse_suite(data, tmp_path / "mini.yaml")
    assert suite.recipes[0].untrained

    def no_training(spec: Any, quiet: bool) -> Any:
        raise AssertionError("an untrained row must not be trained")

    lines: list[str] = []
    result = run_study(suite, tmp_path / "study", registries=get_registries(), quiet=True,
                       log=lines.append, train_fn=no_training)
    assert any("untrained row; evaluating the model as built" in line for line in lines)
    ar1 = [r for r in result.rows if r["metric"] == "ar1"]
    assert [(r["recipe"], r["condition"]) for r in ar1] == [("lidar_untrained", "clear")]
    assert 0.0 <= float(ar1[0]["value"]) <= 100.0
    # run again: the row is done, nothing is evaluated again
    again = run_study(suite, tmp_path / "study", registries=get_registries(), quiet=True,
                      log=lines.append, train_fn=no_training)
    assert again.skipped == ["lidar_untrained/seed0"]


def test_rows_that_differ_only_in_what_training_ignores_share_one_training(
        town: Path, tmp_path: Path) -> None:
    data = yaml.safe_load(_suite_file(tmp_path, town).read_text())
    lidar = data["recipes"][0]
    weighted = {**lidar, "label": "lidar_weighted", "row": "LiDAR only, weighted",
                "set": {**lidar["set"], "branches.lidar.weight": 0.5, "eval.thresholds": 50}}
    fewer_steps = {**lidar, "label": "lidar_epochs", "set": {**lidar["set"],
                                                                "train.max_steps_per_epoch": 1}}
    data["recipes"] = [lidar, weighted, fewer_steps]
    data["conditions"] = ["clear"]
    suite = parse_suite(data, tmp_path / "mini.yaml")
    trains: list[str] = []

    def counting_train(spec: Any, quiet: bool) -> Any:
        trains.append(str(spec.train.max_steps_per_epoch))
        return _default_train(spec, quiet)

    lines: list[str] = []
    out = tmp_path / "study"
    result = run_study(suite, out, registries=get_registries(), quiet=True, log=lines.append,
                       train_fn=counting_train)
    assert trains == ["2", "1"]  # the weighted row reuses the first training
    assert any("lidar_weighted seed 0: trains as lidar seed 0 did" in line for line in lines)
    import json

    state = json.loads((out / STATE_FILE).read_text())["trainings"]
    assert state["lidar_weighted/seed0"]["checkpoint"] == state["lidar/seed0"]["checkpoint"]
    assert state["lidar_weighted/seed0"]["reused_from"] == "lidar/seed0"
    runs = {r["recipe"]: r["run_id"] for r in result.rows}
    assert len(set(runs.values())) == 3  # the shared training's run keeps its own metrics

    import mlflow

    client = mlflow.tracking.MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    assert client.get_run(runs["lidar"]).data.tags["mpr.study.recipe"] == "lidar"
    assert client.get_run(runs["lidar_weighted"]).data.tags["mpr.study.recipe"] == (
        "lidar_weighted")
    # resumed from state.json (whose keys are sorted), rows still follow the suite's order
    again = run_study(suite, out, registries=get_registries(), quiet=True, log=lines.append,
                      train_fn=counting_train)
    order = list(dict.fromkeys(r["recipe"] for r in again.rows))
    assert order == ["lidar", "lidar_weighted", "lidar_epochs"]
    with open(out / "results.csv", newline="") as handle:
        assert list(dict.fromkeys(r["recipe"] for r in csv.DictReader(handle))) == order
    # a row taken out of the suite leaves results.csv; put back unchanged, it is not redone
    fewer = dataclasses.replace(suite, recipes=suite.recipes[:2])
    trimmed = run_study(fewer, out, registries=get_registries(), quiet=True,
                        log=lines.append, train_fn=counting_train)
    assert list(dict.fromkeys(r["recipe"] for r in trimmed.rows)) == order[:2]
    with open(out / "results.csv", newline="") as handle:
        assert {r["recipe"] for r in csv.DictReader(handle)} == set(order[:2])
    trains.clear()
    back = run_study(suite, out, registries=get_registries(), quiet=True, log=lines.append,
                     train_fn=counting_train)
    assert trains == [] and len(back.skipped) == 3


def test_settings_added_later_leave_fingerprints_alone_at_their_defaults() -> None:
    import hashlib
    import json

    from mpr.study import fingerprint
    from mpr.validate import load_spec

    spec = load_spec("quickstart/fusion", [], get_registries())
    full = spec.to_mapping(full=True)
    assert full["eval"]["database_rotations"] == [] and full["branches"]["radar"]["weight"] == 1
    assert full["init"] == "global" and full["branches"]["fusion"]["gate"] is None
    assert full["train"]["init_from"] == {"checkpoint": "", "modules": []}
    # the digest such a recipe had before the five settings existed
    del full["eval"]["database_rotations"], full["init"], full["train"]["init_from"]
    for branch in full["branches"].values():
        del branch["weight"], branch["gate"]
    before = hashlib.sha256(json.dumps(full, sort_keys=True, default=str).encode())
    assert fingerprint(spec) == before.hexdigest()[:16]
    for change in ("branches.fusion.weight=0.5", "eval.database_rotations=[5.0]",
                   "init=per_module", "branches.fusion.gate={sensor: lidar}",
                   "train.init_from={checkpoint: x.pt, modules: [encoders.radar]}"):
        changed = load_spec("quickstart/fusion", [change], get_registries())
        assert fingerprint(changed) != fingerprint(spec), change


def test_the_bundled_suites_load() -> None:
    assert {"quickstart", "methods"} <= set(suite_names())
    quick = load_suite("quickstart")
    assert quick.seeds == (0, 1, 2) and len(quick.recipes) == 3
    assert [c.key for c in quick.conditions] == [
        "clear", "fog200", "fog100", "fog50", "fog30", "rain", "snow",
        "rot0", "rot60", "rot120", "rot180", "rot240", "rot300"]
    methods = load_suite("methods")
    names = {r.recipe for r in methods.recipes}
    assert "methods/scan_context" in names and "methods/autoplace_nuscenes" not in names
    assert suite_argument(quick) == "quickstart"  # what renders it again: the bundled name
    study = load_suite("study")
    assert study.synthesize == {"preset": "study", "seed": 0} and study.seeds == (0, 1, 2)
    assert [r.label for r in study.recipes if r.untrained] == [
        "lidar_only_untrained", "radar_only_untrained", "lrfusionpr_untrained"]


@pytest.mark.parametrize(("name", "splits"), [
    ("methods_nuscenes", {"BS", "SON", "SQ"}),
    ("methods_mulran", {"Sejong", "Riverside", "DCC", "Oxford-Rain", "Bor-Snow", "Bor-Rain"}),
])
def test_a_real_dataset_suite_trains_and_tests_every_method_on_the_same_splits(
        name: str, splits: set[str]) -> None:
    from mpr.study import modality, study_spec

    suite = load_suite(name)
    specs = {i.label: study_spec(suite, i, 0, get_registries()) for i in suite.recipes}
    for label, spec in specs.items():
        assert set(spec.data.test) == splits, label
        assert spec.data.train is not None and spec.data.train["name"] in ("nuscenes", "mulran")
        assert not spec.train.augment.weather, label
    assert modality(specs["lrfusionpr"]) == "LR"
    for label, mod, sensor in (("lrfusionpr_l", "L", "lidar"), ("lrfusionpr_r", "R", "radar")):
        assert modality(specs[label]) == mod and specs[label].descriptor == (sensor,)
    # the one-modality rows keep the dataset recipe's representation of the other sensor
    full, lidar_only = specs["lrfusionpr"], specs["lrfusionpr_l"]
    assert (lidar_only.sensors["lidar"].representation
            == full.sensors["lidar"].representation)


def test_the_study_town_methods_suite_runs_every_method_on_the_study_splits() -> None:
    from mpr.study import study_spec

    suite = load_suite("methods")
    assert suite.synthesize == {"preset": "study", "seed": 0} and suite.seeds == (0, 1, 2)
    labels = {r.label for r in suite.recipes}
    assert {"lrfusionpr", "lidar_only", "radar_only", "bevplace", "late_fusion", "raplace",
            "scan_context", "radar_scan_context", "radvlad", "fft_radvlad"} <= labels
    reference = study_spec(suite, suite.recipes[0], 0, get_registries())
    for item in suite.recipes:
        spec = study_spec(suite, item, 0, get_registries())
        assert spec.to_mapping()["data"] == reference.to_mapping()["data"], item.label
        assert spec.data.train is not None and spec.data.train["root"] == "data/study"
        assert spec.train.epochs == 3 and spec.train.scheduler.step_size == 2, item.label
    quick = load_suite("methods_quickstart")
    assert quick.synthesize == {"preset": "quickstart", "seed": 0}
    assert {r.recipe for r in quick.recipes} >= {"methods/bevplace", "quickstart/fusion"}


@pytest.mark.parametrize("name", suite_names())
def test_every_recipe_of_a_bundled_suite_resolves(name: str) -> None:
    from mpr.study import study_spec

    suite = load_suite(name)
    for item in suite.recipes:
        spec = study_spec(suite, item, suite.seeds[0], get_registries())
        assert spec.tracking.experiment == suite.name


@pytest.mark.parametrize(("data", "message"), [
    ({"name": "x", "recipes": ["a"], "colours": 1}, r"unknown key 'colours' \(valid: name"),
    ({"recipes": ["a"]}, r"'name'"),
    ({"name": "x", "recipes": []}, r"'recipes' must be a non-empty list"),
    ({"name": "x", "recipes": [{"recipe": "a", "lable": "b"}]},
     r"recipes\[0\]: unknown key 'lable' \(valid: recipe, label"),
    ({"name": "x", "recipes": ["q/a", "r/a"]}, r"label 'a' is used twice"),
    ({"name": "x", "recipes": [{"recipe": "a", "untrained": "yes"}]},
     r"recipes\[0\]\.untrained must be true or false, not 'yes'"),
    ({"name": "x", "recipes": ["a"], "seeds": ["one"]}, r"'seeds' must be a non-empty list"),
    ({"name": "x", "recipes": ["a"], "conditions": ["hail"]},
     r"conditions\[0\]: unknown condition 'hail' \(valid: clear, fog, rain, snow, rotate\)"),
    ({"name": "x", "recipes": ["a"], "conditions": [{"rotate": 90}]}, r"list of angles"),
    ({"name": "x", "recipes": ["a"], "conditions": [{"fog": ["thick"]}]},
     r"conditions\[0\]\.fog must be a number"),
    ({"name": "x", "recipes": ["a"], "conditions": ["clear", {"fog": [50, 50]}]},
     r"'fog50' is listed twice"),
    ({"name": "x", "recipes": ["a"], "tables": ["fig"]},
     r"unknown table 'fig' \(valid: ablation, modality, fog, rotation, methods\)"),
])
def test_a_bad_suite_names_the_key_and_the_valid_values(data: dict, message: str) -> None:
    with pytest.raises(SuiteError, match=message):
        parse_suite(data, Path("suite.yaml"))


def test_a_study_runs_seed_by_seed() -> None:
    suite = parse_suite({"name": "x", "recipes": ["q/a", "q/b"], "seeds": [3, 4]})
    assert [(i.label, s) for i, s in study_plan(suite)] == [("a", 3), ("b", 3), ("a", 4),
                                                             ("b", 4)]


def test_weather_conditions_get_the_plugins_settings() -> None:
    suite = parse_suite({"name": "x", "recipes": ["a"],
                         "conditions": ["rain", {"snow": {"rate": 2.0}}, {"fog": [30]}]})
    rain, snow, fog = suite.conditions
    assert rain.key == "rain" and rain.weather == {"name": "rain", "rate": 10.0}
    assert snow.weather == {"name": "snow", "rate": 2.0} and snow.key == "snow_rate_2_0"
    assert fog.key == "fog30" and fog.weather == {"name": "fog", "visibility": 30}


def _row(recipe: str, mod: str, seed: int, condition: str, kind: str, level: Any,
         metric: str, value: float) -> dict[str, Any]:
    return {"suite": "s", "recipe": recipe, "row": recipe.upper(), "modality": mod,
            "seed": seed, "condition": condition, "kind": kind, "level": level,
            "split": "town", "metric": metric, "value": value, "run_id": ""}


def test_tables_show_mean_and_sample_std_over_seeds(tmp_path: Path) -> None:
    from mpr.study_report import read_csv, render, write_csv

    rows = []
    for seed, (clear, fog, rot) in enumerate([(40.0, 20.0, 30.0), (60.0, 30.0, 50.0)]):
        rows += [_row("fusion", "LR", seed, "clear", "clear", "", "ar1", clear),
                 _row("fusion", "LR", seed, "clear", "clear", "", "max_f1", 0.5),
                 _row("fusion", "LR", seed, "fog50", "fog", 50.0, "ar1", fog),
                 _row("fusion", "LR", seed, "rot90", "rotate", 90.0, "ar1", rot),
                 _row("lidar", "L", seed, "clear", "clear", "", "ar1", 10.0)]
    write_csv(tmp_path / "results.csv", rows)
    files = render(read_csv(tmp_path / "results.csv"), tmp_path,
                   ["ablation", "modality", "fog", "rotation", "methods"], "s")
    assert {p.name for p in files} == {"ablation.md", "modality.md", "fog.md", "rotation.md",
                                       "methods.md", "fog.png", "rotation.png"}
    fog = (tmp_path / "fog.md").read_text()
    assert "| FUSION | 50.00 ± 14.14 | 25.00 ± 7.07 |" in fog
    assert "| LIDAR | 10.00 ± 0.00 | - |" in fog
    assert "| FUSION | 40.00 ± 14.14 |" in (tmp_path / "rotation.md").read_text()
    modality = (tmp_path / "modality.md").read_text()
    assert modality.index("| L | LIDAR") < modality.index("| LR | FUSION")
    methods = (tmp_path / "methods.md").read_text()
    assert "| FUSION | LR | 50.00 ± 14.14 | - | - | 0.5000 ± 0.0000 |" in methods
    assert methods.index("| LIDAR | L |") < methods.index("| FUSION | LR |")  # L, R, LR
    assert "over 2 seeds (0, 1)" in fog


def test_an_unknown_suite_lists_the_bundled_ones() -> None:
    done = CliRunner().invoke(app, ["study", "no-such-suite", "--render-only"])
    assert done.exit_code != 0
    assert "no bundled suite called that" in done.output and "quickstart" in done.output
