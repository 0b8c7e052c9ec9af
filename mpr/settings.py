"""Typed settings of the recipe sections the core itself interprets.

``mpr recipe check`` validates ``train.*``, ``eval.*``, ``data.*`` (besides the dataset
configs) and ``tracking.*`` against these dataclasses: every key must be a field, of the
field's type.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any


@dataclass
class SchedulerSettings:
    """StepLR: multiply the learning rate by ``gamma`` every ``step_size`` epochs."""

    step_size: int = 5
    gamma: float = 0.5


@dataclass
class AugmentSettings:
    """Query augmentation during training."""

    rotation: bool = True  # angle-consistent random yaw (column shift of every polar sensor)
    translation: float = 0.0  # metres; uniform in [-t, t] on x and y (needs re-rendering)


@dataclass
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
    augment: AugmentSettings = field(default_factory=AugmentSettings)
    validate: bool = True  # validation AR@1 after every epoch (val queries of the train split)
    max_steps_per_epoch: int = 0  # 0 = every training query once per epoch
    workers: int = 0
    output: str = "runs"  # checkpoints go to <output>/<experiment>/<run id>/


@dataclass
class EvalSettings:
    """The evaluation protocol."""

    recall_at: list[int] = field(default_factory=lambda: [1, 5, 10, 20])
    recall_at_percent: float = 1.0  # AR@1 % of the database as well (0 = off)
    thresholds: int = 1000  # max-F1 threshold sweep
    index: str = "flat"  # flat | hnsw | ivf
    batch_size: int = 32
    top_k_saved: int = 20  # top-k ids per query in the per-query CSV
    rotate: list[float] = field(default_factory=list)  # degrees; empty = no rotation study
    query_augmentations: list[dict[str, Any]] = field(default_factory=list)


@dataclass
class DataSettings:
    """Where data comes from and the distance thresholds (dataset configs live in train/test)."""

    cache: str = ".mpr-cache"
    positive_radius: float = 9.0  # training positives within this distance (m)
    negative_radius: float = 18.0  # training negatives beyond this distance (m)
    test_radius: float = 9.0  # a retrieved frame is correct within this distance (m)
    workers: int = 2


@dataclass
class TrackingSettings:
    """MLflow tracking; ``uri`` falls back to $MLFLOW_TRACKING_URI, then sqlite:///mlflow.db."""

    enabled: bool = True
    uri: str | None = None
    experiment: str | None = None  # default: the recipe's name


def field_names(cls: type) -> list[str]:
    return [f.name for f in fields(cls)]


def from_mapping(cls: type, values: dict[str, Any] | None) -> Any:
    """Build a settings dataclass from a recipe section (nested dataclasses included).

    Unknown keys raise ``RecipeError``; ``mpr recipe check`` reports type problems earlier.
    """
    import dataclasses
    import typing

    from .errors import RecipeError

    values = dict(values or {})
    hints = typing.get_type_hints(cls)
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise RecipeError(f"{cls.__name__}: unknown key(s) {unknown}; valid: {sorted(names)}")
    kwargs: dict[str, Any] = {}
    for key, value in values.items():
        hint = hints[key]
        if dataclasses.is_dataclass(hint) and isinstance(value, dict):
            value = from_mapping(hint, value)  # type: ignore[arg-type]
        kwargs[key] = value
    return cls(**kwargs)
