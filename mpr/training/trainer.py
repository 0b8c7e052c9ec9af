"""``mpr train``: the paper's training procedure, driven entirely by the run spec.

Per epoch: hard-negative mining from descriptors of the current model, a shuffled plan of
tuples (1 query + 1 positive + k negatives), batches with query augmentation, the recipe's
losses summed, Adam + StepLR, validation AR@1, a checkpoint and MLflow metrics.

Randomness is reproducible and resumable: the model is initialised after ``seed_everything``;
the epoch plan, the mining pool and each step's augmentation draw from generators seeded by
(seed, epoch[, step]), and the global torch generator (dropout) is re-seeded from (seed,
epoch, step) before every step; ``train.workers`` processes assemble the coming steps' inputs
while a step runs, with the same result (``mpr.training.batches``). A run resumed from any
checkpoint (end of an epoch, or the middle of one after a signal) therefore ends with the
same weights as an uninterrupted one (``mpr.training.resume`` checks what may change).
"""

from __future__ import annotations

import contextlib
import math
import time
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NoReturn, Protocol

import numpy as np
import torch

from .. import distributed
from ..checkpoint import (
    BEST,
    CHECKPOINT_DIR,
    LAST,
    capture_rng,
    epoch_filename,
    restore_rng,
    save_checkpoint,
)
from ..data.split import Split
from ..devices import (
    autocast,
    prepare_model,
    run_device,
    seed_everything,
    to_device,
    training_precision,
    use_channels_last,
)
from ..errors import RecipeError, TrainingError
from ..frames import Frame
from ..inference import compute_descriptors
from ..model import build_model
from ..registry import Registries
from ..signals import StopRequests, signal_number
from ..spec import RunSpec
from ..views import Renderer
from .augment import QueryAugmenter
from .batches import Assembled, EpochSteps, StepInputs, TupleAssembler, check_workers
from .epoch import EpochState
from .interrupt import TrainingInterrupted
from .losses import LossTerm, build_losses, total_loss
from .progress import Reporter
from .resume import DEFAULT_OUTPUT, TRACKING_URI_KEY, ResumePoint, resume_point, stable_uri
from .seeds import PLAN as _PLAN
from .seeds import POOL as _POOL
from .seeds import augment_generator, torch_seed
from .seeds import generator as _rng
from .tuples import (
    EpochPlan,
    GroundTruth,
    build_ground_truth,
    mine_negatives,
    plan_epoch,
    random_negatives,
)
from .validation import recall_at_1


class Pipeline(Protocol):
    """What training needs of ``mpr.data.pipeline.DataPipeline``."""

    split: Split
    representations: Mapping[str, Any]
    renderer: Renderer

    def images(self, ids: Sequence[str]) -> Mapping[str, np.ndarray]: ...

    def load_frame(self, frame_id: str) -> Frame: ...


class NothingToTrain(TrainingError):
    """The recipe's model has no trainable parameters (a non-learned method)."""


