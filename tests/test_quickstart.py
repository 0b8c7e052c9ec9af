"""``mpr quickstart`` end to end on the synthesized town (shortened training)."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from mpr.cli import app
from mpr.plugins import get_registries
from mpr.quickstart import ensure_dataset, run_quickstart

REPO = Path(__file__).resolve().parents[1]
RECIPES = REPO / "mpr" / "recipes" / "quickstart"


def overrides(tmp: Path, epochs: int) -> list[str]:
    root = tmp / "data" / "quickstart"
    return [
        f"data.train.root={root}",
        f"data.test.town.root={root}",
        f"data.cache={tmp / 'cache'}",
        f"train.output={tmp / 'runs'}",
        f"tracking.uri=sqlite:///{tmp / 'mlflow.db'}",
        f"train.epochs={epochs}",
    ]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("quickstart")


def test_quickstart_end_to_end_logs_to_mlflow(workdir: Path) -> None:
    result = run_quickstart(RECIPES / "fusion.yaml", registries=get_registries(),
                            overrides=overrides(workdir, 1), weather=["fog:visibility=50"],
                            quiet=True, log=lambda _: None)
    assert (workdir / "data" / "quickstart" / "simworld.json").exists()
    assert [r.label for r in result.rows] == ["fusion (untrained)", "fusion"]
    assert result.conditions == ["clear", "fog (visibility=50)"]
    for row in result.rows:
        for metrics in row.conditions.values():
            assert 0.0 <= metrics["ar1"] <= metrics["ar5"] <= metrics["ar10"] <= 100.0
    assert result.checkpoints["fusion"].exists()
    import mlflow

    client = mlflow.tracking.MlflowClient(f"sqlite:///{workdir / 'mlflow.db'}")
    run = client.get_run(result.rows[1].run_id)
    assert run.info.status == "FINISHED"
    assert "eval.ar1" in run.data.metrics and "train.loss" in run.data.metrics
    assert run.data.params["train.epochs"] == "1"


@pytest.fixture(scope="module")
def town(workdir: Path) -> Path:
    """The quickstart town under ``workdir`` (synthesized here unless a test already did)."""
    root = workdir / "data" / "quickstart"
    ensure_dataset(root, seed=0, registries=get_registries())
    return root


def test_quickstart_command_reuses_the_dataset(workdir: Path, town: Path) -> None:
    args = ["quickstart", "--recipe", str(RECIPES / "radar_only.yaml"), "--weather",
            "fog:visibility=50", "--quiet"]
    for o in overrides(workdir, 1):
        args += ["--set", o]
    out = CliRunner().invoke(app, args, env={"COLUMNS": "200"})
    assert out.exit_code == 0, out.output
    assert "using the dataset in" in out.output  # synthesized before (fixture or test above)
    assert "radar_only (untrained)" in out.output and "mlflow ui --backend-store-uri" in out.output


@pytest.mark.slow
def test_trained_fusion_model_clearly_beats_untrained(tmp_path: Path) -> None:
    recipe = RECIPES / "fusion.yaml"
    result = run_quickstart(recipe, registries=get_registries(),
                            overrides=overrides(tmp_path, 8)[:-1], quiet=True, log=lambda _: None)
    assert result.ar1("fusion") > result.ar1("fusion (untrained)") + 20.0


@pytest.mark.slow
@pytest.mark.parametrize("recipe", ["lidar_only", "radar_only"])
def test_single_sensor_models_do_not_collapse_on_another_town(
    recipe: str, tmp_path_factory: pytest.TempPathFactory
) -> None:
    # version 0.1's LiDAR-only model collapsed on the seed-1 town (lazy triplet at its margin)
    tmp = tmp_path_factory.getbasetemp() / "town-seed-1"
    result = run_quickstart(
        RECIPES / f"{recipe}.yaml", registries=get_registries(), seed=1,
        overrides=[*overrides(tmp, 8)[:-1], f"train.output={tmp / recipe}"],
        quiet=True, log=lambda _: None,
    )  # fmt: skip
    assert result.ar1(recipe) > result.ar1(f"{recipe} (untrained)") + 20.0
