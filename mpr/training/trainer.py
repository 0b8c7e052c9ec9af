"""``mpr train``: the paper's training procedure, driven entirely by the recipe.

Per epoch: hard-negative mining from descriptors of the current model, a shuffled plan of
tuples (1 query + 1 positive + k negatives), batches with query augmentation, the recipe's
losses summed, Adam + StepLR, validation AR@1, a checkpoint and MLflow metrics.

Randomness is reproducible and resumable: the model is initialised after ``seed_everything``;
the epoch plan, the mining pool and each step's augmentation draw from generators seeded by
(seed, epoch[, step]), and the global torch generator (dropout) is re-seeded from (seed,
epoch, step) before every step. A run resumed from any checkpoint (end of an epoch, or the
middle of one after a signal) therefore ends with the same weights as an uninterrupted one.
"""

from __future__ import annotations

import copy
import math
import time
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from ..checkpoint import (
    CHECKPOINT_DIR,
    LAST,
    capture_rng,
    epoch_filename,
    load_checkpoint,
    resolve_checkpoint,
    restore_rng,
    save_checkpoint,
)
from ..data.split import Split
from ..devices import (
    autocast,
    prepare_model,
    recipe_device,
    seed_everything,
    to_device,
    use_channels_last,
)
from ..errors import RecipeError, TrainingError
from ..frames import Frame
from ..inference import compute_descriptors
from ..recipe import flatten
from ..registry import Registries
from ..settings import DataSettings, TrainSettings, from_mapping
from .augment import QueryAugmenter
from .interrupt import StopRequests, TrainingInterrupted
from .losses import LossTerm, build_losses, total_loss
from .progress import Reporter
from .tuples import (
    EpochPlan,
    GroundTruth,
    build_ground_truth,
    mine_negatives,
    plan_epoch,
    random_negatives,
)
from .validation import recall_at_1

# Stream labels of the seeded generators (part of their seeds: changing them changes runs).
_PLAN, _AUGMENT, _POOL, _TORCH = 1, 2, 3, 4
DEFAULT_OUTPUT = "runs"
DATASET_KEYS = ("train", "test")


class Pipeline(Protocol):
    """What training needs of ``mpr.data.pipeline.DataPipeline``."""

    split: Split
    representations: Mapping[str, Any]

    def images(self, ids: Sequence[str]) -> Mapping[str, np.ndarray]: ...

    def load_frame(self, frame_id: str) -> Frame: ...


@dataclass
class TrainResult:
    """What a finished run left: its id, final checkpoint, directory and per-epoch history."""

    run_id: str
    checkpoint: Path
    run_dir: Path
    history: list[dict[str, float]] = field(default_factory=list)


def _rng(seed: int, *stream: int) -> np.random.Generator:
    return np.random.default_rng([seed, *stream])


def _torch_seed(seed: int, epoch: int, step: int) -> int:
    words = np.random.SeedSequence([seed, epoch, step, _TORCH]).generate_state(2, np.uint32)
    return int(words[0]) << 32 | int(words[1])


def train_settings(recipe: Mapping[str, Any]) -> TrainSettings:
    settings = from_mapping(TrainSettings, recipe.get("train"))
    for key in ("epochs", "batch_size", "negatives"):
        value = getattr(settings, key)
        if not isinstance(value, int) or value < 1:
            raise RecipeError(f"train.{key} must be a positive integer, got {value!r}")
    return settings


def data_settings(recipe: Mapping[str, Any]) -> DataSettings:
    data = recipe.get("data") or {}
    return from_mapping(DataSettings, {k: v for k, v in data.items() if k not in DATASET_KEYS})


def experiment_of(recipe: Mapping[str, Any]) -> str:
    tracking = recipe.get("tracking") or {}
    return str(tracking.get("experiment") or recipe.get("name") or "mpr")


def _recipe_changes(stored: Mapping[str, Any], given: Mapping[str, Any]) -> list[str]:
    a, b = flatten(dict(stored)), flatten(dict(given))
    return sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k) and k != "train.epochs")