def trainable_parameters(model: Any) -> int:
    """How many parameters of ``model`` an optimizer would update."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


@dataclass
class TrainResult:
    """What a finished run left: its id, final checkpoint, directory and per-epoch history."""

    run_id: str
    checkpoint: Path
    run_dir: Path
    history: list[dict[str, float]] = field(default_factory=list)


def _check_split(batch_size: int, processes: int, accumulate: int) -> None:
    """The global batch must split evenly over the processes and accumulation steps."""
    if accumulate < 1:
        raise RecipeError(f"train.accumulate must be a positive integer, got {accumulate}")
    parts = processes * accumulate
    if batch_size % parts:
        raise RecipeError(
            f"train.batch_size ({batch_size}) is the global batch: it must be a multiple of "
            f"processes x train.accumulate ({processes} x {accumulate} = {parts})"
        )


class Trainer:
    """One training run; :func:`train` is the entry point."""

    def __init__(
        self,
        spec: RunSpec,
        *,
        pipeline: Pipeline | None = None,
        reporter: Reporter | None = None,
    ) -> None:
        self.spec = spec
        self.settings = spec.train
        self.data = spec.data.settings
        self.seed = int(spec.run.seed)
        self.device, precision = run_device(spec.run)
        self.precision_choice = training_precision(self.device, precision)  # auto resolved once
        self.precision = self.precision_choice.precision
        self.channels_last = use_channels_last(self.device, self.precision)
        self.reporter = reporter or Reporter(quiet=True)
        self.eval_batch = int(spec.eval.batch_size)
        self.world = distributed.world()
        self.parts = self.world.size * int(self.settings.accumulate)  # slices of a global batch
        _check_split(self.settings.batch_size, self.world.size, int(self.settings.accumulate))

        seed_everything(self.seed)
        # branch weights are for retrieval (mpr.model.retrieval_weights): not trained with
        self.model = prepare_model(build_model(spec, weighted=False), self.device,
                                   self.precision)
        if trainable_parameters(self.model) == 0:
            raise NothingToTrain(
                f"{spec.name}: the model has no trainable parameters (a non-learned "
                f"method): nothing to train; evaluate it directly with `mpr eval`"
            )
        distributed.resolve_backend(self.settings.backend, self.device)  # a known backend
        if self.world.distributed and self.settings.sync_batchnorm:
            if self.device.type != "cuda":
                raise RecipeError(
                    "train.sync_batchnorm: torch's SyncBatchNorm works on CUDA devices only; "
                    "set it false for a CPU run"
                )
            self.model = torch.nn.SyncBatchNorm.convert_sync_batchnorm(self.model)
        self.losses: list[LossTerm] = build_losses(spec)
        for term in self.losses:
            term.module.to(self.device)
        params = [p for p in self.model.parameters() if p.requires_grad]
        params += [p for t in self.losses for p in t.module.parameters() if p.requires_grad]
        self.optimizer = torch.optim.Adam(
            params, lr=self.settings.lr, weight_decay=self.settings.weight_decay
        )
        # the network a training step runs: DistributedDataParallel around the plain model
        # (checkpoints hold the plain model's state, so any world size resumes them)
        self.net: torch.nn.Module = self.model
        if self.world.distributed:
            from torch.nn.parallel import DistributedDataParallel

            ids = [self.device] if self.device.type == "cuda" else None
            self.net = DistributedDataParallel(
                self.model, device_ids=ids, find_unused_parameters=True
            )
        self.loss_params = [p for t in self.losses for p in t.module.parameters()
                            if p.requires_grad]
        self.hashes = distributed.ParamHashLog.from_env()
        self.scheduler = torch.optim.lr_scheduler.StepLR(
            self.optimizer,
            step_size=self.settings.scheduler.step_size,
            gamma=self.settings.scheduler.gamma,
        )
        self.pipeline = pipeline if pipeline is not None else self._build_pipeline()
        self.split = self.pipeline.split
        self.gt: GroundTruth = build_ground_truth(
            self.split,
            self.data.positive_radius,
            self.data.negative_radius,
            self.settings.negatives,
        )
        self.augmenter = QueryAugmenter(
            self.pipeline.renderer,
            self.settings.augment,
            self.pipeline.load_frame,
            weather=[
                self.spec.registries.augmentations.build(dict(config))
                for config in self.settings.augment.weather
            ],
        )
        if self.augmenter.translation > 0:
            self._check_translation()
        self.workers = check_workers(self.settings.workers)
        self.assembler = TupleAssembler(
            self.pipeline,
            self.gt.query_ids,
            self.gt.db_ids,
            self.settings.negatives,
            self.augmenter,
        )
        self.epoch = 0  # completed epochs
        self.history: list[dict[str, float]] = []
        self.position: dict[str, Any] | None = None  # mid-epoch state to go on from
        self.tracking_uri: str | None = None  # the run's tracking store (kept in checkpoints)
        self._updating = False
        #: the model's buffers as the running step found them (None outside a step)
        self._step_buffers: list[torch.Tensor] | None = None

    def _check_translation(self) -> None:
        """Fail before any work when a sensor's data cannot be translated."""
        qid = self.gt.query_ids[0]
        fetched = self.pipeline.images([qid])
        images = {s: torch.from_numpy(np.asarray(v[0])) for s, v in fetched.items()}
        self.augmenter.apply(qid, images, 0.0, self.augmenter.translation, 0.0)

    def _build_pipeline(self) -> Pipeline:
        train = self.spec.data.train
        if train is None:
            raise RecipeError("data.train: training needs a dataset config with a 'name' key")
        from ..data.pipeline import DataPipeline

        return DataPipeline(self.spec, train.to_mapping())

    # ---- state -------------------------------------------------------------------------

    def state(self, run_id: str, position: dict[str, Any] | None = None) -> dict[str, Any]:
        payload: dict[str, Any] = {
            "recipe": self.spec.to_mapping(),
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
        if self.tracking_uri:
            payload[TRACKING_URI_KEY] = self.tracking_uri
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
        """Descriptors of ``ids`` (split over the processes, gathered in every one)."""

        def compute(some: list[str]) -> np.ndarray:
            with self.reporter.task(label, len(some)) as bar:
                return compute_descriptors(
                    self.model,
                    self.pipeline,
                    some,
                    self.eval_batch,
                    self.device,
                    self.precision,
                    progress=bar.callback,
                )

        return distributed.gather_rows(ids, compute, label)

    def negatives(self, epoch: int) -> np.ndarray:
        """num_queries x k negatives for ``epoch``: mined, or at random without mining."""
        k = self.settings.negatives
        if not self.settings.mining or epoch <= self.settings.random_negative_epochs:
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
        self, plan: EpochPlan, sl: slice, rng: np.random.Generator
    ) -> dict[str, torch.Tensor]:
        """The images of the plan's tuples ``sl``, queries augmented, on the run's device."""
        return to_device(self.assembler.images(plan, sl, rng), self.device, self.channels_last)

    def epoch_inputs(self, state: EpochState, steps: int) -> StepInputs:
        """The remaining steps' inputs of an epoch, from ``train.workers`` processes."""
        acc = int(self.settings.accumulate)
        epoch_steps = EpochSteps(
            self.assembler,
            state.plan,
            seed=self.seed,
            epoch=state.epoch,
            first=state.done,
            last=steps,
            batch_size=self.settings.batch_size,
            local=self.settings.batch_size // self.parts,
            parts=[self.world.rank * acc + micro for micro in range(acc)],
        )
        return StepInputs(epoch_steps, self.workers, pin_memory=self.device.type == "cuda")

    def step(
        self, plan: EpochPlan, epoch: int, step: int, slices: Sequence[Assembled] | None = None
    ) -> dict[str, float]:
        """One optimizer step on the global batch ``step``: this process's slices of it (one
        per accumulation step, assembled here unless given); the loss values returned are
        this process's mean."""
        b, per = self.settings.batch_size, 2 + self.settings.negatives
        acc = int(self.settings.accumulate)
        local = b // self.parts
        self.net.train()
        self.optimizer.zero_grad(set_to_none=True)
        # a forward pass moves the batch-norm statistics: an interrupt before the update
        # puts them back, so that the step is redone on resume from where it began
        self._step_buffers = [b.detach().clone() for b in self.model.buffers()]
        sums: dict[str, float] = {}
        for micro in range(acc):
            part = self.world.rank * acc + micro
            torch.manual_seed(torch_seed(self.seed, epoch, step, part))  # CUDA generators too
            if slices is None:
                start = step * b + part * local
                rng = augment_generator(self.seed, epoch, step, part)
                inputs = self.batch_inputs(plan, slice(start, start + local), rng)
            else:  # assembled elsewhere: go on from torch's CPU generator state it left
                inputs = to_device(slices[micro].inputs, self.device, self.channels_last)
                torch.set_rng_state(slices[micro].torch_state)
            last = micro == acc - 1
            syncing = last or not self.world.distributed
            with contextlib.nullcontext() if syncing else self.net.no_sync():  # type: ignore[operator]
                with autocast(self.device, self.precision):
                    outputs = self.net(inputs)
                descriptors = {k: v.float().reshape(local, per, -1) for k, v in outputs.items()}
                where = f"epoch {epoch}, step {step + 1}"
                loss, values = total_loss(self.losses, descriptors, epoch, where)
                self._backward(loss / acc if acc > 1 else loss)
            for key, value in {"loss": float(loss.detach()), **values}.items():
                sums[key] = sums.get(key, 0.0) + value
        distributed.average_gradients(self.loss_params, f"epoch {epoch}, step {step + 1}")
        self._updating = True
        self._step_buffers = None
        self.optimizer.step()
        self._updating = False
        self.hashes.record(self.model, self.loss_params, epoch, step)
        return {key: value / acc for key, value in sums.items()} if acc > 1 else sums

    def _backward(self, loss: torch.Tensor) -> None:
        if not self.world.distributed:
            loss.backward()
            return
        distributed.collective("the gradient all-reduce", loss.backward)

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
        if self.epoch == 0 and self.position is None:
            self._start_modules()
            self._init_aggregators(tracker)
        monitor = CollapseMonitor(self, tracker) if settings.diagnostics else None
        best = max((h["val.ar1"] for h in self.history if "val.ar1" in h), default=-math.inf)
        epochs_bar = self.reporter.add("epochs", settings.epochs, transient=False)
        epochs_bar.update(self.epoch)
        with StopRequests() as stop:
            while self.epoch < settings.epochs:
                state = self._resume_or_plan(self.epoch + 1)
                epoch, steps = state.epoch, state.steps(b)
                lr = float(self.optimizer.param_groups[0]["lr"])
                with self.reporter.task(f"epoch {epoch}/{settings.epochs}", steps) as bar:
                    bar.update(state.done)
                    try:
                        with self.epoch_inputs(state, steps) as inputs:
                            while state.done < steps:
                                slices = inputs.get(state.done)
                                values = self.step(state.plan, epoch, state.done, slices)
                                signum = stop.signum
                                if self.world.distributed:  # every process stops at this step
                                    values, signum = self._agree(values, stop.signum, state.done)
                                state.add(values)
                                bar.update(state.done, info=f"loss {state.mean_loss:.4f}")
                                if signum:
                                    raise TrainingInterrupted(signum)
                    except KeyboardInterrupt as exc:
                        self._stopped(exc, run_id, last, state.position())
                seconds = state.elapsed
                self.scheduler.step()
                ar1 = self.validate()
                self.epoch = epoch
                self.position = None
                record = self._record(epoch, state.sums, steps, lr, ar1, seconds)
                if monitor is not None and self.world.main:
                    record.update(monitor.epoch_end(epoch, record))
                self.history.append(record)
                if self.world.main:
                    payload = self.state(run_id)
                    save_checkpoint(ckpt_dir / epoch_filename(epoch), payload)
                    save_checkpoint(last, payload)
                    if not math.isnan(ar1) and ar1 > best:  # the best validation AR@1 so far
                        best = ar1
                        save_checkpoint(ckpt_dir / BEST, payload)
                tracker.log_metrics({k: v for k, v in record.items() if k != "epoch"}, step=epoch)
                self.reporter.log(summary_line(record, settings.epochs))
                epochs_bar.update(epoch)
                signum = stop.signum
                if self.world.distributed:
                    _, signum = self._agree({}, stop.signum, steps)
                if signum:
                    self._stopped(TrainingInterrupted(signum), run_id, last)
        return last

    def _start_modules(self) -> None:
        """``train.init_from``: copy the named modules from another run's checkpoint."""
        start = self.settings.init_from
        if not start.checkpoint:
            return
        from .warm_start import start_modules_from

        count = start_modules_from(self.model, start.checkpoint, start.modules)
        self.reporter.log(f"init_from: {', '.join(start.modules)} ({count} tensors) from "
                          f"{start.checkpoint}")

    def _init_aggregators(self, tracker: Any) -> None:
        """``train.init_aggregators: kmeans``: start every aggregator that supports it from
        k-means of encoder features on a seeded sample of training frames."""
        if self.settings.init_aggregators != "kmeans":
            return
        from .aggregator_init import init_aggregators

        stats = init_aggregators(
            self.model, self.pipeline, self.gt.db_ids + self.gt.query_ids,
            seed=self.seed, batch_size=self.eval_batch, device=self.device,
        )
        if not stats:
            self.reporter.log("init_aggregators: kmeans: no aggregator supports it; skipped")
            return
        for branch, values in stats.items():
            shown = ", ".join(f"{k} {v:.4g}" for k, v in values.items())
            self.reporter.log(f"init_aggregators: {branch} from k-means ({shown})")
        if self.world.main:
            tracker.log_metrics({f"init.{b}.{k}": v for b, vs in stats.items()
                                 for k, v in vs.items()}, step=0)

    def _agree(
        self, values: Mapping[str, float], signum: int | None, step: int
    ) -> tuple[dict[str, float], int]:
        """All processes' mean loss values and the stop signal any of them received."""
        keys = sorted(values)
        sums, top = distributed.sum_and_max(
            [values[k] for k in keys], int(signum or 0), f"step {step + 1}: agreeing on the losses"
        )
        return {k: v / self.world.size for k, v in zip(keys, sums, strict=True)}, top

    def _resume_or_plan(self, epoch: int) -> EpochState:
        """Where the saved position left ``epoch``, or its new plan."""
        pos = self.position
        if pos is not None and int(pos["epoch"]) == epoch:
            return EpochState.from_position(pos)
        negatives = self.negatives(epoch)
        plan = plan_epoch(
            self.gt,
            negatives,
            _rng(self.seed, epoch, _PLAN),
            self.settings.batch_size,
            self.settings.max_steps_per_epoch,
        )
        return EpochState(epoch, plan)

    def _stopped(
        self,
        exc: BaseException,
        run_id: str,
        last: Path,
        position: dict[str, Any] | None = None,
    ) -> NoReturn:
        """Save where training stands (unless the interrupt hit an optimizer update) and raise
        :class:`TrainingInterrupted`."""
        saved: str | None = None
        if self._step_buffers is not None:  # inside a step, before its update
            with torch.no_grad():
                for buffer, before in zip(self.model.buffers(), self._step_buffers, strict=True):
                    buffer.copy_(before)
            self._step_buffers = None
        if not self.world.main:
            saved = str(last)
        elif not self._updating:
            payload = self.state(run_id, position)
            saved = str(save_checkpoint(last, payload))
            self.reporter.log(f"interrupted: saved {saved}; resume with --resume {run_id}")
        else:
            self.reporter.log(f"interrupted during an update: kept {last} as it was")
            saved = str(last) if last.is_file() else None
        # the tracker's context marks the run KILLED as this interrupt leaves it (after the
        # signal handlers are restored in order)
        raise TrainingInterrupted(signal_number(exc), saved) from None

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


