"""The run spec: a recipe parsed once into a typed, immutable tree.

``mpr.validate.build_spec(recipe, registries)`` checks a resolved recipe and builds its
:class:`RunSpec` in one pass (``mpr recipe check`` is the same pass, keeping the problems);
every consumer (model assembly, data pipeline, training, evaluation, the quickstart) takes the
spec, never the raw mapping. The registries the spec was checked against travel inside it
(``spec.registries``), so no consumer reaches for a global.

A component config (an encoder, a dataset, a loss) stays a mapping ``{name, **settings}``
(:class:`Component`): the registry builds it, the spec only guarantees that its name and
settings were checked. ``to_mapping()`` renders the spec back to the resolved recipe, as logged
to MLflow and stored in checkpoints; ``to_mapping(full=True)`` adds every default.
"""

from __future__ import annotations

import copy
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

from .refs import DESCRIPTOR_KEY
from .settings import (
    DataSettings,
    EvalSettings,
    TrackingSettings,
    TrainSettings,
    plain,
    to_mapping,
)

if TYPE_CHECKING:  # pragma: no cover
    from .registry import Registries

#: Experiment (and run folder) name of a recipe that names neither.
DEFAULT_EXPERIMENT = "mpr"
#: Keys of ``data`` that hold dataset configs (the rest are ``DataSettings``).
DATASET_KEYS = ("train", "test")
#: Key of a loss config the core consumes (the loss never sees it).
WEIGHT_KEY = "weight"


@dataclass(frozen=True, eq=False)
class Component(Mapping[str, Any]):
    """A checked component config: ``{"name": ..., **settings}``, read-only."""

    name: str
    settings: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "settings", MappingProxyType(copy.deepcopy(dict(self.settings))))

    def __getitem__(self, key: str) -> Any:
        return self.name if key == "name" else self.settings[key]

    def __iter__(self) -> Iterator[str]:
        yield "name"
        yield from self.settings

    def __len__(self) -> int:
        return 1 + len(self.settings)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Mapping) and dict(self.items()) == dict(other.items())

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"Component({self.to_mapping()!r})"

    def to_mapping(self) -> dict[str, Any]:
        """A fresh plain dict (what ``Registry.build`` receives)."""
        return {"name": self.name, **plain(copy.deepcopy(dict(self.settings)))}

    @classmethod
    def of(cls, config: str | Mapping[str, Any]) -> Component:
        """From ``"name"`` or ``{"name": ..., **settings}``."""
        if isinstance(config, str):
            return cls(config)
        return cls(str(config["name"]), {k: v for k, v in config.items() if k != "name"})


#: The numeric precisions that run.
PRECISIONS: tuple[str, ...] = ("fp32", "bf16")
#: What a recipe or a ``--precision`` option may say (``auto`` is resolved to one of the above).
RUN_PRECISIONS: tuple[str, ...] = (*PRECISIONS, "auto")
#: How a model's initial weights are drawn (top-level ``init``; ``mpr.model.module_init``).
INITS: tuple[str, ...] = ("global", "per_module")


@dataclass(frozen=True)
class RunSettings:
    """The recipe's top-level run keys."""

    name: str | None = None
    description: str | None = None
    seed: int = 0
    device: str = "auto"  # auto | cpu | cuda | cuda:N
    precision: str = "fp32"  # fp32 | bf16 | auto (resolved per run, mpr.devices)
    # where initial weights come from: "global" (the seeded global generator, module after
    # module) or "per_module" (each module's own generator, seeded by the seed and its name)
    init: str = "global"


@dataclass(frozen=True)
class SensorSpec:
    """One recipe sensor: which dataset sensor it reads, how it is rendered and encoded."""

    representation: Component
    encoder: Component
    source: str | None = None  # the dataset's sensor name (default: the recipe sensor's name)


@dataclass(frozen=True)
class GateSpec:
    """A query-side gate on a branch's retrieval weight (``branches.<name>.gate``): a query
    whose ``sensor`` image has a range profile unlike the database's (its cosine to the
    database's mean profile below the database frames' own ``percentile``) is searched with
    the branch's weight times ``low`` (``mpr.evaluation.query_gate``)."""

    sensor: str
    low: float = 0.5
    percentile: float = 1.0

    def to_mapping(self) -> dict[str, Any]:
        return {"sensor": self.sensor, "low": self.low, "percentile": self.percentile}