class Trainer:
    """One training run; :func:`train` is the entry point."""

    def __init__(
        self,
        recipe: Mapping[str, Any],
        *,
        pipeline: Pipeline | None = None,
        registries: Registries | None = None,
        reporter: Reporter | None = None,
    ) -> None:
        self.recipe: dict[str, Any] = copy.deepcopy(dict(recipe))
        self.settings = train_settings(self.recipe)
        self.data = data_settings(self.recipe)
        self.seed = int(self.recipe.get("seed", 0))
        self.device, self.precision = recipe_device(self.recipe)
        self.channels_last = use_channels_last(self.device)
        self.reporter = reporter or Reporter(quiet=True)
        if registries is None:
            from ..plugins import get_registries

            registries = get_registries()
        self.registries = registries
        eval_section = self.recipe.get("eval") or {}
        self.eval_batch = int(eval_section.get("batch_size", 32))

        seed_everything(self.seed)
        from ..model import build_model

        self.model = prepare_model(build_model(self.recipe, registries), self.device)
        self.losses: list[LossTerm] = build_losses(self.recipe.get("losses") or [], registries)
        for term in self.losses:
            term.module.to(self.device)
        params = [p for p in self.model.parameters() if p.requires_grad]
        params += [p for t in self.losses for p in t.module.parameters() if p.requires_grad]
        self.optimizer = torch.optim.Adam(
            params, lr=self.settings.lr, weight_decay=self.settings.weight_decay
        )
        self.scheduler = torch.optim.lr_scheduler.StepLR(
            self.optimizer,
            step_size=self.settings.scheduler.step_size,
            gamma=self.settings.scheduler.gamma,
        )
        self.pipeline = pipeline if pipeline is not None else self._build_pipeline(registries)
        self.split = self.pipeline.split
        self.gt: GroundTruth = build_ground_truth(
            self.split,
            self.data.positive_radius,
            self.data.negative_radius,
            self.settings.negatives,
        )
        sensors_cfg = self.recipe.get("sensors") or {}
        sources = {s: str((sensors_cfg.get(s) or {}).get("source", s)) for s in sensors_cfg}
        self.augmenter = QueryAugmenter(
            sources, self.pipeline.representations, self.settings.augment, self.pipeline.load_frame
        )
        if self.augmenter.translation > 0:
            self._check_translation()
        self.epoch = 0  # completed epochs
        self.history: list[dict[str, float]] = []
        self.position: dict[str, Any] | None = None  # mid-epoch state to go on from
        self._updating = False

    def _check_translation(self) -> None:
        """Fail before any work when a sensor's data cannot be translated."""
        qid = self.gt.query_ids[0]
        fetched = self.pipeline.images([qid])
        images = {s: torch.from_numpy(np.asarray(v[0])) for s, v in fetched.items()}
        self.augmenter.apply(qid, images, 0.0, self.augmenter.translation, 0.0)

    def _build_pipeline(self, registries: Registries) -> Pipeline:
        data = self.recipe.get("data") or {}
        if not isinstance(data.get("train"), Mapping):
            raise RecipeError("data.train: training needs a dataset config with a 'name' key")
        from ..data.pipeline import DataPipeline

        return DataPipeline(self.recipe, data["train"], registries)

    # ---- state -------------------------------------------------------------------------

    def state(self, run_id: str, position: dict[str, Any] | None = None) -> dict[str, Any]:
        payload: dict[str, Any] = {
            "recipe": self.recipe,
            "model": self.model.state_dict(),
            "epoch": self.epoch,
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "rng": capture_rng(),
            "run_id": run_id,
            "history": self.history,
            "seed": self.seed,
        }
        if self.losses and any(list(t.module.state_dict()) for t in self.losses):
            payload["losses"] = {t.name: t.module.state_dict() for t in self.losses}
        if position is not None:
            payload["position"] = position
        return payload

    def load_state(self, doc: Mapping[str, Any]) -> None:
        try:
            self.model.load_state_dict(doc["model"])
            self.optimizer.load_state_dict(doc["optimizer"])
            self.scheduler.load_state_dict(doc["scheduler"])
            for term in self.losses:
                if term.name in (doc.get("losses") or {}):
                    term.module.load_state_dict(doc["losses"][term.name])
        except (KeyError, RuntimeError, ValueError) as exc:
            raise TrainingError(
                f"the checkpoint does not match the recipe's model/optimizer ({exc})"
            ) from exc
        self.epoch = int(doc["epoch"])
        self.history = [dict(h) for h in doc.get("history", [])]
        self.position = doc.get("position")
        if "rng" in doc:
            restore_rng(doc["rng"])

    # ---- one epoch ----------------------------------------------------------------------

    def descriptors(self, ids: Sequence[str], label: str) -> np.ndarray:
        with self.reporter.task(label, len(ids)) as bar:
            return compute_descriptors(
                self.model,
                self.pipeline,
                ids,
                self.eval_batch,
                self.device,
                self.precision,
                progress=bar.callback,
            )

    def negatives(self, epoch: int) -> np.ndarray:
        """num_queries x k negatives for ``epoch``: mined, or at random without mining."""
        k = self.settings.negatives
        if not self.settings.mining:
            return random_negatives(self.gt, k, _rng(self.seed, epoch, _POOL))
        pool = None
        db_ids = self.gt.db_ids
        if 0 < self.settings.mining_pool < len(db_ids):
            pool = np.sort(
                _rng(self.seed, epoch, _POOL).choice(
                    len(db_ids), self.settings.mining_pool, replace=False
                )
            )
            db_ids = [db_ids[i] for i in pool]
        db_desc = self.descriptors(db_ids, f"mining {epoch}: database")
        q_desc = self.descriptors(self.gt.query_ids, f"mining {epoch}: queries")
        fallback = _rng(self.seed, epoch, _POOL, 1)
        return mine_negatives(self.gt, q_desc, db_desc, k, pool=pool, rng=fallback)

    def batch_inputs(
        self, plan: EpochPlan, step: int, rng: np.random.Generator
    ) -> dict[str, torch.Tensor]:
        b, k = self.settings.batch_size, self.settings.negatives
        sl = plan.batch(step, b)
        rows = np.concatenate(
            [plan.queries[sl, None], plan.positives[sl, None], plan.negatives[sl]], axis=1
        )
        q_ids = [self.gt.query_ids[i] for i in rows[:, 0]]
        ids: list[str] = []
        for i, row in enumerate(rows):
            ids.append(q_ids[i])
            ids.extend(self.gt.db_ids[j] for j in row[1:])
        images = {s: torch.from_numpy(np.asarray(v)) for s, v in self.pipeline.images(ids).items()}
        if self.augmenter.active:
            for i, qid in enumerate(q_ids):
                at = i * (2 + k)
                augmented = self.augmenter(qid, {s: v[at] for s, v in images.items()}, rng)
                for s, image in augmented.items():
                    images[s][at] = image
        return to_device(images, self.device, self.channels_last)

    def step(self, plan: EpochPlan, epoch: int, step: int) -> dict[str, float]:
        torch.manual_seed(_torch_seed(self.seed, epoch, step))
        rng = _rng(self.seed, epoch, step, _AUGMENT)
        inputs = self.batch_inputs(plan, step, rng)
        b, per = self.settings.batch_size, 2 + self.settings.negatives
        self.model.train()
        self.optimizer.zero_grad(set_to_none=True)
        with autocast(self.device, self.precision):
            outputs = self.model(inputs)
        descriptors = {key: v.float().reshape(b, per, -1) for key, v in outputs.items()}
        where = f"epoch {epoch}, step {step + 1}"
        loss, values = total_loss(self.losses, descriptors, epoch, where)
        loss.backward()
        self._updating = True
        self.optimizer.step()
        self._updating = False
        return {"loss": float(loss.detach()), **values}

    def validate(self) -> float:
        if not self.settings.validate or not self.split.val_query:
            return float("nan")
        db = self.descriptors([f.id for f in self.split.database], "validation: database")
        q = self.descriptors([f.id for f in self.split.val_query], "validation: queries")
        return recall_at_1(self.split, q, db, self.data.test_radius)

    # ---- the run ------------------------------------------------------------------------

    def run(self, tracker: Any, run_id: str, run_dir: Path) -> Path:
        """Train the remaining epochs; returns the final checkpoint (``last.pt``)."""
        ckpt_dir = run_dir / CHECKPOINT_DIR
        last = ckpt_dir / LAST
        settings, b = self.settings, self.settings.batch_size
        if self.gt.dropped and self.epoch == 0 and self.position is None:
            self.reporter.log(
                f"{len(self.gt.dropped)} of {len(self.split.train_query)} training queries have "
                f"no positive within {self.data.positive_radius} m or too few negatives; "
                "left out"
            )
        epochs_bar = self.reporter.add("epochs", settings.epochs, transient=False)
        epochs_bar.update(self.epoch)
        with StopRequests() as stop:
            while self.epoch < settings.epochs:
                epoch = self.epoch + 1
                plan, done, sums, elapsed = self._resume_or_plan(epoch)
                started = time.perf_counter() - elapsed
                steps = plan.num_steps(b)
                lr = float(self.optimizer.param_groups[0]["lr"])

                def position(step: int) -> dict[str, Any]:
                    return {
                        "epoch": epoch,  # noqa: B023 (read while this epoch runs)
                        "step": step,
                        "plan": plan.to_state(),  # noqa: B023
                        "sums": dict(sums),  # noqa: B023
                        "elapsed": time.perf_counter() - started,  # noqa: B023
                    }

                with self.reporter.task(f"epoch {epoch}/{settings.epochs}", steps) as bar:
                    bar.update(done)
                    try:
                        while done < steps:
                            values = self.step(plan, epoch, done)
                            done += 1
                            for key, value in values.items():
                                sums[key] = sums.get(key, 0.0) + value
                            bar.update(done, info=f"loss {sums['loss'] / done:.4f}")
                            if stop.requested:
                                raise TrainingInterrupted(stop.signum or 2)
                    except KeyboardInterrupt as exc:
                        self._stopped(exc, run_id, last, position(done))
                        raise AssertionError("unreachable") from exc
                seconds = time.perf_counter() - started
                self.scheduler.step()
                ar1 = self.validate()
                self.epoch = epoch
                self.position = None
                record = self._record(epoch, sums, steps, lr, ar1, seconds)
                self.history.append(record)
                payload = self.state(run_id)
                save_checkpoint(ckpt_dir / epoch_filename(epoch), payload)
                save_checkpoint(last, payload)
                tracker.log_metrics({k: v for k, v in record.items() if k != "epoch"}, step=epoch)
                self.reporter.log(summary_line(record, settings.epochs))
                epochs_bar.update(epoch)
                if stop.requested:
                    self._stopped(TrainingInterrupted(stop.signum or 2), run_id, last)
        return last

    def _resume_or_plan(self, epoch: int) -> tuple[EpochPlan, int, dict[str, float], float]:
        pos = self.position
        if pos is not None and int(pos["epoch"]) == epoch:
            plan = EpochPlan.from_state(pos["plan"])
            return plan, int(pos["step"]), dict(pos["sums"]), float(pos["elapsed"])
        negatives = self.negatives(epoch)
        plan = plan_epoch(
            self.gt,
            negatives,
            _rng(self.seed, epoch, _PLAN),
            self.settings.batch_size,
            self.settings.max_steps_per_epoch,
        )
        return plan, 0, {}, 0.0

    def _stopped(
        self,
        exc: BaseException,
        run_id: str,
        last: Path,
        position: dict[str, Any] | None = None,
    ) -> None:
        """Save where training stands (unless the interrupt hit an optimizer update) and raise
        :class:`TrainingInterrupted`."""
        signum = exc.signum if isinstance(exc, TrainingInterrupted) else _signal_of(exc)
        saved: str | None = None
        if not self._updating:
            payload = self.state(run_id, position)
            saved = str(save_checkpoint(last, payload))
            self.reporter.log(f"interrupted: saved {saved}; resume with --resume {run_id}")
        else:
            self.reporter.log(f"interrupted during an update: kept {last} as it was")
            saved = str(last) if last.is_file() else None
        # the tracker's context marks the run KILLED as this interrupt leaves it (after the
        # signal handlers are restored in order)
        raise TrainingInterrupted(signum, saved) from None

    def _record(
        self, epoch: int, sums: Mapping[str, float], steps: int, lr: float, ar1: float, s: float
    ) -> dict[str, float]:
        n = max(steps, 1)
        record: dict[str, float] = {"epoch": float(epoch), "train.loss": sums.get("loss", 0.0) / n}
        for term in self.losses:
            record[f"train.loss.{term.name}"] = sums.get(term.name, 0.0) / n
        record["lr"] = lr
        if not math.isnan(ar1):
            record["val.ar1"] = ar1
        record["epoch_time_s"] = s
        record["samples_per_s"] = steps * self.settings.batch_size / s if s > 0 else 0.0
        return record


