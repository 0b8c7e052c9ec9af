"""``mpr study --jobs N``: the suite's parts in worker processes give a serial run's rows, one
MLflow experiment, a state that resumes with or without workers, and a failed part's error."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import pytest
import torch
import yaml
from test_study import _suite_file, town  # noqa: F401 (town: the fixture)

from mpr.errors import MprError
from mpr.plugins import get_registries
from mpr.study import STATE_FILE, load_suite, parse_suite, run_key, run_study, study_spec
from mpr.study_jobs import PARTS_DIR, study_parts


def _values(folder: Path) -> dict[tuple[str, ...], float]:
    with open(folder / "results.csv", newline="") as handle:
        return {(r["recipe"], r["seed"], r["condition"], r["split"], r["metric"]):
                float(r["value"]) for r in csv.DictReader(handle)}


def _two_seed_suite(tmp: Path, town: Path) -> Path:  # noqa: F811
    data = yaml.safe_load(_suite_file(tmp, town).read_text())
    lidar = data["recipes"][0]
    data["recipes"] = [lidar, {**lidar, "label": "lidar_weighted",
                               "set": {**lidar["set"], "branches.lidar.weight": 0.5}},
                       {**lidar, "label": "lidar_untrained", "untrained": True},
                       data["recipes"][1]]
    data["seeds"] = [0, 1]
    path = tmp / "two-seeds.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def test_parts_group_a_seeds_rows_that_share_a_training(town: Path,  # noqa: F811
                                                        tmp_path: Path) -> None:
    suite = load_suite(_two_seed_suite(tmp_path, town))
    registries = get_registries()
    specs = {run_key(i.label, s): study_spec(suite, i, s, registries)
             for s in suite.seeds for i in suite.recipes}
    from mpr.study import training_fingerprint

    parts = study_parts(suite, specs, {k: training_fingerprint(s) for k, s in specs.items()})
    assert [p.keys for p in parts] == [
        ("lidar/seed0", "lidar_weighted/seed0"), ("lidar_untrained/seed0",),
        ("scan_context/seed0",),
        ("lidar/seed1", "lidar_weighted/seed1"), ("lidar_untrained/seed1",),
        ("scan_context/seed1",)]
    assert all(p.suite.seeds == (p.seed,) and p.suite.synthesize is None for p in parts)
    assert len({p.name for p in parts}) == len(parts)


def test_parallel_parts_give_the_serial_rows_and_resume(town: Path,  # noqa: F811
                                                        tmp_path: Path) -> None:
    suite = load_suite(_two_seed_suite(tmp_path, town))
    registries = get_registries()
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        run_study(suite, tmp_path / "serial", registries=registries, quiet=True,
                  log=lambda _: None)
    finally:
        torch.set_num_threads(before)
    lines: list[str] = []
    result = run_study(suite, tmp_path / "parallel", registries=registries, quiet=True,
                       log=lines.append, jobs=2, threads=1)
    assert any("running 6 parts of the study in 2 processes of 1 thread each" in line
               for line in lines)
    assert sorted(result.trained) == ["lidar/seed0", "lidar/seed1"]
    serial, parallel = _values(tmp_path / "serial"), _values(tmp_path / "parallel")
    assert parallel == serial and len(parallel) > 0
    # the rows follow the suite's order, as a serial run writes them
    with open(tmp_path / "parallel" / "results.csv", newline="") as handle:
        order = list(dict.fromkeys((r["seed"], r["recipe"]) for r in csv.DictReader(handle)))
    assert order == [(s, r) for s in ("0", "1")
                     for r in ("lidar", "lidar_weighted", "lidar_untrained", "scan_context")]
    state = json.loads((tmp_path / "parallel" / STATE_FILE).read_text())
    assert state["trainings"]["lidar_weighted/seed1"]["reused_from"] == "lidar/seed1"
    assert len(state["evaluations"]) == 8 and not state["started"]
    assert (tmp_path / "parallel" / "ablation.md").stat().st_size > 0
    assert len(list((tmp_path / "parallel" / PARTS_DIR).iterdir())) == 6

    import mlflow

    client = mlflow.tracking.MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    experiment = client.get_experiment_by_name("mini-study")
    runs = client.search_runs([experiment.experiment_id],
                              "tags.`mpr.study.suite` = 'mini-study'")
    assert len(runs) == 16  # serial and parallel: 8 rows each

    # done: nothing runs again, with workers or without
    lines.clear()
    again = run_study(suite, tmp_path / "parallel", registries=registries, quiet=True,
                      log=lines.append, jobs=2, threads=1)
    assert again.trained == [] and len(again.skipped) == 8
    assert not any("running" in line for line in lines)
    serially = run_study(suite, tmp_path / "parallel", registries=registries, quiet=True,
                         log=lambda _: None)
    assert serially.trained == [] and len(serially.skipped) == 8


def test_a_failed_part_stops_the_study_and_keeps_the_others(town: Path,  # noqa: F811
                                                           tmp_path: Path) -> None:
    data = yaml.safe_load(_suite_file(tmp_path, town).read_text())
    lidar, scan_context = data["recipes"]
    data["recipes"] = [{**lidar, "set": {**lidar["set"], "train.negatives": 100000}},
                       scan_context]
    data["conditions"] = ["clear"]
    suite = parse_suite(data, tmp_path / "mini.yaml")
    out = tmp_path / "study"
    with pytest.raises(MprError, match="negatives"):
        run_study(suite, out, registries=get_registries(), quiet=True, log=lambda _: None,
                  jobs=2, threads=1)
    state: dict[str, Any] = json.loads((out / STATE_FILE).read_text())
    assert "scan_context/seed0" in state["evaluations"]
    assert "lidar/seed0" not in state["evaluations"]


def test_recipes_that_read_the_same_data_are_prepared_once(town: Path,  # noqa: F811
                                                          tmp_path: Path) -> None:
    from mpr.study import _prepared_as

    suite = load_suite(_two_seed_suite(tmp_path, town))
    registries = get_registries()
    keys = {(i.label, s): _prepared_as(study_spec(suite, i, s, registries))
            for s in suite.seeds for i in suite.recipes}
    lidar = keys[("lidar", 0)]
    assert keys[("lidar_weighted", 0)] == keys[("lidar", 1)] == lidar
    assert keys[("scan_context", 0)] != lidar


def test_a_parts_own_progress_survives_a_study_killed_before_it_was_copied(
        tmp_path: Path) -> None:
    from mpr.study import StudyState
    from mpr.study_jobs import Part, _merge, _part_state

    part = Part(suite=None, seed=0, keys=("lidar/seed0", "lidar_weighted/seed0"), cost=1)
    folder = tmp_path / PARTS_DIR / part.name
    folder.mkdir(parents=True)
    own = StudyState(folder / STATE_FILE, "mini-study",
                     trainings={"lidar/seed0": {"trained": True, "checkpoint": "a.pt"}})
    own.save()
    study = StudyState(tmp_path / STATE_FILE, "mini-study",
                       evaluations={"lidar_weighted/seed0": {"rows": []}})
    _part_state(tmp_path, part, study)  # the study's state lacks the part's training
    again = StudyState.open(folder, "mini-study")
    assert again.trainings == {"lidar/seed0": {"trained": True, "checkpoint": "a.pt"}}
    assert again.evaluations == {"lidar_weighted/seed0": {"rows": []}}
    _merge(study, tmp_path, part)
    assert study.trainings["lidar/seed0"]["checkpoint"] == "a.pt"


@pytest.mark.parametrize(("raised", "outcome"), [
    (lambda: __import__("mpr.training.interrupt", fromlist=["x"]).TrainingInterrupted(15),
     ("interrupted", "15")),
    (lambda: MprError("data/x: no such folder"), ("error", "data/x: no such folder")),
])
def test_a_part_reports_an_interrupt_or_an_error_as_a_value(
        raised: Any, outcome: tuple[str, str], tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch) -> None:
    import pickle

    import mpr.study
    from mpr.study_jobs import _run_part

    def stopped(*args: Any, **kw: Any) -> None:
        raise raised()

    monkeypatch.setattr(mpr.study, "run_study", stopped)
    assert _run_part(None, tmp_path, "(part 1/1)", True) == outcome
    # the training's interrupt also survives a trip between processes
    from mpr.training.interrupt import TrainingInterrupted

    back = pickle.loads(pickle.dumps(TrainingInterrupted(2, "last.pt")))
    assert (back.signum, back.checkpoint) == (2, "last.pt")


def test_an_idle_worker_ignores_the_interrupt_a_running_part_stops_on(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import multiprocessing
    import os
    import time
    from concurrent.futures import ProcessPoolExecutor

    import mpr.study
    from mpr.study_jobs import (
        _WORKER,
        PartInterrupted,
        _on_sigint,
        _run_part,
        _start_worker,
        _Workers,
    )

    context = multiprocessing.get_context("spawn")
    workers = _Workers(context)
    with ProcessPoolExecutor(1, mp_context=context, initializer=_start_worker,
                             initargs=(1, str(tmp_path / "views"), workers.queue)) as pool:
        first = pool.submit(os.getpid).result(timeout=120)
        workers.interrupt()  # between parts: ignored (dying would break the pool)
        time.sleep(1.0)
        assert workers.pids == {first}
        assert pool.submit(os.getpid).result(timeout=60) == first
    # while a part runs, the interrupt stops it and the part says so
    seen: list[bool] = []

    def running(*args: Any, **kw: Any) -> None:
        seen.append(bool(_WORKER.get("busy")))
        _on_sigint(2, None)

    monkeypatch.setattr(mpr.study, "run_study", running)
    assert _run_part(None, tmp_path, "(part 1/1)", True) == ("interrupted", "2")
    assert seen == [True] and not _WORKER.get("busy")
    _on_sigint(2, None)  # idle again: nothing happens
    with pytest.raises(PartInterrupted):
        monkeypatch.setitem(_WORKER, "busy", True)
        _on_sigint(2, None)