class CollapseMonitor:
    """Per-epoch diagnostics on a fixed sample of database frames (descriptor spread, NetVLAD
    assignment entropy and cluster usage: ``diag.*`` metrics) and the collapse warnings of
    :class:`~mpr.training.diagnostics.CollapseDetector`, logged and set as the run's
    ``mpr.collapse`` tag."""

    def __init__(self, trainer: Trainer, tracker: Any) -> None:
        from .diagnostics import CollapseDetector, margin_terms, sample_ids

        self.trainer = trainer
        self.tracker = tracker
        self.ids = sample_ids(trainer.gt.db_ids, 64, trainer.seed)
        self.detector = CollapseDetector(margins=margin_terms(trainer.losses))

    def epoch_end(self, epoch: int, record: Mapping[str, float]) -> dict[str, float]:
        from .diagnostics import sample_diagnostics

        t = self.trainer
        metrics = sample_diagnostics(t.model, t.pipeline, self.ids, t.eval_batch, t.device)
        losses = {k.removeprefix("train.loss."): v for k, v in record.items()
                  if k.startswith("train.loss.")}
        spread = metrics.get("diag.spread.descriptor")
        for warning in self.detector.update(epoch, losses, spread):
            t.reporter.log(f"warning: {warning}")
            self.tracker.set_tags({"mpr.collapse": warning[:5000]})
        return metrics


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