def _signal_of(exc: BaseException) -> int:
    import signal

    from ..tracking import Terminated

    return int(signal.SIGTERM if isinstance(exc, Terminated) else signal.SIGINT)


def summary_line(record: Mapping[str, float], epochs: int) -> str:
    """``epoch 2/12  loss 0.4213 (lazy_triplet 0.4010, ...)  lr 5.0e-05  val AR@1 87.30 ...``."""
    terms = [
        f"{k.removeprefix('train.loss.')} {v:.4f}"
        for k, v in record.items()
        if k.startswith("train.loss.")
    ]
    parts = [f"epoch {int(record['epoch'])}/{epochs}", f"loss {record['train.loss']:.4f}"]
    if len(terms) > 1:
        parts[-1] += f" ({', '.join(terms)})"
    parts.append(f"lr {record['lr']:.2e}")
    if "val.ar1" in record:
        parts.append(f"val AR@1 {record['val.ar1']:.2f}")
    parts.append(f"{record['epoch_time_s']:.1f} s")
    parts.append(f"{record['samples_per_s']:.1f} tuples/s")
    return "  ".join(parts)


def _open_tracker(recipe: Mapping[str, Any], run_id: str | None) -> Any:
    from ..tracking import Tracker

    # A new run is named after its recipe and start time; a resumed run keeps its name.
    name = None if run_id else f"train-{recipe.get('name', 'mpr')}-{time.strftime('%Y%m%d-%H%M%S')}"
    return Tracker(recipe, run_id=run_id, run_name=name)