@dataclass(frozen=True)
class BranchSpec:
    """One branch: its input sensors, a fuser when it has several, and its aggregator."""

    inputs: tuple[str, ...]
    aggregator: Component
    fuser: Component | None = None
    #: the factor on this branch's (unit-length) descriptor inside the final descriptor
    weight: float = 1.0
    #: lowers ``weight`` for queries whose sensor looks degraded (retrieval only)
    gate: GateSpec | None = None


@dataclass(frozen=True)
class LossSpec:
    """One loss term: the loss component and its core weight (None: not given, 1.0)."""

    loss: Component
    weight: float | None = None

    @property
    def factor(self) -> float:
        return 1.0 if self.weight is None else float(self.weight)


@dataclass(frozen=True)
class DataSpec:
    """Data settings, the training dataset and the test datasets by label."""

    settings: DataSettings = field(default_factory=DataSettings)
    train: Component | None = None
    test: Mapping[str, Component] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "test", MappingProxyType(dict(self.test)))

    def datasets(self) -> list[tuple[str, str, Component]]:
        """(label, role "train" | "test", config) of every dataset; training is ``train``."""
        out = [("train", "train", self.train)] if self.train is not None else []
        return out + [(label, "test", cfg) for label, cfg in self.test.items()]


def _frozen_mapping(values: Mapping[str, Any]) -> Mapping[str, Any]:
    return MappingProxyType(dict(values))