def _open_tracker(spec: RunSpec, run_id: str | None, uri: str | None) -> Any:
    from ..tracking import Tracker

    # A new run is named after its recipe and start time; a resumed run keeps its name.
    name = None if run_id else f"train-{spec.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    # only the main process talks to MLflow (one run for all processes)
    return Tracker(
        spec.to_mapping(), uri=uri, experiment=spec.experiment, run_id=run_id, run_name=name,
        enabled=distributed.is_main(),
    )


class _Silent(Reporter):
    """The reporter of processes other than the main one: prints nothing."""

    def __init__(self) -> None:
        super().__init__(quiet=True)

    def log(self, message: str) -> None:
        return None


def _join(spec: RunSpec) -> bool:
    """Join torchrun's process group when there is one; True when this call joined it."""
    if distributed.env_world_size() == 1 or distributed.world().distributed:
        return False
    device, _ = run_device(spec.run)
    distributed.init(spec.train.backend, device, float(spec.train.dist_timeout_s))
    return True


def train(
    spec: RunSpec | None = None,
    *,
    resume: str | Path | None = None,
    registries: Registries | None = None,
    quiet: bool = False,
    pipeline: Pipeline | None = None,
    reporter: Reporter | None = None,
) -> TrainResult:
    """Train the spec's model (or go on with ``resume``: a run id, run directory or
    checkpoint) and return the run's id, final checkpoint and per-epoch history.

    On resume the checkpoint's recipe is checked and used (with ``registries``, or the given
    spec's); a given ``spec`` may only change ``train.epochs`` (to train longer), and the run
    keeps its run directory and tracking store. Raises ``TrainingError`` on a NaN/Inf loss
    (the run is marked FAILED, the last good checkpoint kept) and :class:`TrainingInterrupted`
    after SIGINT/SIGTERM (checkpoint saved, run marked KILLED).

    Under torchrun (``WORLD_SIZE`` > 1) every process calls this: they join one process
    group, split each global batch (``train.batch_size``) between them, and only the main
    process prints, tracks and writes checkpoints (docs/distributed.md).
    """
    point: ResumePoint | None = None
    reporter = reporter or Reporter(quiet=quiet)
    if resume is not None:
        reg = registries if registries is not None else spec.registries if spec else None
        if reg is None:
            raise TrainingError("train(resume=...) needs the registries (or a spec)")
        point = resume_point(resume, spec, reg, notify=reporter.log)
        spec = point.spec
    if spec is None:
        raise TrainingError("train() needs a run spec or a checkpoint to resume")
    joined = _join(spec)
    if not distributed.is_main():
        reporter = _Silent()
    try:
        return _train(spec, point, pipeline, reporter)
    except TrainingInterrupted:
        distributed.barrier("waiting for the main process to save")  # it has saved
        raise
    finally:
        if joined:
            distributed.teardown()