def train(
    recipe_data: Mapping[str, Any] | None = None,
    *,
    resume: str | Path | None = None,
    quiet: bool = False,
    pipeline: Pipeline | None = None,
    registries: Registries | None = None,
    reporter: Reporter | None = None,
) -> TrainResult:
    """Train the recipe's model (or go on with ``resume``: a run id, run directory or
    checkpoint) and return the run's id, final checkpoint and per-epoch history.

    On resume the checkpoint's recipe is used; a given ``recipe_data`` may only change
    ``train.epochs`` (to train longer). Raises ``TrainingError`` on a NaN/Inf loss (the run
    is marked FAILED, the last good checkpoint kept) and :class:`TrainingInterrupted` after
    SIGINT/SIGTERM (checkpoint saved, run marked KILLED).
    """
    doc: dict[str, Any] | None = None
    if resume is not None:
        output = ((recipe_data or {}).get("train") or {}).get("output", DEFAULT_OUTPUT)
        checkpoint_path = resolve_checkpoint(resume, output)
        doc = load_checkpoint(checkpoint_path)
        stored = dict(doc["recipe"])
        if "run_id" not in doc or "optimizer" not in doc:
            raise TrainingError(f"{resume}: a model-only checkpoint cannot resume training")
        if recipe_data is not None:
            changed = _recipe_changes(stored, recipe_data)
            if changed:
                raise TrainingError(
                    f"--resume: the recipe differs from the checkpoint's at {', '.join(changed)}; "
                    "only train.epochs may change when resuming"
                )
            epochs = (recipe_data.get("train") or {}).get("epochs")
            if epochs is not None:
                stored.setdefault("train", {})["epochs"] = epochs
        recipe_data = stored
    if recipe_data is None:
        raise TrainingError("train() needs a recipe or a checkpoint to resume")
    previous = (
        torch.are_deterministic_algorithms_enabled(),
        torch.is_deterministic_algorithms_warn_only_enabled(),
    )
    reporter = reporter or Reporter(quiet=quiet)
    try:
        with reporter:
            trainer = Trainer(
                recipe_data, pipeline=pipeline, registries=registries, reporter=reporter
            )
            run_id: str | None = None
            run_dir: Path | None = None
            if doc is not None:
                trainer.load_state(doc)
                run_id = str(doc["run_id"])
                run_dir = checkpoint_path.parent.parent
            with _open_tracker(trainer.recipe, run_id) as tracker:
                if run_id is None:
                    run_id = tracker.run_id or uuid.uuid4().hex
                    output = Path(trainer.settings.output or DEFAULT_OUTPUT)
                    run_dir = output / experiment_of(trainer.recipe) / run_id
                    tracker.set_tags({"mpr.run_dir": str(run_dir.resolve())})
                assert run_dir is not None
                reporter.log(f"run {run_id}: {run_dir}")
                last = trainer.run(tracker, run_id, run_dir)
                tracker.log_artifact(last, "checkpoints")
    finally:
        torch.use_deterministic_algorithms(previous[0], warn_only=previous[1])
    return TrainResult(run_id, last, run_dir, trainer.history)
