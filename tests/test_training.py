"""End-to-end training on a toy loop dataset: losses, determinism, resume, NaN, MLflow, CLI."""

from __future__ import annotations

import copy
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import torch
import yaml
from toys import training as toys
from toys.training import one_thread  # noqa: F401 (autouse fixture)

import mpr
from mpr.checkpoint import load_checkpoint
from mpr.errors import TrainingError
from mpr.spec import RunSpec
from mpr.training import TrainingInterrupted, train
from mpr.validate import build_spec

STEPS_PER_EPOCH = 6  # 12 training queries, batch 2
CALLS_PER_STEP = 2  # two losses




@pytest.fixture(autouse=True)
def _toys() -> None:
    toys.register(mpr.get_registries())
    toys.Triplet.interrupt_after = 0
    toys.Triplet.signal_after = 0
    toys.Triplet.delay = 0.0
    toys.Triplet.calls = 0


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> str:
    """One sqlite MLflow store for the module (creating its schema takes seconds)."""
    return f"sqlite:///{tmp_path_factory.mktemp('mlflow') / 'mlflow.db'}"


@pytest.fixture(scope="module")
def baseline(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """An uninterrupted two-epoch run (tracking off)."""
    toys.register(mpr.get_registries())
    tmp = tmp_path_factory.mktemp("baseline")
    result = train(spec(toys.recipe(tmp)), quiet=True)
    return {"result": result, "checkpoint": load_checkpoint(result.checkpoint)}


def spec(recipe: dict) -> RunSpec:
    return build_spec(recipe, mpr.get_registries())


def same_weights(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def tracked(recipe: dict, uri: str) -> dict:
    recipe = copy.deepcopy(recipe)
    recipe["tracking"] = {"enabled": True, "uri": uri}
    return recipe


def mlflow_run(uri: str, run_id: str):
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=uri)
    return client, client.get_run(run_id)


def test_two_epochs_write_checkpoints_and_history(baseline: dict) -> None:
    result = baseline["result"]
    ckpt_dir = result.run_dir / "checkpoints"
    names = sorted(p.name for p in ckpt_dir.glob("*.pt"))
    assert names == ["best.pt", "epoch_001.pt", "epoch_002.pt", "last.pt"]
    assert result.run_dir.parent.name == "toy-training"
    doc = baseline["checkpoint"]
    assert doc["format"] == "mpr-checkpoint" and doc["epoch"] == 2
    assert doc["run_id"] == result.run_id
    assert doc["recipe"]["train"]["negatives"] == 3
    assert [int(h["epoch"]) for h in result.history] == [1, 2]
    for h in result.history:
        terms = h["train.loss.train_toy_triplet"] + h["train.loss.train_toy_decaying"]
        assert h["train.loss"] == pytest.approx(terms)
        assert 0.0 <= h["val.ar1"] <= 100.0 and h["samples_per_s"] > 0
    # StepLR(1, 0.8) from 3e-3, logged per epoch
    assert [h["lr"] for h in result.history] == pytest.approx([3e-3, 2.4e-3])


def test_loss_decreases(tmp_path: Path) -> None:
    recipe = toys.recipe(tmp_path, epochs=4, mining=False, lr=1e-3)
    for branch in recipe["branches"].values():
        branch["aggregator"]["dropout"] = 0.0
    recipe["losses"] = [{"name": "train_toy_triplet", "margin": 0.5}]
    result = train(spec(recipe), quiet=True)
    losses = [h["train.loss"] for h in result.history]
    assert losses[-1] < 0.95 * losses[0], losses


def test_same_seed_same_weights_other_seed_differs(baseline: dict, tmp_path: Path) -> None:
    again = train(spec(toys.recipe(tmp_path / "a")), quiet=True)
    assert same_weights(load_checkpoint(again.checkpoint)["model"], baseline["checkpoint"]["model"])
    other = toys.recipe(tmp_path / "b")
    other["seed"] = 1
    differs = train(spec(other), quiet=True)
    assert not same_weights(
        load_checkpoint(differs.checkpoint)["model"], baseline["checkpoint"]["model"]
    )


def test_branch_weights_do_not_change_training(baseline: dict, tmp_path: Path) -> None:
    recipe = toys.recipe(tmp_path)
    first = next(iter(recipe["branches"]))
    recipe["branches"][first]["weight"] = 0.3
    weighted = train(spec(recipe), quiet=True)
    assert same_weights(load_checkpoint(weighted.checkpoint)["model"],
                        baseline["checkpoint"]["model"])
    assert [h["val.ar1"] for h in weighted.history] == [
        h["val.ar1"] for h in baseline["result"].history]


def test_interrupt_in_epoch_two_then_resume_matches(baseline: dict, tmp_path: Path) -> None:
    # abandon the third step of epoch 2 (inside the first loss)
    toys.Triplet.interrupt_after = STEPS_PER_EPOCH * CALLS_PER_STEP + 2 * CALLS_PER_STEP + 1
    with pytest.raises(TrainingInterrupted) as info:
        train(spec(toys.recipe(tmp_path)), quiet=True)
    assert info.value.exit_code == 130
    run_dirs = list((tmp_path / "runs" / "toy-training").iterdir())
    assert len(run_dirs) == 1
    last = load_checkpoint(run_dirs[0] / "checkpoints" / "last.pt")
    assert last["epoch"] == 1 and last["position"]["epoch"] == 2 and last["position"]["step"] == 2
    assert not (run_dirs[0] / "checkpoints" / "epoch_002.pt").exists()

    toys.Triplet.interrupt_after = 0
    resumed = train(resume=run_dirs[0], registries=mpr.get_registries(), quiet=True)
    assert resumed.run_id == run_dirs[0].name
    final = load_checkpoint(resumed.checkpoint)
    assert final["epoch"] == 2 and "position" not in final
    assert same_weights(final["model"], baseline["checkpoint"]["model"])
    adam = baseline["checkpoint"]["optimizer"]["state"][0]
    assert same_weights(final["optimizer"]["state"][0], adam)
    assert [h["train.loss"] for h in resumed.history] == pytest.approx(
        [h["train.loss"] for h in baseline["result"].history]
    )


def test_sigterm_saves_marks_killed_and_resumes_same_run(
    baseline: dict, tmp_path: Path, store: str
) -> None:
    # SIGTERM during the fourth step of epoch 2: that step finishes, then training stops
    toys.Triplet.signal_after = STEPS_PER_EPOCH * CALLS_PER_STEP + 3 * CALLS_PER_STEP + 1
    recipe = tracked(toys.recipe(tmp_path), store)
    handler = signal.getsignal(signal.SIGTERM)
    with pytest.raises(TrainingInterrupted) as info:
        train(spec(recipe), quiet=True)
    assert info.value.exit_code == 143
    assert signal.getsignal(signal.SIGTERM) == handler  # handlers restored
    (run_dir,) = (tmp_path / "runs" / "toy-training").iterdir()
    stopped = load_checkpoint(run_dir / "checkpoints" / "last.pt")
    assert stopped["position"]["step"] == 4
    _, run = mlflow_run(store, run_dir.name)
    assert run.info.status == "KILLED"

    toys.Triplet.signal_after = 0
    resumed = train(spec(recipe), resume=run_dir.name, quiet=True)
    assert resumed.run_id == run_dir.name
    final = load_checkpoint(resumed.checkpoint)["model"]
    assert same_weights(final, baseline["checkpoint"]["model"])
    client, run = mlflow_run(store, run_dir.name)
    assert run.info.status == "FINISHED"
    assert sorted(m.step for m in client.get_metric_history(run_dir.name, "train.loss")) == [1, 2]


def test_resume_from_epoch_checkpoint_extends_training(baseline: dict, tmp_path: Path) -> None:
    recipe = toys.recipe(tmp_path, epochs=1)
    first = train(spec(recipe), quiet=True)
    assert load_checkpoint(first.checkpoint)["epoch"] == 1
    with pytest.raises(TrainingError, match="only train.epochs may change"):
        train(spec(toys.recipe(tmp_path, epochs=2, lr=1.0)), resume=first.checkpoint, quiet=True)
    longer = train(spec(toys.recipe(tmp_path, epochs=2)), resume=first.checkpoint,
                   quiet=True)
    final = load_checkpoint(longer.checkpoint)["model"]
    assert same_weights(final, baseline["checkpoint"]["model"])


def test_init_from_starts_the_named_modules_once_and_not_on_resume(
    baseline: dict, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from mpr.training import warm_start

    calls: list[tuple[str, tuple[str, ...]]] = []
    real = warm_start.start_modules_from

    def recording(model: torch.nn.Module, checkpoint: str, modules: tuple[str, ...]) -> int:
        calls.append((str(checkpoint), tuple(modules)))
        return real(model, checkpoint, modules)

    monkeypatch.setattr(warm_start, "start_modules_from", recording)
    source = str(baseline["result"].checkpoint)
    recipe = toys.recipe(tmp_path, epochs=1)
    recipe["train"]["init_from"] = {"checkpoint": source, "modules": ["aggregators.radar"]}
    first = train(spec(recipe), quiet=True)
    assert calls == [(source, ("aggregators.radar",))]
    started = load_checkpoint(first.checkpoint)["model"]
    plain = load_checkpoint(train(spec(toys.recipe(tmp_path / "plain", epochs=1)),
                                  quiet=True).checkpoint)["model"]
    assert not same_weights(started, plain)  # the start changed what training made
    recipe["train"]["epochs"] = 2
    train(spec(recipe), resume=first.checkpoint, quiet=True)
    assert len(calls) == 1  # a resumed run keeps its own weights


def test_nan_loss_stops_and_keeps_last_good_checkpoint(tmp_path: Path, store: str) -> None:
    recipe = tracked(toys.recipe(tmp_path, epochs=3), store)
    recipe["losses"][1]["nan_from_epoch"] = 2
    with pytest.raises(TrainingError) as info:
        train(spec(recipe), quiet=True)
    message = str(info.value)
    assert "train_toy_decaying" in message and "epoch 2, step 1" in message and "nan" in message
    (run_dir,) = (tmp_path / "runs" / "toy-training").iterdir()
    assert load_checkpoint(run_dir / "checkpoints" / "last.pt")["epoch"] == 1
    assert not (run_dir / "checkpoints" / "epoch_002.pt").exists()
    _, run = mlflow_run(store, run_dir.name)
    assert run.info.status == "FAILED"


def test_mlflow_run_has_params_metrics_and_checkpoint(tmp_path: Path, store: str) -> None:
    result = train(spec(tracked(toys.recipe(tmp_path), store)), quiet=True)
    client, run = mlflow_run(store, result.run_id)
    assert run.info.status == "FINISHED"
    assert run.data.params["train.negatives"] == "3"
    assert run.data.params["losses.1.name"] == "train_toy_decaying"
    for key in ("train.loss", "train.loss.train_toy_triplet", "lr", "val.ar1", "epoch_time_s",
                "samples_per_s"):
        history = client.get_metric_history(result.run_id, key)
        assert sorted(m.step for m in history) == [1, 2], key
    artifacts = [a.path for a in client.list_artifacts(result.run_id, "checkpoints")]
    assert artifacts == ["checkpoints/last.pt"]
    assert run.data.tags["mpr.run_dir"] == str(result.run_dir.resolve())


SCRIPT = textwrap.dedent(
    """
    import sys
    import mpr
    from toys import training as toys
    from mpr.cli import app
    toys.register(mpr.get_registries())
    toys.Triplet.delay = float({delay!r})
    app(sys.argv[1:], prog_name="mpr")
    """
)


@pytest.mark.slow
def test_cli_sigterm_exits_143_and_resume_matches(
    baseline: dict, tmp_path: Path, store: str
) -> None:
    recipe = tracked(toys.recipe(tmp_path), store)
    recipe_file = tmp_path / "toy.yaml"
    recipe_file.write_text(yaml.safe_dump(recipe))
    script = tmp_path / "run_mpr.py"
    script.write_text(SCRIPT.format(delay=0.04))
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        [sys.executable, str(script), "train", str(recipe_file), "--quiet"],
        cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    runs = tmp_path / "runs" / "toy-training"
    deadline = time.monotonic() + 60
    while not list(runs.glob("*/checkpoints/epoch_001.pt")) and time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()[0]
        time.sleep(0.05)
    time.sleep(0.3)  # into epoch 2
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 143, out
    assert "interrupted by SIGTERM" in out
    (run_dir,) = runs.iterdir()
    stopped = load_checkpoint(run_dir / "checkpoints" / "last.pt")
    assert stopped["epoch"] == 1 and "position" in stopped
    _, run = mlflow_run(store, run_dir.name)
    assert run.info.status == "KILLED"

    done = subprocess.run(
        [sys.executable, str(script), "train", "--resume", run_dir.name,
         "--quiet"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    final = load_checkpoint(run_dir / "checkpoints" / "last.pt")
    assert final["epoch"] == 2
    assert same_weights(final["model"], baseline["checkpoint"]["model"])
    _, run = mlflow_run(store, run_dir.name)
    assert run.info.status == "FINISHED"
    assert sorted(m.step for m in mlflow_run(store, run_dir.name)[0].get_metric_history(
        run_dir.name, "train.loss")) == [1, 2]


def test_ctrl_c_while_torch_loads_its_compiler_exits_130_without_a_traceback(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Ctrl-C inside ``seed_everything`` (torch imports its compiler lazily there) must not be
    replaced by the error a second, half-imported call raises in the clean-up."""
    from typer.testing import CliRunner

    from mpr.cli import app

    calls: list[bool] = []

    def interrupted_import(mode: bool, warn_only: bool = False) -> None:
        calls.append(mode)
        if len(calls) == 1:
            raise KeyboardInterrupt
        raise AttributeError("module 'sympy' has no attribute 'printing'")

    monkeypatch.setattr(torch, "use_deterministic_algorithms", interrupted_import)
    recipe_file = tmp_path / "toy.yaml"
    recipe_file.write_text(yaml.safe_dump(toys.recipe(tmp_path)))
    out = CliRunner().invoke(app, ["train", str(recipe_file), "--quiet"])
    assert calls == [True]
    assert out.exit_code == 130 and "interrupted" in out.output, out.output
    assert not isinstance(out.exception, AttributeError)


def test_resume_checks_the_checkpoint_recipe_and_keeps_its_tracking_store(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from mpr.checkpoint import save_checkpoint
    from mpr.errors import RecipeError

    first_store = f"sqlite:///{tmp_path / 'first.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", first_store)
    recipe = toys.recipe(tmp_path, epochs=1)
    recipe.pop("tracking", None)
    first = train(spec(recipe), quiet=True)
    doc = load_checkpoint(first.checkpoint)
    assert doc["tracking_uri"] == first_store

    broken = dict(doc, recipe=copy.deepcopy(doc["recipe"]))
    broken["recipe"]["sensors"]["lidar"]["encoder"]["name"] = "no_such_encoder"
    bad = save_checkpoint(tmp_path / "bad" / "checkpoints" / "last.pt", broken)
    with pytest.raises(RecipeError, match=r"(?s)checkpoint's recipe.*unknown encoder 'no_such_enc"):
        train(resume=bad, registries=mpr.get_registries(), quiet=True)

    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'elsewhere.db'}")
    from mpr.training.progress import Reporter

    logs: list[str] = []

    class Log(Reporter):
        def log(self, message: str) -> None:
            logs.append(message)

    longer = train(spec({**recipe, "train": {**recipe["train"], "epochs": 2}}),
                   resume=first.checkpoint, reporter=Log(quiet=True))
    assert longer.run_id == first.run_id and longer.run_dir == first.run_dir
    assert any(first_store in line for line in logs), logs
    client, run = mlflow_run(first_store, first.run_id)
    assert run.info.status == "FINISHED"
    assert sorted(m.step for m in client.get_metric_history(first.run_id, "train.loss")) == [1, 2]
    assert not (tmp_path / "elsewhere.db").exists()
