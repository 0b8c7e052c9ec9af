"""``precision: auto`` as a recipe value: recipe check, ``mpr eval`` (one decision through
``mpr.fastpath``, shown and in ``--json``) and training (resolved once, logged as tags).

The AMX-BF16 probe and the bf16-vs-fp32 cosine are patched, so the outcome does not depend on
the machine the tests run on; the bf16 path itself really runs (emulated where there is no AMX).
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import pytest
import torch
import yaml
from toys import training as train_toys
from toys.data import register_toys, toy_recipe, write_toy_dataset
from toys.model import toy_recipe as model_recipe
from toys.model import toy_registries
from toys.training import one_thread  # noqa: F401 (autouse fixture)
from typer.testing import CliRunner

import mpr
from mpr import fastpath
from mpr.cli import app
from mpr.devices import autocast, check_precision, training_precision
from mpr.errors import RecipeError
from mpr.evaluation import evaluate
from mpr.recipe import recipe_from_dict
from mpr.validate import build_spec, check_recipe

PREFIX = "autotoy"


@pytest.fixture(scope="module", autouse=True)
def _toys() -> None:
    reg = mpr.get_registries()
    if f"{PREFIX}_dataset" not in reg.datasets:
        register_toys(reg, PREFIX)
    train_toys.register(reg)


@pytest.fixture(scope="module")
def eval_recipe(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    tmp = tmp_path_factory.mktemp("auto-eval")
    recipe = toy_recipe(write_toy_dataset(tmp / "ds", frames=30), tmp / "cache", prefix=PREFIX)
    recipe.update(device="cpu", precision="auto", eval={"batch_size": 4})
    recipe["data"]["workers"] = 0
    recipe["train"] = {"output": str(tmp / "runs")}
    return recipe


def amx(monkeypatch: pytest.MonkeyPatch, present: bool, cosine: float | None = None) -> None:
    """Pretend the CPU has (or lacks) AMX-BF16; with ``cosine``, bf16 matches fp32 that well."""
    monkeypatch.setattr(fastpath, "cpu_has_amx_bf16", lambda: present)
    if cosine is not None:
        monkeypatch.setattr(fastpath, "output_cosine", lambda a, b: cosine)


def requested_precisions(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """The precision of every ``InferenceModel`` made from now on."""
    seen: list[str] = []
    init = fastpath.InferenceModel.__init__

    def spy(self: Any, model: Any, device: Any, precision: str = "auto", **kw: Any) -> None:
        seen.append(precision)
        init(self, model, device, precision, **kw)

    monkeypatch.setattr(fastpath.InferenceModel, "__init__", spy)
    return seen


# ---- recipe values -------------------------------------------------------------------------


def test_recipe_check_accepts_auto_and_rejects_others_with_the_valid_values() -> None:
    recipe = model_recipe()
    recipe["precision"] = "auto"
    assert check_recipe(recipe_from_dict(recipe), toy_registries()) == []
    assert build_spec(recipe, toy_registries()).run.precision == "auto"
    recipe["precision"] = "fp16"
    problems = {p.path: p for p in check_recipe(recipe_from_dict(recipe), toy_registries())}
    assert list(problems) == ["precision"]
    assert "'fp16' is not one of fp32, bf16, auto" in problems["precision"].message
    with pytest.raises(RecipeError, match=r"precision: 'fp16' is not one of fp32, bf16, auto"):
        build_spec(recipe, toy_registries())
    with pytest.raises(
        RecipeError, match=r"precision 'fp16' is not valid; valid: fp32, bf16, auto"
    ):
        check_precision("fp16")
    assert check_precision(" AUTO ") == "auto"


def test_recipe_check_cli_accepts_auto(eval_recipe: dict, tmp_path: Path) -> None:
    path = tmp_path / "auto.yaml"
    path.write_text(yaml.safe_dump(eval_recipe))
    ok = CliRunner().invoke(app, ["recipe", "check", str(path)])
    assert ok.exit_code == 0, ok.output
    bad = CliRunner().invoke(app, ["recipe", "check", str(path), "--set", "precision=fp16"])
    assert bad.exit_code == 1
    assert "precision" in bad.output and "fp32, bf16, auto" in bad.output


def test_auto_never_reaches_autocast() -> None:
    with pytest.raises(RecipeError, match="must be resolved"):
        autocast(torch.device("cpu"), "auto")


# ---- evaluation ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("present", "cosine", "want", "words"),
    [
        (True, 1.0, "bf16", ["CPU has AMX-BF16", "match fp32", "cosine 1.000000"]),
        (True, 0.5, "fp32", ["CPU has AMX-BF16", "differ from fp32", "cosine 0.500000"]),
        (False, None, "fp32", ["CPU has no AMX-BF16"]),
    ],
)
def test_eval_auto_decides_once_and_reports_it(
    eval_recipe: dict,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    present: bool,
    cosine: float | None,
    want: str,
    words: list[str],
) -> None:
    amx(monkeypatch, present, cosine)
    made = requested_precisions(monkeypatch)
    spec = build_spec(eval_recipe, mpr.get_registries())
    report = evaluate(spec, track=False, output_dir=tmp_path / "out")
    assert made.count("auto") == 1  # one decision for the whole evaluation
    assert set(made[1:]) == {want}  # database and queries at the chosen precision
    assert report.precision == want
    assert {r.precision for r in report.results} == {want}
    assert report.precision_requested == "auto"
    assert all(w in report.precision_reason for w in words), report.precision_reason
    doc = report.to_dict()
    assert (doc["precision"], doc["precision_reason"]) == (want, report.precision_reason)
    assert report.precision_line().startswith(f"precision: {want} (auto: ")


def test_eval_fixed_precision_says_so(
    eval_recipe: dict, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    amx(monkeypatch, False)
    made = requested_precisions(monkeypatch)
    spec = build_spec(eval_recipe, mpr.get_registries())
    report = evaluate(spec, precision="bf16", track=False, output_dir=tmp_path / "out")
    assert "auto" not in made and report.precision == "bf16"
    assert report.precision_reason == (
        "bf16 asked for, but CPU has no AMX-BF16 (bf16 would be emulated, slower than fp32)"
    )
    assert report.precision_line().startswith("precision: bf16 (bf16 asked for")


def test_cli_eval_prints_and_writes_the_choice(
    eval_recipe: dict, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    amx(monkeypatch, True, 1.0)
    fp32 = copy.deepcopy(eval_recipe)
    fp32["precision"] = "fp32"  # auto comes from the option
    path = tmp_path / "recipe.yaml"
    path.write_text(yaml.safe_dump(fp32))
    args = ["eval", str(path), "--precision", "auto", "--no-track", "-o", str(tmp_path / "o")]
    runner = CliRunner()
    out = runner.invoke(app, [*args, "--json"])
    assert out.exit_code == 0, out.output
    doc = json.loads(out.stdout)
    assert doc["precision"] == "bf16" and doc["precision_requested"] == "auto"
    assert doc["precision_reason"].startswith("CPU has AMX-BF16; bf16 outputs match fp32")
    amx(monkeypatch, False)
    table = runner.invoke(app, [*args, "--quiet"], env={"COLUMNS": "200"})
    assert table.exit_code == 0, table.output
    assert "precision: fp32 (auto: CPU has no AMX-BF16" in table.stdout
    bad = runner.invoke(app, [*args[:2], "--precision", "fp16", "--no-track"])
    assert bad.exit_code == 1 and "valid: fp32, bf16, auto" in bad.output


# ---- training ------------------------------------------------------------------------------


def test_training_auto_resolves_once_and_logs_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from mlflow.tracking import MlflowClient

    from mpr.training import train, trainer

    amx(monkeypatch, True)
    decisions: list[str] = []
    casts: list[str] = []
    described: list[str] = []

    def decide(device: torch.device, precision: str | None) -> fastpath.PrecisionChoice:
        decisions.append(str(precision))
        return training_precision(device, precision)

    def cast(device: torch.device, precision: str) -> Any:
        casts.append(precision)
        return autocast(device, precision)

    def describe(*args: Any, **kw: Any) -> Any:
        described.append(args[5])
        return compute(*args, **kw)

    compute = trainer.compute_descriptors
    monkeypatch.setattr(trainer, "training_precision", decide)
    monkeypatch.setattr(trainer, "autocast", cast)
    monkeypatch.setattr(trainer, "compute_descriptors", describe)
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    recipe = train_toys.recipe(tmp_path, epochs=1)
    recipe.update(precision="auto", tracking={"enabled": True, "uri": uri})
    result = train(build_spec(recipe, mpr.get_registries()), quiet=True)
    assert decisions == ["auto"]
    assert casts and set(casts) == {"bf16"}
    assert described and set(described) == {"bf16"}
    tags = MlflowClient(tracking_uri=uri).get_run(result.run_id).data.tags
    assert tags["mpr.train.precision"] == "bf16"
    assert tags["mpr.train.precision_reason"] == "CPU has AMX-BF16"


def test_training_auto_keeps_fp32_without_bf16_support(monkeypatch: pytest.MonkeyPatch) -> None:
    amx(monkeypatch, False)
    cpu = torch.device("cpu")
    choice = training_precision(cpu, "auto")
    assert (choice.requested, choice.precision) == ("auto", "fp32")
    assert choice.reason.startswith("CPU has no AMX-BF16")
    assert training_precision(cpu, "bf16").precision == "bf16"
    assert training_precision(cpu, None).reason == "fp32 asked for"


def test_an_index_decides_auto_once_for_all_its_chunks(monkeypatch: pytest.MonkeyPatch) -> None:
    from types import SimpleNamespace

    import numpy as np

    from mpr import fastpath, indexing, inference
    from mpr.data.split import SplitFrame
    from mpr.fastpath import PrecisionChoice

    decided: list[int] = []
    used: list[str] = []

    def decide(model, device, sample):  # noqa: ANN001, ANN202
        decided.append(len(sample["x"]))
        return PrecisionChoice("auto", "bf16", "patched")

    def describe(network, pipeline, ids, batch_size, device, precision, progress=None):  # noqa: ANN001, ANN202
        used.append(precision)
        return np.zeros((len(ids), 2), np.float32)

    monkeypatch.setattr(fastpath, "decide_auto_precision", decide)
    monkeypatch.setattr(inference, "compute_descriptors", describe)
    frames = [SplitFrame(f"f{i}", float(i), 0.0) for i in range(10)]
    pipeline = SimpleNamespace(images=lambda ids: {"x": np.zeros((len(ids), 1))})
    session = indexing.Session("town", "database", pipeline, frames)  # type: ignore[arg-type]
    model = SimpleNamespace(network=None, device="cpu", precision="auto")
    chunks = list(indexing.describe_session(model, session, chunk=3))  # type: ignore[arg-type]
    assert len(chunks) == 4 and decided == [fastpath.CHECK_FRAMES] and used == ["bf16"] * 4
    model.precision = "fp32"
    used.clear()
    list(indexing.describe_session(model, session, chunk=5))  # type: ignore[arg-type]
    assert used == ["fp32", "fp32"] and len(decided) == 1
