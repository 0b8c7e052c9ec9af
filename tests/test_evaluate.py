"""The evaluation pipeline end to end on toy components registered for these tests."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from torch import nn

import mpr
from mpr.components import Augmentation, Dataset, Representation
from mpr.data.split import Split, SplitFrame
from mpr.errors import DatasetError, MprError, RecipeError
from mpr.evaluation import evaluate
from mpr.evaluation.variants import QueryVariant, parse_weather, rotation_variant, variant_view
from mpr.frames import Frame, PointCloud, Pose2D, SensorData, rotate_sensor_data
from mpr.spec import RunSpec
from mpr.validate import build_spec
from mpr.views import ViewImages

TURN = 2 * math.pi


class EvalPolar(Representation):
    """Point counts on a (range, azimuth) grid: a yaw turn is a column shift."""

    accepts = (PointCloud,)

    def __init__(self, rows: int = 6, cols: int = 36, max_range: float = 40.0) -> None:
        self.rows, self.cols, self.max_range = rows, cols, max_range

    @property
    def output_shape(self) -> tuple[int, int, int]:
        return (1, self.rows, self.cols)

    @property
    def rotation_step(self) -> float:
        return TURN / self.cols

    def render(self, data: SensorData) -> np.ndarray:
        pts = data.points.astype(np.float64)
        r = np.hypot(pts[:, 0], pts[:, 1])
        az = np.mod(np.arctan2(pts[:, 1], pts[:, 0]), TURN)
        keep = r < self.max_range
        row = (r[keep] / self.max_range * self.rows).astype(int)
        col = np.minimum((az[keep] / self.rotation_step).astype(int), self.cols - 1)
        img = np.zeros(self.output_shape, np.float32)
        np.add.at(img[0], (row, col), 1.0)
        return img

    def rotate_image(self, image: torch.Tensor, angle: float) -> torch.Tensor:
        return torch.roll(image, -round(angle / self.rotation_step), dims=-1)


class EvalCartesian(Representation):
    """Point counts on an x-y grid (no image rotation: it is re-rendered)."""

    accepts = (PointCloud,)

    def __init__(self, cells: int = 12, extent: float = 40.0) -> None:
        self.cells, self.extent = cells, extent

    @property
    def output_shape(self) -> tuple[int, int, int]:
        return (1, self.cells, self.cells)

    def render(self, data: SensorData) -> np.ndarray:
        ij = ((data.points[:, :2] + self.extent) / (2 * self.extent) * self.cells).astype(int)
        ok = ((ij >= 0) & (ij < self.cells)).all(axis=1)
        img = np.zeros(self.output_shape, np.float32)
        np.add.at(img[0], (ij[ok, 0], ij[ok, 1]), 1.0)
        return img


class EvalIdentity(nn.Module):
    def __init__(self, in_channels: int = 1) -> None:
        super().__init__()
        self.out_channels = in_channels

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x


class EvalProject(nn.Module):
    """A fixed random projection of the flattened feature map."""

    def __init__(self, in_channels: int = 1, in_shape: tuple | None = None, dim: int = 48) -> None:
        super().__init__()
        size = int(np.prod(in_shape)) if in_shape else in_channels
        self.fc = nn.Linear(size, dim, bias=False)
        with torch.no_grad():
            gen = torch.Generator().manual_seed(0)
            self.fc.weight.copy_(torch.randn(dim, size, generator=gen) / math.sqrt(dim))
        self.out_dim = dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc(x.flatten(1))


class EvalPointFilter(Augmentation):
    """Keeps the points ``keep`` marks, in every sensor."""

    sensors: list[str] | None = None

    def keep(self, points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        raise NotImplementedError

    def __call__(self, frame: Frame, rng: np.random.Generator) -> Frame:
        out = {}
        for name, data in frame.sensors.items():
            out[name] = PointCloud(data.points[self.keep(data.points, rng)], data.fields)
        return frame.with_sensors(**out)


class EvalDropout(EvalPointFilter):
    """Drops a random fraction of the points."""

    def __init__(self, fraction: float = 0.5, sensors: list[str] | None = None) -> None:
        self.fraction, self.sensors = fraction, sensors

    def keep(self, points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return rng.random(len(points)) >= self.fraction


class EvalRangeCut(EvalPointFilter):
    """Keeps the points nearer than ``max_range`` (a fog-like loss of the far returns)."""

    def __init__(self, max_range: float = 15.0, sensors: list[str] | None = None) -> None:
        self.max_range, self.sensors = max_range, sensors

    def keep(self, points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return np.hypot(points[:, 0], points[:, 1]) < self.max_range


class EvalWorld(Dataset):
    """Landmarks in a world file; a database drive along x and a second, offset drive of
    queries, plus one query far from every database frame."""

    def __init__(self, root: str = "", split: str = "drive", on_error: str = "raise") -> None:
        self.root = Path(root)
        self.name = split

    def check(self) -> None:
        if not (self.root / "world.npy").is_file():
            raise DatasetError(self.root / "world.npy", "missing landmark file")

    @property
    def sensors(self) -> dict[str, str]:
        return {"lidar": "points"}

    def _poses(self) -> dict[str, Pose2D]:
        poses = {f"db{i:02d}": Pose2D(-60.0 + 6.0 * i, 0.0) for i in range(21)}
        poses.update({f"q{i:02d}": Pose2D(-57.0 + 12.0 * i + 1.0, 0.8) for i in range(10)})
        poses["qfar"] = Pose2D(500.0, 500.0)
        return poses

    def split(self) -> Split:
        frames = {k: SplitFrame(k, p.x, p.y, p.yaw) for k, p in self._poses().items()}
        return Split(
            self.name,
            database=[f for k, f in frames.items() if k.startswith("db")],
            test_query=[f for k, f in frames.items() if k.startswith("q")],
        )

    def load(self, frame_id: str) -> Frame:
        pose = self._poses()[frame_id]
        world = np.load(self.root / "world.npy")
        local = world - np.array([pose.x, pose.y, 0.0])
        local = local[np.hypot(local[:, 0], local[:, 1]) < 40.0]
        return Frame(frame_id, 0.0, pose, {"lidar": PointCloud(local.astype(np.float32))})


@pytest.fixture(scope="module", autouse=True)
def toys() -> None:
    reg = mpr.get_registries()
    for kind, name, obj in [
        ("representations", "evaltest_polar", EvalPolar),
        ("representations", "evaltest_cartesian", EvalCartesian),
        ("encoders", "evaltest_identity", EvalIdentity),
        ("aggregators", "evaltest_project", EvalProject),
        ("augmentations", "evaltest_dropout", EvalDropout),
        ("augmentations", "evaltest_rangecut", EvalRangeCut),
        ("datasets", "evaltest_world", EvalWorld),
    ]:
        if name not in reg.kind(kind):
            reg.kind(kind).register(name, obj, plugin="tests")


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("world")
    rng = np.random.default_rng(0)
    xy = rng.uniform([-110, -45], [110, 45], size=(900, 2))
    np.save(root / "world.npy", np.column_stack([xy, np.zeros(len(xy))]))
    return root


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> str:
    return f"sqlite:///{tmp_path_factory.mktemp('mlflow') / 'mlflow.db'}"


def make_recipe(world: Path, tmp: Path, rep: str = "evaltest_polar") -> dict:
    return {
        "name": "evaltoy",
        "seed": 0,
        "device": "cpu",
        "precision": "fp32",
        "sensors": {
            "lidar": {"representation": {"name": rep}, "encoder": {"name": "evaltest_identity"}}
        },
        "branches": {"main": {"inputs": ["lidar"], "aggregator": {"name": "evaltest_project"}}},
        "descriptor": ["main"],
        "data": {
            "cache": str(tmp / "cache"),
            "test_radius": 9.0,
            "test": {
                "A": {"name": "evaltest_world", "root": str(world), "split": "a"},
                "B": {"name": "evaltest_world", "root": str(world), "split": "b"},
            },
        },
        "eval": {"recall_at": [10, 1, 5], "thresholds": 200, "batch_size": 4, "top_k_saved": 3},
        "train": {"output": str(tmp / "runs")},
    }


def spec(recipe: dict) -> RunSpec:
    return build_spec(recipe, mpr.get_registries())


def checkpoint_for(recipe: dict, path: Path) -> Path:
    from mpr.checkpoint import save_checkpoint
    from mpr.model import build_model

    model = build_model(spec(recipe))
    payload = {"recipe": recipe, "model": model.state_dict(), "epoch": 1, "run_id": "train-1"}
    return save_checkpoint(path, payload)


def test_evaluate_checkpoint_tracks_everything(world: Path, tmp_path: Path, store: str) -> None:
    from mpr.tracking import get_client

    recipe = make_recipe(world, tmp_path)
    ckpt = checkpoint_for(recipe, tmp_path / "model.pt")
    report = evaluate(
        spec(recipe), checkpoint=ckpt, tracking_uri=store, output_dir=tmp_path / "out"
    )
    metrics = report.metrics()
    assert report.splits == ["A", "B"]
    assert metrics["eval.A.ar1"] == metrics["eval.ar1"]
    assert {"eval.A.ar1", "eval.A.ar5", "eval.A.ar10", "eval.B.max_f1", "eval.A.pr_auc"} <= set(
        metrics
    )
    # nearby queries see almost the same landmarks: top-1 is right for every answerable one
    assert metrics["eval.A.ar1"] == 100.0
    assert metrics["eval.A.queries"] == 11 and metrics["eval.A.queries_without_positive"] == 1
    assert any("no database frame within 9 m" in n for n in report.notes)
    with report.result("A").csv_path.open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 11
    far = next(r for r in rows if r["query_id"] == "qfar")
    assert far["has_positive"] == "0" and far["correct_top1"] == "0"
    assert len(rows[0]["topk_ids"].split()) == 3
    client = get_client(store)
    run = client.get_run(report.run_id)
    assert run.info.status == "FINISHED"
    assert run.data.tags["mpr.kind"] == "eval"
    assert run.data.tags["mpr.train_run_id"] == "train-1"
    assert run.data.tags["mpr.eval.precision"] == "fp32"
    assert run.data.metrics["eval.ar1"] == 100.0
    assert run.data.params["eval.recall_at"] == "[10, 1, 5]"
    names = {a.path for a in client.list_artifacts(report.run_id, "eval")}
    assert {"eval/pr_A.png", "eval/recall_B.png", "eval/trajectory_A.png"} <= names
    assert {"eval/queries_A.csv", "eval/metrics.json"} <= names
    assert "recipe.yaml" in {a.path for a in client.list_artifacts(report.run_id)}
    ckpts = {a.path for a in client.list_artifacts(report.run_id, "checkpoint")}
    assert ckpts == {"checkpoint/model.pt"}


def test_rotation_rows_rounded_and_honest(world: Path, tmp_path: Path) -> None:
    recipe = make_recipe(world, tmp_path)
    report = evaluate(
        spec(recipe), rotate=[60, 105], splits=["A"], track=False, output_dir=tmp_path
    )
    keys = [r.key for r in report.results]
    assert keys[0] == "" and keys[1] == "rot60" and keys[2] in ("rot100", "rot110")
    assert any("105 deg is not a whole number of columns" in n for n in report.notes)
    assert "eval.A.rot60.ar1" in report.metrics()
    assert [label for label, _ in report.rows()][1].strip() == "rot 60 deg"


def test_a_database_described_turned_too_counts_each_frame_at_its_nearest_copy(
    world: Path, tmp_path: Path
) -> None:
    recipe = make_recipe(world, tmp_path)
    plain = evaluate(spec(recipe), rotate=[60], splits=["A"], track=False,
                     output_dir=tmp_path / "plain")  # fmt: skip
    recipe["eval"]["database_rotations"] = [0, 60, 60, 360]  # one turn: 60 degrees
    turned = evaluate(spec(recipe), rotate=[60], splits=["A"], track=False,
                      output_dir=tmp_path / "turned")  # fmt: skip
    assert any("database is also described turned by 60 deg" in n for n in turned.notes)
    rows = len(plain.database_xy["A"])
    for a, b in zip(plain.results, turned.results, strict=True):
        got, d = b.neighbours.indices, b.neighbours.distances
        assert ((got >= 0) & (got < rows)).all()  # database rows, not copies
        assert all(len(set(r)) == len(r) for r in got.tolist())  # each row once
        # more candidates per row: the nearest can only come closer
        assert (d[:, 0] <= a.neighbours.distances[:, 0] + 1e-6).all()
    # queries turned by 60 degrees find some database frames nearer at their turned copy
    nearer = turned.results[1].neighbours.distances[:, 0] < (
        plain.results[1].neighbours.distances[:, 0] - 1e-6
    )
    assert nearer.any()
    assert spec(make_recipe(world, tmp_path)).to_mapping(full=True)["eval"][
        "database_rotations"] == []


@pytest.mark.parametrize("rep", ["evaltest_polar", "evaltest_cartesian"])
def test_rotated_images_match_rendering_rotated_raw_data(
    world: Path, tmp_path: Path, rep: str
) -> None:
    from mpr.data.pipeline import DataPipeline

    recipe = make_recipe(world, tmp_path, rep)
    pipeline = DataPipeline(spec(recipe), recipe["data"]["test"]["A"])
    variant, note = rotation_variant(60, pipeline.renderer)
    assert note is None
    view = variant_view(variant, mpr.get_registries())
    got = ViewImages(pipeline, view).images(["q03", "db05"])["lidar"]
    r = pipeline.representations["lidar"]
    for k, fid in enumerate(["q03", "db05"]):
        raw = pipeline.load_frame(fid).sensors["lidar"]
        np.testing.assert_array_equal(got[k], r.render(rotate_sensor_data(raw, variant.angle)))


def test_weather_queries_only_and_deterministic(world: Path, tmp_path: Path) -> None:
    recipe = make_recipe(world, tmp_path)
    runs = [
        evaluate(
            spec(recipe),
            weather=["evaltest_dropout:fraction=0.6"],
            splits=["A"],
            track=False,
            output_dir=tmp_path / str(i),
        )
        for i in range(2)
    ]
    key = "eval.A.evaltest_dropout_fraction_0_6.ar1"
    assert runs[0].metrics()[key] == runs[1].metrics()[key]
    fogged = runs[0].result("A", "evaltest_dropout_fraction_0_6")
    clear = runs[0].result("A")
    np.testing.assert_array_equal(
        fogged.neighbours.distances, runs[1].result("A", fogged.key).neighbours.distances
    )
    assert not np.array_equal(fogged.neighbours.distances, clear.neighbours.distances)


def test_compare_precision_reports_delta(world: Path, tmp_path: Path) -> None:
    recipe = make_recipe(world, tmp_path)
    report = evaluate(
        spec(recipe), splits=["B"], compare_precision=True, track=False, output_dir=tmp_path
    )
    assert [r.precision for r in report.results] == ["fp32", "bf16"]
    m = report.metrics()
    assert m["eval.B.bf16_delta_ar1"] == pytest.approx(m["eval.B.bf16.ar1"] - m["eval.B.ar1"])
    assert report.to_dict()["precision"] == "fp32"


def test_bad_inputs_are_clear(world: Path, tmp_path: Path) -> None:
    recipe = make_recipe(world, tmp_path)
    with pytest.raises(RecipeError, match="valid: A, B"):
        evaluate(spec(recipe), splits=["C"], track=False, output_dir=tmp_path)
    other = make_recipe(world, tmp_path)
    other["branches"]["main"]["aggregator"]["dim"] = 8
    ckpt = checkpoint_for(other, tmp_path / "other.pt")
    with pytest.raises(MprError, match="do not fit"):
        evaluate(spec(recipe), checkpoint=ckpt, track=False, output_dir=tmp_path)
    no_tests = make_recipe(world, tmp_path)
    no_tests["data"].pop("test")
    with pytest.raises(RecipeError, match="data.test"):
        evaluate(spec(no_tests), track=False, output_dir=tmp_path)


def test_parse_weather() -> None:
    assert parse_weather("fog:visibility=50") == {"name": "fog", "visibility": 50}
    assert parse_weather("rain") == {"name": "rain"}
    assert parse_weather("fog:visibility=50,sensors=[lidar,radar],beta=0.02") == {
        "name": "fog",
        "visibility": 50,
        "sensors": ["lidar", "radar"],
        "beta": 0.02,
    }
    with pytest.raises(RecipeError, match="key=value"):
        parse_weather("fog:visibility")
    assert QueryVariant().clear


def test_cli_eval_json_and_table(world: Path, tmp_path: Path, monkeypatch) -> None:
    import json

    import yaml
    from typer.testing import CliRunner

    from mpr.cli import app

    monkeypatch.setenv("COLUMNS", "200")  # read live by the shared console; nothing pinned
    recipe = make_recipe(world, tmp_path)
    path = tmp_path / "toy.yaml"
    path.write_text(yaml.safe_dump(recipe))
    ckpt = checkpoint_for(recipe, tmp_path / "model.pt")
    runner = CliRunner()
    args = ["eval", str(path), "-c", str(ckpt), "--no-track", "-o", str(tmp_path / "o")]
    out = runner.invoke(app, [*args, "--json", "--rotate", "60", "--split", "A"])
    assert out.exit_code == 0, out.output
    doc = json.loads(out.stdout)
    assert doc["metrics"]["eval.A.ar1"] == 100.0
    assert [r["row"] for r in doc["results"]] == ["clear", "rot60"]
    table = runner.invoke(app, [*args, "--quiet", "--set", "eval.recall_at=[1,5,10]"])
    assert table.exit_code == 0, table.output
    assert "AR@1" in table.stdout and "max F1" in table.stdout and "evaltoy" in table.stdout
    bad = runner.invoke(app, [*args, "--rotate", "sixty"])
    assert bad.exit_code == 1 and "comma-separated degrees" in bad.output


def test_a_failed_evaluation_writes_nothing(world: Path, tmp_path: Path) -> None:
    recipe = make_recipe(world, tmp_path)
    out = tmp_path / "out"
    first = evaluate(spec(recipe), splits=["A"], track=False, output_dir=out)
    assert (out / "metrics.json").is_file() and first.result("A").csv_path.parent == out
    before = sorted(p.name for p in out.iterdir())
    recipe["data"]["test"]["B"]["root"] = str(tmp_path / "missing")  # fails after A is done
    with pytest.raises(DatasetError, match="missing landmark file"):
        evaluate(spec(recipe), track=False, output_dir=out)
    assert sorted(p.name for p in out.iterdir()) == before  # the earlier results, untouched
    with pytest.raises(DatasetError, match="missing landmark file"):
        evaluate(spec(recipe), track=False, output_dir=tmp_path / "fresh")
    assert not (tmp_path / "fresh").exists() or not list((tmp_path / "fresh").iterdir())
    assert not [p for p in tmp_path.iterdir() if ".partial-" in p.name]
    again = evaluate(spec(make_recipe(world, tmp_path)), track=False, output_dir=out)
    assert (out / "metrics.json").is_file() and (out / "queries_B.csv").is_file()
    assert again.to_dict()["results"][0]["queries_csv"] == str(out / "queries_A.csv")


def sweep_script() -> Any:
    """scripts/branch_weight_sweep.py, imported as a module."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "scripts" / "branch_weight_sweep.py"
    module_spec = importlib.util.spec_from_file_location("branch_weight_sweep", path)
    assert module_spec is not None and module_spec.loader is not None
    script = importlib.util.module_from_spec(module_spec)
    module_spec.loader.exec_module(script)
    return script


