"""Assembling each training step's inputs: the images of its tuples (query, positive and k
negatives) with the queries augmented, in the training process or in worker processes.

With ``train.workers: 0`` a step's inputs are assembled in the training process when the step
starts. With ``train.workers: N`` a ``torch.utils.data.DataLoader`` with N worker processes
assembles the coming steps while the current one runs its forward and backward pass.

Both give the same inputs, bit for bit: a slice of a step (one per process and accumulation
step) seeds torch's generator from (seed, epoch, step, part) and draws its augmentation from
a generator seeded the same way, wherever it is assembled; torch's CPU generator state after
the assembly travels with the inputs and the forward pass goes on from it (dropout draws do
not depend on where the inputs were made). A frame that cannot be loaded, rendered or
augmented raises :class:`TupleError` naming the frame, from the workers as well.
"""

from __future__ import annotations

import signal
import traceback
import typing
from collections.abc import Iterator, Mapping, Sequence
from types import TracebackType
from typing import Any, NamedTuple, Protocol

import numpy as np
import torch

from ..errors import MprError, RecipeError, TrainingError
from .augment import QueryAugmenter
from .seeds import augment_generator, torch_seed
from .tuples import EpochPlan


class ImageSource(Protocol):
    """What assembly needs of ``mpr.data.pipeline.DataPipeline``."""

    def images(self, ids: Sequence[str]) -> Mapping[str, np.ndarray]: ...


class TupleError(TrainingError):
    """A frame of a training tuple could not be loaded, rendered or augmented."""

    def __init__(self, message: str, frame: str | None = None) -> None:
        self.frame = frame
        super().__init__(message)

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (str(self), self.frame))


class Assembled(NamedTuple):
    """One slice of a step: {sensor: B x C x H x W} on the CPU, and torch's CPU generator state
    after assembling it (what the slice's forward pass goes on from)."""

    inputs: dict[str, torch.Tensor]
    torch_state: torch.Tensor


def check_workers(workers: int) -> int:
    """``train.workers`` as a count of processes."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0:
        raise RecipeError(
            f"train.workers must be an integer >= 0 (0 = assemble batches in the training "
            f"process), got {workers!r}"
        )
    return workers


def _describe(exc: BaseException) -> str:
    return str(exc) if isinstance(exc, MprError) else f"{type(exc).__name__}: {exc}"


class TupleAssembler:
    """Builds the inputs of a plan's tuples: frame images in tuple order (query, positive,
    negatives), queries augmented."""

    def __init__(
        self,
        pipeline: ImageSource,
        query_ids: Sequence[str],
        db_ids: Sequence[str],
        negatives: int,
        augmenter: QueryAugmenter,
    ) -> None:
        self.pipeline = pipeline
        self.query_ids = list(query_ids)
        self.db_ids = list(db_ids)
        self.negatives = int(negatives)
        self.augmenter = augmenter

    def images(
        self, plan: EpochPlan, rows: slice, rng: np.random.Generator
    ) -> dict[str, torch.Tensor]:
        """{sensor: B(2+k) x C x H x W} of the plan's tuples ``rows``, queries augmented."""
        per = 2 + self.negatives
        tuples = np.concatenate(
            [plan.queries[rows, None], plan.positives[rows, None], plan.negatives[rows]], axis=1
        )
        q_ids = [self.query_ids[i] for i in tuples[:, 0]]
        ids: list[str] = []
        for qid, row in zip(q_ids, tuples, strict=True):
            ids.append(qid)
            ids.extend(self.db_ids[j] for j in row[1:])
        try:
            fetched = self.pipeline.images(ids)
        except Exception as exc:
            raise self._failure(ids, exc) from exc
        images = {s: torch.from_numpy(np.asarray(v)) for s, v in fetched.items()}
        if self.augmenter.active:
            for i, qid in enumerate(q_ids):
                at = i * per
                try:
                    augmented = self.augmenter(qid, {s: v[at] for s, v in images.items()}, rng)
                except Exception as exc:
                    raise TupleError(
                        f"augmenting query frame '{qid}': {_describe(exc)}", qid
                    ) from exc
                for s, image in augmented.items():
                    images[s][at] = image
        return images

    def _failure(self, ids: Sequence[str], exc: Exception) -> TupleError:
        """The error of a failed batch load, naming the first frame that fails on its own."""
        for fid in dict.fromkeys(ids):
            try:
                self.pipeline.images([fid])
            except Exception as alone:
                return TupleError(f"loading frame '{fid}': {_describe(alone)}", fid)
        return TupleError(f"loading frames {', '.join(dict.fromkeys(ids))}: {_describe(exc)}")

    def assemble(
        self, plan: EpochPlan, rows: slice, seed: int, epoch: int, step: int, part: int
    ) -> Assembled:
        """One slice of a step, with the torch and augmentation seeds of (seed, epoch, step,
        part)."""
        torch.manual_seed(torch_seed(seed, epoch, step, part))
        inputs = self.images(plan, rows, augment_generator(seed, epoch, step, part))
        return Assembled(inputs, torch.get_rng_state())


