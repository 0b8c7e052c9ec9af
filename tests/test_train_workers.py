"""``train.workers``: batches assembled in DataLoader worker processes train the same weights
as batches assembled in the training process; errors and interrupts in workers are clean."""

from __future__ import annotations

import multiprocessing
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import pytest
import torch
import yaml
from toys import training as toys
from toys.training import one_thread  # noqa: F401 (autouse fixture)

import mpr
from mpr.checkpoint import load_checkpoint
from mpr.errors import DatasetError, RecipeError, TrainingError
from mpr.frames import Frame
from mpr.spec import RunSpec
from mpr.training import TrainingInterrupted, train
from mpr.training.batches import TupleError
from mpr.validate import build_spec

STEPS_PER_EPOCH = 6  # 12 training queries, batch 2
CALLS_PER_STEP = 2  # two losses
DAMAGED = "1-004"  # a training query: every epoch loads it


class DamagedLoop(toys.LoopDataset):
    """The toy loop with one unreadable frame."""

    def load(self, frame_id: str) -> Frame:
        if frame_id == DAMAGED:
            raise DatasetError(f"{self.root or '<toy>'}/{frame_id}.bin", "truncated frame")
        return super().load(frame_id)


class DyingLoop(toys.LoopDataset):
    """The toy loop whose data worker process exits while loading one frame."""

    def load(self, frame_id: str) -> Frame:
        if frame_id == DAMAGED and torch.utils.data.get_worker_info() is not None:
            os._exit(3)
        return super().load(frame_id)


@pytest.fixture(autouse=True)
def _toys() -> None:
    registries = mpr.get_registries()
    toys.register(registries)
    for name, cls in (("damaged", DamagedLoop), ("dying", DyingLoop)):
        if f"{toys.PREFIX}_{name}" not in registries.datasets:
            registries.datasets.register(f"{toys.PREFIX}_{name}", cls, plugin="tests")
    toys.Triplet.interrupt_after = 0
    toys.Triplet.delay = 0.0
    toys.Triplet.calls = 0


def spec(recipe: dict) -> RunSpec:
    return build_spec(recipe, mpr.get_registries())


def weights(result: Any) -> dict[str, torch.Tensor]:
    return load_checkpoint(result.checkpoint)["model"]


