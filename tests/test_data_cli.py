"""``mpr data info`` and ``mpr data prepare`` on a toy dataset registered for these tests."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from toys.data import register_toys, toy_recipe, write_toy_dataset
from typer.testing import CliRunner

import mpr
from mpr.cli import app

PREFIX = "clitoy"


@pytest.fixture(scope="module", autouse=True)
def _toys() -> None:
    reg = mpr.get_registries()
    if f"{PREFIX}_dataset" not in reg.datasets:
        register_toys(reg, PREFIX)


@pytest.fixture()
def recipe_file(tmp_path: Path) -> Path:
    root = write_toy_dataset(tmp_path / "ds", frames=30, missing=(5,))
    recipe = toy_recipe(root, tmp_path / "cache", prefix=PREFIX)
    recipe["data"]["test"]["far"] = {**recipe["data"]["train"], "split": "far"}
    path = tmp_path / "recipe.yaml"
    path.write_text(yaml.safe_dump(recipe))
    return path


def run(*args: str) -> tuple[int, str]:
    result = CliRunner().invoke(app, list(args), env={"COLUMNS": "240"})
    return result.exit_code, result.output


def test_info_json_counts_roles_skips_and_positives(recipe_file: Path) -> None:
    code, out = run("data", "info", str(recipe_file), "--json", "--set", "data.test_radius=2.5")
    assert code == 0, out
    doc = json.loads(out)
    assert [d["label"] for d in doc["datasets"]] == ["train", "T1", "far"]
    train = doc["datasets"][0]
    assert train["frames"] == {
        "database": 10,
        "train_query": 10,
        "val_query": 2,
        "test_query": 7,
        "distinct": 29,
    }
    assert train["skipped"]["reasons"] == {"missing lidar file": 1}
    # frames 2 m apart, database every third frame: 9 m holds 2-3 database frames
    assert train["positives"]["train_query"]["radius"] == 9.0
    tq = train["positives"]["train_query"]
    assert (tq["min"], tq["max"]) == (2, 3)
    test = train["positives"]["test_query"]
    assert test["radius"] == 2.5 and test["min"] == 1 and test["without_positives"] == 0
    assert train["sensors"]["radar"] == {"kind": "polar_scan", "used_by": ["radar"]}
    assert train["prepared"] == {"lidar": 0.0, "radar": 0.0}
    assert Path(train["split_file"]).is_file()


def test_info_table_names_each_dataset(recipe_file: Path) -> None:
    code, out = run("data", "info", str(recipe_file))
    assert code == 0, out
    assert "train (train)" in out and "T1 (test)" in out and "far (test)" in out
    assert "skipped 1 x missing lidar file" in out


def test_prepare_renders_once_then_reuses(recipe_file: Path) -> None:
    code, out = run("data", "prepare", str(recipe_file), "--workers", "2", "--quiet")
    assert code == 0, out
    assert "train: 29 frames, 29 rendered, 0 reused" in out
    assert "frames/s" in out and "prepared 3 dataset(s): 87 frames rendered" in out
    code, out = run("data", "prepare", str(recipe_file), "-w", "0")
    assert code == 0, out
    assert "29 rendered" not in out and "0 rendered, 29 reused" in out
    code, out = run("data", "info", str(recipe_file), "--json")
    assert all(d["prepared"] == {"lidar": 1.0, "radar": 1.0} for d in json.loads(out)["datasets"])
    smaller = "sensors.lidar.representation.size=4"
    code, out = run("data", "prepare", str(recipe_file), "--set", smaller)
    assert code == 0, out
    assert "train: 29 frames, 29 rendered, 0 reused" in out  # the lidar entry is new


def test_a_missing_root_is_one_clear_error_before_any_work(
    recipe_file: Path, tmp_path: Path
) -> None:
    absent = tmp_path / "absent"
    code, out = run("data", "prepare", str(recipe_file), "--set", f"data.test.far.root={absent}")
    assert code == 1
    assert "dataset root does not exist" in out and "Traceback" not in out
    assert not (tmp_path / "cache").exists()  # not even the train split was computed
    code, out = run("data", "info", str(recipe_file), "--set", f"data.train.root={absent}")
    assert code == 1 and "dataset root does not exist" in out


def test_an_unreadable_frame_is_left_out_and_counted(recipe_file: Path) -> None:
    lidar = recipe_file.parent / "ds" / "lidar" / "f0007.bin"
    lidar.write_bytes(lidar.read_bytes()[:-2])  # a truncated scan
    code, out = run("data", "prepare", str(recipe_file), "-w", "0", "--quiet")
    assert code == 0, out
    assert "train: 29 frames, 28 rendered, 0 reused, 1 unreadable (left out" in out
    code, out = run("data", "info", str(recipe_file), "--json")
    train = json.loads(out)["datasets"][0]
    assert train["skipped"]["count"] == 2 and train["frames"]["distinct"] == 28
    assert [str(lidar)] == [item for item, _ in train["skipped"]["examples"] if "f0007" in item]
    assert train["prepared"] == {"lidar": 1.0, "radar": 1.0}
    code, out = run("data", "info", str(recipe_file))
    assert "skipped 1 x unreadable frame" in out


def test_prepare_json_reports_speed_and_stages(recipe_file: Path) -> None:
    code, out = run("data", "prepare", str(recipe_file), "-w", "0", "--json")
    assert code == 0, out
    doc = json.loads(out)  # nothing but the document on stdout
    assert doc["rendered"] == sum(d["rendered"] for d in doc["datasets"].values()) > 0
    assert doc["frames_per_second"] > 0
    for report in doc["datasets"].values():
        stages = report["stages"]
        assert {"load", "write", "render.lidar", "render.radar"} <= set(stages)
        assert sum(s["share"] for s in stages.values()) == pytest.approx(1.0, abs=1e-3)
        assert all(s["ms_per_frame"] >= 0 for s in stages.values())
    code, out = run("data", "prepare", str(recipe_file), "-w", "0", "--json")
    again = json.loads(out)
    assert again["rendered"] == 0 and all(d["stages"] == {} for d in again["datasets"].values())