def _train(
    spec: RunSpec, point: ResumePoint | None, pipeline: Pipeline | None, reporter: Reporter
) -> TrainResult:
    from ..tracking import resolve_uri

    previous = _determinism()
    try:
        with reporter:
            trainer = Trainer(spec, pipeline=pipeline, reporter=reporter)
            run_id: str | None = None
            run_dir: Path | None = None
            uri: str | None = None
            if point is not None:
                trainer.load_state(point.doc)
                run_id, run_dir, uri = point.run_id, point.run_dir, point.tracking_uri
            if uri is not None and uri != stable_uri(resolve_uri(spec.to_mapping())):
                reporter.log(f"logging to the tracking store the run started in: {uri}")
            with _open_tracker(spec, run_id, uri) as tracker:
                trainer.tracking_uri = stable_uri(tracker.uri) if tracker.enabled else None
                choice = trainer.precision_choice
                tags = {"mpr.train.precision": choice.precision}
                tracker.set_tags({**tags, "mpr.train.precision_reason": choice.reason})
                if choice.requested == "auto":
                    reporter.log(f"precision: {choice.precision} (auto: {choice.reason})")
                if run_id is None:
                    run_id = distributed.broadcast_object(
                        tracker.run_id or uuid.uuid4().hex, "sharing the run id"
                    )
                    run_dir = Path(spec.train.output or DEFAULT_OUTPUT) / spec.experiment / run_id
                    tracker.set_tags({"mpr.run_dir": str(run_dir.resolve())})
                world = distributed.world()
                if world.distributed and point is None:
                    tracker.log_params(
                        {"distributed.world_size": world.size, "distributed.backend": world.backend}
                    )
                assert run_dir is not None
                reporter.log(f"run {run_id}: {run_dir}")
                last = trainer.run(tracker, run_id, run_dir)
                tracker.log_artifact(last, "checkpoints")
                from ..mlflow_model import log_trained_model  # runs:/<run id>/model

                log_trained_model(tracker, trainer.model, spec, epoch=len(trainer.history))
    finally:
        _restore_determinism(previous)
    return TrainResult(run_id, last, run_dir, trainer.history)


def _determinism() -> tuple[bool, bool]:
    """torch's deterministic-algorithms setting: (enabled, warn only)."""
    return (
        torch.are_deterministic_algorithms_enabled(),
        torch.is_deterministic_algorithms_warn_only_enabled(),
    )


def _restore_determinism(previous: tuple[bool, bool]) -> None:
    """Put back the setting training started with, only if it changed: an interrupt during
    ``seed_everything`` can leave torch's lazily imported compiler half imported, and setting
    it again would then fail with an unrelated ``AttributeError`` instead of stopping."""
    if _determinism() != previous:
        torch.use_deterministic_algorithms(previous[0], warn_only=previous[1])