def same_weights(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.fixture(scope="module")
def baseline(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """Two epochs with batches assembled in the training process."""
    toys.register(mpr.get_registries())
    return train(spec(toys.recipe(tmp_path_factory.mktemp("w0"), workers=0)), quiet=True)


@pytest.mark.parametrize(
    "settings",
    [{}, {"accumulate": 2, "augment": {"rotation": True, "translation": 1.5}}],
    ids=["rotation", "accumulate-translation"],
)
def test_two_workers_train_the_weights_of_zero_workers(
    baseline: Any, tmp_path: Path, settings: dict
) -> None:
    serial = baseline
    if settings:
        serial = train(spec(toys.recipe(tmp_path / "w0", workers=0, **settings)), quiet=True)
    parallel = train(spec(toys.recipe(tmp_path / "w2", workers=2, **settings)), quiet=True)
    assert same_weights(weights(parallel), weights(serial))
    losses = [h["train.loss"] for h in parallel.history]
    assert losses == [h["train.loss"] for h in serial.history]
    assert all(h["samples_per_s"] > 0 for h in parallel.history)
    assert multiprocessing.active_children() == []  # the workers are gone


def test_augmentation_changes_the_weights(baseline: Any, tmp_path: Path) -> None:
    """The comparison above can fail: other augmentation draws give other weights."""
    plain = train(spec(toys.recipe(tmp_path, workers=2, augment={"rotation": False})), quiet=True)
    assert not same_weights(weights(plain), weights(baseline))


def test_interrupt_with_workers_stops_them_and_resumes_to_the_same_weights(
    baseline: Any, tmp_path: Path
) -> None:
    # abandon the third step of epoch 2 (inside its first loss)
    toys.Triplet.interrupt_after = STEPS_PER_EPOCH * CALLS_PER_STEP + 2 * CALLS_PER_STEP + 1
    with pytest.raises(TrainingInterrupted):
        train(spec(toys.recipe(tmp_path, workers=2)), quiet=True)
    assert multiprocessing.active_children() == []
    (run_dir,) = (tmp_path / "runs" / "toy-training").iterdir()
    position = load_checkpoint(run_dir / "checkpoints" / "last.pt")["position"]
    assert (position["epoch"], position["step"]) == (2, 2)

    toys.Triplet.interrupt_after = 0
    # train.workers may change on resume: it does not change results
    resumed = train(spec(toys.recipe(tmp_path, workers=0)), resume=run_dir, quiet=True)
    assert same_weights(weights(resumed), weights(baseline))


@pytest.mark.parametrize("workers", [0, 2])
def test_a_damaged_frame_is_an_error_naming_it(
    tmp_path: Path, capfd: pytest.CaptureFixture[str], workers: int
) -> None:
    recipe = toys.recipe(tmp_path, workers=workers, mining=False, validate=False, diagnostics=False)
    recipe["data"]["train"]["name"] = f"{toys.PREFIX}_damaged"
    start = time.monotonic()
    with pytest.raises(TupleError) as info:
        train(spec(recipe), quiet=True)
    assert time.monotonic() - start < 30  # not a hang
    message = str(info.value)
    assert message.startswith("epoch 1, step ")
    assert f"loading frame '{DAMAGED}': <toy>/{DAMAGED}.bin: truncated frame" in message
    assert info.value.frame == DAMAGED
    assert multiprocessing.active_children() == []
    assert "Traceback" not in capfd.readouterr().err


def test_a_worker_that_dies_is_a_training_error(tmp_path: Path) -> None:
    recipe = toys.recipe(tmp_path, workers=2, mining=False, validate=False, diagnostics=False)
    recipe["data"]["train"]["name"] = f"{toys.PREFIX}_dying"
    with pytest.raises(
        TrainingError, match=r"epoch 1: a data worker process died while training was at step \d+"
    ):
        train(spec(recipe), quiet=True)
    assert multiprocessing.active_children() == []


def test_negative_workers_is_a_recipe_error(tmp_path: Path) -> None:
    with pytest.raises(RecipeError, match=r"train.workers must be an integer >= 0.*got -1"):
        train(spec(toys.recipe(tmp_path, workers=-1)), quiet=True)


SCRIPT = textwrap.dedent(
    """
    import sys
    import mpr
    from toys import training as toys
    from mpr.cli import app
    toys.register(mpr.get_registries())
    toys.Triplet.delay = 0.05
    app(sys.argv[1:], prog_name="mpr")
    """
)


@pytest.mark.slow
@pytest.mark.parametrize("presses", [1, 2])
def test_ctrl_c_to_the_process_group_exits_130_quietly_and_resumes(
    baseline: Any, tmp_path: Path, presses: int
) -> None:
    """Ctrl-C reaches the workers too: they leave it to the training process, which saves,
    stops them and exits 130 without a traceback (a second Ctrl-C stops at once)."""
    recipe_file = tmp_path / "toy.yaml"
    recipe_file.write_text(yaml.safe_dump(toys.recipe(tmp_path, workers=2)))
    script = tmp_path / "run_mpr.py"
    script.write_text(SCRIPT)
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        [sys.executable, str(script), "train", str(recipe_file), "--quiet"],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    runs = tmp_path / "runs" / "toy-training"
    deadline = time.monotonic() + 60
    while not list(runs.glob("*/checkpoints/epoch_001.pt")) and time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()[0]
        time.sleep(0.05)
    time.sleep(0.3)  # into epoch 2, its workers running
    for _ in range(presses):
        os.killpg(proc.pid, signal.SIGINT)
        time.sleep(0.02)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, out
    assert "Traceback" not in out and "interrupted" in out
    (run_dir,) = runs.iterdir()
    assert "position" in load_checkpoint(run_dir / "checkpoints" / "last.pt")

    done = subprocess.run(
        [sys.executable, str(script), "train", "--resume", run_dir.name, "--quiet"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    final = load_checkpoint(run_dir / "checkpoints" / "last.pt")
    assert final["epoch"] == 2
    assert same_weights(final["model"], weights(baseline))