def test_branch_weight_sweep_matches_evaluate_at_the_ends(world: Path, tmp_path: Path) -> None:
    script = sweep_script()
    recipe = make_recipe(world, tmp_path)
    recipe["branches"]["aux"] = {"inputs": ["lidar"],
                                 "aggregator": {"name": "evaltest_project", "dim": 24}}
    recipe["descriptor"] = ["main", "aux"]
    ckpt = checkpoint_for(recipe, tmp_path / "two.pt")
    weather = "evaltest_dropout:fraction=0.6"
    out = tmp_path / "sweep.json"
    assert script.main([str(ckpt), "--branch", "main", "--weights", "0,1", "--split", "A",
                        "--condition", "clear", "--condition", weather,
                        "--json", str(out)]) == 0
    ar1 = json.loads(out.read_text())["ar1"]
    aux_only = {**recipe, "descriptor": ["aux"]}
    for weight, rec in (("1", recipe), ("0", aux_only)):
        report = evaluate(spec(rec), checkpoint=ckpt, weather=[weather], splits=["A"],
                          track=False, output_dir=tmp_path / f"eval{weight}")
        metrics = report.metrics()
        assert ar1["clear"][weight] == pytest.approx(metrics["eval.A.ar1"])
        assert ar1[weather][weight] == pytest.approx(
            metrics["eval.A.evaltest_dropout_fraction_0_6.ar1"])
    assert ar1["clear"]["0"] != ar1["clear"]["1"]