@dataclass(frozen=True)
class RunSpec:
    """A checked recipe: everything a run needs, typed; ``registries`` build its components.

    Made by ``mpr.validate.build_spec`` (from a recipe) or directly in Python (then checked
    with ``mpr.validate.check_spec``). Equality compares the run, not the registries, the
    origins or which keys a recipe spelled out.
    """

    sensors: Mapping[str, SensorSpec]
    branches: Mapping[str, BranchSpec]
    registries: Registries = field(compare=False, repr=False)
    run: RunSettings = field(default_factory=RunSettings)
    descriptor: tuple[str, ...] = ()  # branches concatenated; empty: every branch
    losses: tuple[LossSpec, ...] = ()
    data: DataSpec = field(default_factory=DataSpec)
    train: TrainSettings = field(default_factory=TrainSettings)
    eval: EvalSettings = field(default_factory=EvalSettings)
    tracking: TrackingSettings = field(default_factory=TrackingSettings)
    #: key path -> the file (or ``--set``) that gave it, for error messages
    origins: Mapping[str, str] = field(default_factory=dict, compare=False, repr=False)
    #: the recipe file (None for a spec made in code)
    path: Path | None = field(default=None, compare=False, repr=False)
    #: the nested keys the recipe gave (None: render every field)
    given: Mapping[str, Any] | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "sensors", _frozen_mapping(self.sensors))
        object.__setattr__(self, "branches", _frozen_mapping(self.branches))
        object.__setattr__(self, "origins", _frozen_mapping(self.origins))
        object.__setattr__(self, "descriptor", tuple(self.descriptor))
        object.__setattr__(self, "losses", tuple(self.losses))

    # ---- derived views -------------------------------------------------------------------

    @property
    def name(self) -> str:
        """The recipe's name (``mpr`` when it has none)."""
        return self.run.name or DEFAULT_EXPERIMENT

    @property
    def experiment(self) -> str:
        """The MLflow experiment and run-folder name: ``tracking.experiment``, else the
        recipe's ``name``, else ``mpr``."""
        return self.tracking.experiment or self.run.name or DEFAULT_EXPERIMENT

    @property
    def descriptor_parts(self) -> tuple[str, ...]:
        """The branches whose descriptors make the final one, in order."""
        return self.descriptor or tuple(self.branches)

    @property
    def gates(self) -> dict[str, GateSpec]:
        """{branch: its query gate} of the branches that have one (retrieval only)."""
        return {b: branch.gate for b, branch in self.branches.items() if branch.gate is not None}

    @property
    def used_sensors(self) -> list[str]:
        """Sensors some branch reads, in branch order (others are never built)."""
        used: list[str] = []
        for branch in self.branches.values():
            used += [s for s in branch.inputs if s not in used]
        return used

    @property
    def outputs(self) -> list[str]:
        """The model's outputs: one per branch and the descriptor."""
        return [*self.branches, DESCRIPTOR_KEY]

    def source_of(self, sensor: str) -> str:
        """The dataset sensor a recipe sensor reads."""
        return self.sensors[sensor].source or sensor

    def loss_labels(self) -> list[str]:
        """Log names of the losses: a name used twice gets ``_2``, ``_3`` ..."""
        seen: dict[str, int] = {}
        labels: list[str] = []
        for term in self.losses:
            seen[term.loss.name] = seen.get(term.loss.name, 0) + 1
            n = seen[term.loss.name]
            labels.append(term.loss.name if n == 1 else f"{term.loss.name}_{n}")
        return labels

    def gives(self, keypath: str) -> bool:
        """Did the recipe spell ``keypath`` out (always True for a spec made in code)?"""
        node: Mapping[str, Any] | None = self.given
        for part in keypath.split("."):
            if node is None:
                return True
            if part not in node:
                return False
            node = node[part]
        return True

    def origin(self, keypath: str) -> str:
        """The file (or ``--set``) that gave ``keypath``, falling back to its nearest parent."""
        parts = keypath.split(".")
        while parts:
            key = ".".join(parts)
            if key in self.origins:
                return self.origins[key]
            parts.pop()
        return str(self.path) if self.path else "<recipe>"

    # ---- rendering -----------------------------------------------------------------------

    def _given(self, key: str) -> Mapping[str, Any] | None:
        """The given keys of a section (None: all); raises KeyError when it was not given."""
        if self.given is None:
            return None
        return self.given[key]

    def _has(self, key: str) -> bool:
        return self.given is None or key in self.given

    def to_mapping(self, full: bool = False) -> dict[str, Any]:
        """The resolved recipe: the keys it gave (``full``: every setting, defaults too)."""
        given = None if full else self.given
        out: dict[str, Any] = {}
        run = to_mapping(self.run, given)
        out.update(run if given is not None else {k: v for k, v in run.items() if v is not None})
        out["sensors"] = {
            name: {
                **({"source": s.source} if s.source is not None else {}),
                "representation": s.representation.to_mapping(),
                "encoder": s.encoder.to_mapping(),
            }
            for name, s in self.sensors.items()
        }
        out["branches"] = {
            name: {
                "inputs": list(b.inputs),
                **({"fuser": b.fuser.to_mapping()} if b.fuser is not None else {}),
                "aggregator": b.aggregator.to_mapping(),
                **({"weight": b.weight} if full or b.weight != 1.0 else {}),
                **({"gate": b.gate.to_mapping() if b.gate is not None else None}
                   if full or b.gate is not None else {}),
            }
            for name, b in self.branches.items()
        }
        if full or self._has("descriptor"):
            out["descriptor"] = list(self.descriptor_parts if full else self.descriptor)
        if full or self._has("losses"):
            out["losses"] = [
                {**t.loss.to_mapping(), **({WEIGHT_KEY: t.weight} if t.weight is not None else {})}
                for t in self.losses
            ]
        if full or self._has("data"):
            data = to_mapping(self.data.settings, None if full else self._given("data"))
            if self.data.train is not None:
                data["train"] = self.data.train.to_mapping()
            elif not full and "train" in (self._given("data") or {}):
                data["train"] = None  # spelled out as null (evaluation-only recipes)
            if self.data.test or (not full and "test" in (self._given("data") or {})):
                data["test"] = {k: v.to_mapping() for k, v in self.data.test.items()}
            out["data"] = data
        for key in ("train", "eval", "tracking"):
            if full or self._has(key):
                out[key] = to_mapping(getattr(self, key), None if full else self._given(key))
        return _ordered(out, self.given)

    def to_yaml(self, full: bool = False) -> str:
        from .recipe import dump_yaml

        return dump_yaml(self.to_mapping(full))


def _ordered(out: dict[str, Any], given: Mapping[str, Any] | None) -> dict[str, Any]:
    """Top-level keys in the recipe's order (rendered-only keys after)."""
    if given is None:
        return out
    order = [k for k in given if k in out] + [k for k in out if k not in given]
    return {k: out[k] for k in order}
