"""Typed settings of the recipe sections the core itself interprets.

``mpr recipe check`` validates ``train.*``, ``eval.*``, ``data.*`` (besides the dataset
configs) and ``tracking.*`` against these frozen dataclasses: every key must be a field, of
the field's type. They are parts of the run spec (``mpr.spec.RunSpec``).
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any, Literal


@dataclass(frozen=True)
class SchedulerSettings:
    """StepLR: multiply the learning rate by ``gamma`` every ``step_size`` epochs."""

    step_size: int = 5
    gamma: float = 0.5


@dataclass(frozen=True)
class AugmentSettings:
    """Query augmentation during training."""

    rotation: bool = True  # angle-consistent random yaw (column shift of every polar sensor)
    translation: float = 0.0  # metres; uniform in [-t, t] on x and y (needs re-rendering)
    # weather on training queries: augmentation configs ({name: fog, visibility: 50}, ...);
    # a query gets one of them, chosen uniformly, with probability weather_probability
    weather: tuple[Mapping[str, Any], ...] = ()
    weather_probability: float = 0.5


@dataclass(frozen=True)
class InitFromSettings:
    """Modules started from another run's weights before the first epoch (``mpr.training.
    warm_start``); an empty ``checkpoint`` starts none."""

    checkpoint: str = ""
    modules: tuple[str, ...] = ()  # module paths, e.g. encoders.radar, aggregators.radar


@dataclass(frozen=True)
class TrainSettings:
    """The paper's training procedure; every number is a recipe setting."""

    epochs: int = 12
    batch_size: int = 8  # tuples per step
    negatives: int = 10  # negatives per tuple
    lr: float = 5e-5
    weight_decay: float = 0.0
    scheduler: SchedulerSettings = field(default_factory=SchedulerSettings)
    mining: bool = True  # hard-negative mining before each epoch
    mining_pool: int = 0  # database frames sampled for mining (0 = all)
    # epochs that take random negatives before hard-negative mining starts (measured: hard
    # negatives from the first epoch contract the descriptors of a fresh model)
    random_negative_epochs: int = 0
    # start aggregators from the data: "kmeans" (NetVLAD centres from k-means of encoder
    # features on training frames, as the NetVLAD authors do) or "none"
    init_aggregators: Literal["none", "kmeans"] = "none"
    init_from: InitFromSettings = field(default_factory=InitFromSettings)
    diagnostics: bool = True  # descriptor spread and NetVLAD usage per epoch; collapse warnings
    augment: AugmentSettings = field(default_factory=AugmentSettings)
    validate: bool = True  # validation AR@1 after every epoch (val queries of the train split)
    max_steps_per_epoch: int = 0  # 0 = every training query once per epoch
    # processes assembling the coming steps' tuples while a step runs (0 = in the training
    # process); any value trains the same weights. 2 measured fastest on the quickstart (CPU)
    workers: int = 2
    output: str = "runs"  # checkpoints go to <output>/<experiment>/<run id>/
    # several processes (torchrun, mpr train --nproc N; docs/distributed.md): batch_size is
    # the global batch, split over the processes and the accumulation steps
    accumulate: int = 1  # gradient accumulation steps per optimizer step
    sync_batchnorm: bool = False  # BatchNorm statistics over all processes (SyncBatchNorm)
    backend: str = "auto"  # auto (nccl on CUDA, else gloo) | gloo | nccl
    dist_timeout_s: float = 300.0  # a collective waiting longer fails (a rank died)


#: The FAISS indexes ``eval.index`` may name.
INDEXES: tuple[str, ...] = ("flat", "hnsw", "ivf")


@dataclass(frozen=True)
class EvalSettings:
    """The evaluation protocol."""

    recall_at: tuple[int, ...] = (1, 5, 10, 20)
    recall_at_percent: float = 1.0  # AR@1 % of the database as well (0 = off)
    thresholds: int = 1000  # max-F1 threshold sweep
    index: str = "flat"  # flat | hnsw | ivf (the FAISS retriever used when retriever is unset)
    retriever: Mapping[str, Any] | None = None  # a retrievers component, e.g. {name: scan_context}
    batch_size: int = 32
    top_k_saved: int = 20  # top-k ids per query in the per-query CSV
    rotate: tuple[float, ...] = ()  # degrees; empty = no rotation study
    # degrees: the database is also described turned by each (its best-matching turn counts)
    database_rotations: tuple[float, ...] = ()
    query_augmentations: tuple[Mapping[str, Any], ...] = ()  # augmentation configs


@dataclass(frozen=True)
class DataSettings:
    """Where data comes from and the distance thresholds (dataset configs live in train/test)."""

    cache: str = ".mpr-cache"
    positive_radius: float = 9.0  # training positives within this distance (m)
    negative_radius: float = 18.0  # training negatives beyond this distance (m)
    test_radius: float = 9.0  # a retrieved frame is correct within this distance (m)
    workers: int = 2


@dataclass(frozen=True)
class TrackingSettings:
    """MLflow tracking; ``uri`` falls back to $MLFLOW_TRACKING_URI, then sqlite:///mlflow.db."""

    enabled: bool = True
    uri: str | None = None
    experiment: str | None = None  # default: the recipe's name
    registered_model: str | None = None  # register the trained model under this name


def field_names(cls: type) -> list[str]:
    return [f.name for f in fields(cls)]


def from_mapping(cls: type, values: Mapping[str, Any] | None) -> Any:
    """Build a settings dataclass from a checked recipe section (nested dataclasses included;
    lists become tuples)."""
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    for key, value in (values or {}).items():
        hint = hints[key]
        if dataclasses.is_dataclass(hint) and isinstance(value, Mapping):
            value = from_mapping(hint, value)  # type: ignore[arg-type]
        elif isinstance(value, list):
            value = tuple(value)
        kwargs[key] = value
    return cls(**kwargs)


def to_mapping(settings: Any, given: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """A settings dataclass as a plain recipe section (tuples as lists, mappings as dicts).

    ``given`` (the nested keys a recipe gave: ``{"scheduler": {"gamma": {}}}``) keeps only
    those keys; None keeps every field.
    """
    out: dict[str, Any] = {}
    for f in fields(settings):
        if given is not None and f.name not in given:
            continue
        value = getattr(settings, f.name)
        # (a Component is a dataclass too, but renders as the mapping it is)
        if dataclasses.is_dataclass(value) and not isinstance(value, Mapping):
            out[f.name] = to_mapping(value, None if given is None else given[f.name])
        else:
            out[f.name] = plain(value)
    return out


def plain(value: Any) -> Any:
    """Mappings and sequences as dicts and lists, recursively (for YAML and checkpoints)."""
    if isinstance(value, Mapping):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    return value