def test_branch_weight_sweep_searches_the_turned_database_copies(
    world: Path, tmp_path: Path
) -> None:
    script = sweep_script()
    recipe = make_recipe(world, tmp_path)
    recipe["branches"]["aux"] = {"inputs": ["lidar"],
                                 "aggregator": {"name": "evaltest_project", "dim": 24}}
    recipe["descriptor"] = ["main", "aux"]
    recipe["eval"]["database_rotations"] = [60, 120, 180]
    ckpt = checkpoint_for(recipe, tmp_path / "turns.pt")
    weather = "evaltest_dropout:fraction=0.6"
    out = tmp_path / "sweep.json"
    assert script.main([str(ckpt), "--weights", "1", "--branch", "main", "--split", "A",
                        "--condition", weather, "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["database_rotations"] == [60.0, 120.0, 180.0]
    turned = evaluate(spec(recipe), checkpoint=ckpt, weather=[weather], splits=["A"],
                      track=False, output_dir=tmp_path / "turned").metrics()
    key = "eval.A.evaltest_dropout_fraction_0_6.ar1"
    assert result["ar1"][weather]["1"] == pytest.approx(turned[key])
    plain = evaluate(spec({**recipe, "eval": {**recipe["eval"], "database_rotations": []}}),
                     checkpoint=ckpt, weather=[weather], splits=["A"], track=False,
                     output_dir=tmp_path / "plain").metrics()
    assert plain[key] != turned[key]  # the turns matter here, so the test can tell


def two_part_recipe(world: Path, tmp_path: Path) -> dict:
    recipe = make_recipe(world, tmp_path)
    recipe["branches"]["aux"] = {"inputs": ["lidar"],
                                 "aggregator": {"name": "evaltest_project", "dim": 24}}
    recipe["descriptor"] = ["main", "aux"]
    return recipe


def test_a_gate_leaves_the_part_out_of_queries_whose_range_profile_is_unlike_the_map(
    world: Path, tmp_path: Path
) -> None:
    recipe = two_part_recipe(world, tmp_path)
    ckpt = checkpoint_for(recipe, tmp_path / "two.pt")
    gated = {**recipe, "branches": {**recipe["branches"], "main": {
        **recipe["branches"]["main"], "gate": {"sensor": "lidar", "low": 0, "percentile": 1}}}}
    weather = "evaltest_rangecut:max_range=12"
    key = "eval.A.evaltest_rangecut_max_range_12.ar1"
    runs = {name: evaluate(spec(rec), checkpoint=ckpt, weather=[weather], splits=["A"],
                           track=False, output_dir=tmp_path / name)
            for name, rec in (("gated", gated), ("plain", recipe),
                              ("aux", {**recipe, "descriptor": ["aux"]}))}
    metrics = {name: report.metrics() for name, report in runs.items()}
    # every cut query is gated: with low 0 it is searched on the aux part alone
    assert any("evaltest_rangecut" in n and "100.0% of the queries gated (main weight x 0)" in n
               for n in runs["gated"].notes)
    assert metrics["gated"][key] == pytest.approx(metrics["aux"][key])
    assert metrics["plain"][key] != pytest.approx(metrics["aux"][key])  # the gate mattered
    # clear queries look like the map but the one far from it (no points at all: 1 of 11),
    # which has no database frame near it either: AR@1 is the ungated model's
    assert "A queries: 9.1% of the queries gated (main weight x 0)" in runs["gated"].notes
    assert metrics["gated"]["eval.A.ar1"] == pytest.approx(metrics["plain"]["eval.A.ar1"])


def test_a_gate_needs_a_polar_sensor_of_a_descriptor_part(world: Path, tmp_path: Path) -> None:
    recipe = make_recipe(world, tmp_path, rep="evaltest_cartesian")
    recipe["branches"]["main"]["gate"] = {"sensor": "lidar"}
    ckpt = checkpoint_for(recipe, tmp_path / "cart.pt")
    with pytest.raises(RecipeError, match=r"branches\.main\.gate\.sensor.*polar"):
        evaluate(spec(recipe), checkpoint=ckpt, splits=["A"], track=False,
                 output_dir=tmp_path / "cart")


def test_a_gate_reads_each_query_rows_profiles_once_for_both_precisions(
    world: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import importlib

    evaluate_module = importlib.import_module("mpr.evaluation.evaluate")
    calls: list[int] = []
    real = evaluate_module.sensor_profiles

    def counting(source: Any, sensor: str, ids: list[str]) -> np.ndarray:
        calls.append(len(ids))
        return real(source, sensor, ids)

    monkeypatch.setattr(evaluate_module, "sensor_profiles", counting)
    recipe = two_part_recipe(world, tmp_path)
    recipe["branches"]["main"]["gate"] = {"sensor": "lidar", "low": 0}
    ckpt = checkpoint_for(recipe, tmp_path / "two.pt")
    report = evaluate(spec(recipe), checkpoint=ckpt, splits=["A"], compare_precision=True,
                      track=False, output_dir=tmp_path / "both")
    assert {r.precision for r in report.results} == {"fp32", "bf16"}
    assert calls == [11]  # the clear queries, searched at fp32 and at bf16
    assert "A queries (bf16): 9.1% of the queries gated (main weight x 0)" in report.notes