class _Failed:
    """A step a worker could not assemble: the error, and the worker's traceback."""

    def __init__(self, error: TupleError, trace: str) -> None:
        self.error = error
        self.trace = trace


class EpochSteps(torch.utils.data.Dataset):
    """Steps ``first`` .. ``last - 1`` of an epoch plan; item i is step ``first + i``: its
    step index and this process's slices (``parts``, each ``local`` tuples of the global batch
    of ``batch_size``)."""

    def __init__(
        self,
        assembler: TupleAssembler,
        plan: EpochPlan,
        *,
        seed: int,
        epoch: int,
        first: int,
        last: int,
        batch_size: int,
        local: int,
        parts: Sequence[int],
    ) -> None:
        self.assembler = assembler
        self.plan = plan
        self.seed, self.epoch = int(seed), int(epoch)
        self.first, self.last = int(first), int(last)
        self.batch_size, self.local = int(batch_size), int(local)
        self.parts = list(parts)

    def __len__(self) -> int:
        return max(self.last - self.first, 0)

    def assemble(self, step: int, index: int) -> Assembled:
        """Slice ``index`` of this process's slices of ``step`` (raises :class:`TupleError`)."""
        part = self.parts[index]
        start = step * self.batch_size + part * self.local
        rows = slice(start, start + self.local)
        try:
            return self.assembler.assemble(self.plan, rows, self.seed, self.epoch, step, part)
        except TupleError as exc:
            raise TupleError(f"epoch {self.epoch}, step {step + 1}: {exc}", exc.frame) from exc

    def step(self, step: int) -> list[Assembled]:
        """This process's slices of ``step``."""
        return [self.assemble(step, i) for i in range(len(self.parts))]

    def __getitem__(self, index: int) -> tuple[int, Any]:
        step = self.first + int(index)
        try:
            return step, self.step(step)
        except Exception as exc:  # sent back as a value: the training process raises it
            error = (
                exc
                if isinstance(exc, TupleError)
                else TupleError(f"epoch {self.epoch}, step {step + 1}: {_describe(exc)}")
            )
            return step, _Failed(error, traceback.format_exc())


class _OnRead(Sequence[Assembled]):
    """The slices of one step, each assembled in this process when read."""

    def __init__(self, steps: EpochSteps, step: int) -> None:
        self.steps, self.step = steps, step

    def __len__(self) -> int:
        return len(self.steps.parts)

    @typing.overload
    def __getitem__(self, index: int) -> Assembled: ...

    @typing.overload
    def __getitem__(self, index: slice) -> Sequence[Assembled]: ...

    def __getitem__(self, index: int | slice) -> Assembled | Sequence[Assembled]:
        if isinstance(index, slice):
            return [self[i] for i in range(len(self))[index]]
        return self.steps.assemble(self.step, index)


def _quiet_worker(worker_id: int) -> None:
    """Workers leave SIGINT and SIGTERM to the training process, which stops them itself (a
    Ctrl-C reaches the whole process group)."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)


class StepInputs:
    """Each step's slices, in order, from ``workers`` processes (or this one with 0).

    A context manager: its workers live for the epoch and are stopped on leaving it, by an
    error or an interrupt as well.
    """

    def __init__(self, steps: EpochSteps, workers: int, pin_memory: bool = False) -> None:
        self.steps = steps
        self.workers = check_workers(workers)
        self.pin_memory = bool(pin_memory)
        self._iterator: Iterator[tuple[int, Any]] | None = None
        self._asked: int | None = None  # the last step asked for

    def __enter__(self) -> StepInputs:
        if self.workers > 0 and len(self.steps) > 0:
            loader = torch.utils.data.DataLoader(
                self.steps,
                batch_size=None,
                shuffle=False,
                num_workers=self.workers,
                pin_memory=self.pin_memory,
                worker_init_fn=_quiet_worker,
            )
            self._iterator = iter(loader)
        return self

    def get(self, step: int) -> Sequence[Assembled]:
        """The slices of ``step`` (the steps must be asked for in order); with 0 workers each
        slice is assembled when it is read."""
        self._asked = step
        if self._iterator is None:
            return _OnRead(self.steps, step)
        got, item = next(self._iterator)
        if got != step:
            raise TrainingError(f"the data workers sent step {got + 1}, expected {step + 1}")
        if isinstance(item, _Failed):
            error = item.error
            error.add_note(f"in a data worker process:\n{item.trace}")
            raise error
        return list(item)

    def close(self) -> None:
        """Stop the workers (waits for them; no-op with 0 workers)."""
        iterator, self._iterator = self._iterator, None
        shutdown = getattr(iterator, "_shutdown_workers", None)
        if callable(shutdown):
            shutdown()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
        # torch reports a worker that died (killed, out of memory) as a RuntimeError, raised
        # where the training process happens to be
        if self.workers and isinstance(exc, RuntimeError) and "DataLoader worker" in str(exc):
            at = "" if self._asked is None else f" while training was at step {self._asked + 1}"
            raise TrainingError(
                f"epoch {self.steps.epoch}: a data worker process died{at} ({exc}); "
                "train.workers=0 assembles the batches in the training process, where its "
                "error shows"
            ) from exc
