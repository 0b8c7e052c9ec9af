"""Recipe -> run spec: every check of ``mpr recipe check`` and the build of the spec, in one pass.

:func:`parse_recipe` walks a resolved recipe once, collecting every problem (not only the
first) with its key path, the file that set it, what would be valid and the closest valid
name, and builds the typed :class:`mpr.spec.RunSpec` when there are none. ``mpr recipe check``
reports the problems; :func:`build_spec` raises them as one ``RecipeError``. Check and build
therefore cannot disagree.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import types
import typing
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

from .errors import RecipeError
from .recipe import Recipe, apply_override, load_recipe, recipe_from_dict
from .refs import DESCRIPTOR_KEY, RefersTo, references
from .registry import Registries, Registry, Setting, closest
from .settings import (
    INDEXES,
    DataSettings,
    EvalSettings,
    TrackingSettings,
    TrainSettings,
    from_mapping,
)
from .spec import (
    DATASET_KEYS,
    INITS,
    RUN_PRECISIONS,
    WEIGHT_KEY,
    BranchSpec,
    Component,
    DataSpec,
    GateSpec,
    LossSpec,
    RunSettings,
    RunSpec,
    SensorSpec,
)

TOP_LEVEL = {
    "name": str,
    "description": str,
    "seed": int,
    "device": str,
    "precision": str,
    "init": str,
    "sensors": dict,
    "branches": dict,
    "descriptor": list,
    "losses": list,
    "data": dict,
    "train": dict,
    "eval": dict,
    "tracking": dict,
}
CHOICES = {"device": ("auto", "cpu", "cuda"), "precision": RUN_PRECISIONS, "init": INITS}
SENSOR_KEYS = ("source", "representation", "encoder")
BRANCH_KEYS = ("inputs", "fuser", "aggregator", "weight", "gate")
GATE_KEYS = ("sensor", "low", "percentile")
#: Constructor arguments the core supplies itself (never required from a recipe).
INJECTED = {"in_channels", "input_shape", "in_shapes", "in_shape"}
#: Keys of a component config the core consumes before building it.
CORE_COMPONENT_KEYS = {"losses": {WEIGHT_KEY: float}}
#: Training settings that must be positive integers.
POSITIVE_TRAIN_KEYS = ("epochs", "batch_size", "negatives")


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a recipe."""

    path: str
    message: str
    origin: str = ""
    suggestion: str | None = None

    def __str__(self) -> str:
        hint = f" (did you mean {self.suggestion}?)" if self.suggestion else ""
        where = f" [{self.origin}]" if self.origin else ""
        return f"{self.path}: {self.message}{hint}{where}"


def type_matches(value: Any, annotation: Any) -> bool:
    """Does a YAML value fit a type hint? Unknown constructs are accepted."""
    if annotation is inspect.Parameter.empty or annotation is Any:
        return True
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is Annotated:
        return type_matches(value, args[0])
    if origin is typing.Union or (hasattr(types, "UnionType") and origin is types.UnionType):
        return any(type_matches(value, a) for a in args)
    if origin is typing.Literal:
        return value in args
    if annotation is type(None):
        return value is None
    if annotation is bool:
        return isinstance(value, bool)
    if annotation is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if annotation is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if annotation is str:
        return isinstance(value, str)
    if dataclasses.is_dataclass(annotation):
        return isinstance(value, dict)
    if origin in (list, Sequence, typing.Sequence, tuple) or annotation in (list, tuple):
        if not isinstance(value, (list, tuple)):
            return False
        if origin is tuple and args and args[-1] is not Ellipsis:
            return len(value) == len(args) and all(
                type_matches(v, a) for v, a in zip(value, args, strict=True)
            )
        inner = args[0] if args else Any
        return all(type_matches(v, inner) for v in value)
    if origin in (dict, Mapping, typing.Mapping) or annotation in (dict,):
        if not isinstance(value, dict):
            return False
        if len(args) == 2:
            return all(type_matches(k, args[0]) and type_matches(v, args[1])
                       for k, v in value.items())
        return True
    if isinstance(annotation, type):
        return isinstance(value, annotation)
    return True


def type_name(annotation: Any) -> str:
    """A type hint as a recipe author reads it (a variadic tuple is a YAML list)."""
    if annotation is inspect.Parameter.empty:
        return "any"
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is Annotated:
        return type_name(args[0])
    if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
        return f"list[{type_name(args[0])}]"
    if isinstance(annotation, type) and not args:
        return annotation.__name__
    return (
        str(annotation).replace("typing.", "").replace("collections.abc.", "")
        .replace("NoneType", "None")
    )


def _given_keys(value: Any) -> dict[str, Any]:
    """The nested keys of a mapping (``{"train": {"lr": {}}}``), leaves as empty dicts."""
    if not isinstance(value, Mapping):
        return {}
    return {str(k): _given_keys(v) for k, v in value.items()}


def _or_default(value: Any, default: Any) -> Any:
    return default if value is None else value


class SpecBuilder:
    """Checks one resolved recipe and builds its spec; :meth:`run` returns both."""

    def __init__(self, recipe: Recipe, registries: Registries) -> None:
        self.recipe = recipe
        self.data = recipe.data
        self.reg = registries
        self.problems: list[Problem] = []
        sensors, branches = self.data.get("sensors"), self.data.get("branches")
        self.names: dict[str, list[str]] = {
            "sensor": [str(s) for s in sensors] if isinstance(sensors, dict) else [],
            "branch": [str(b) for b in branches] if isinstance(branches, dict) else [],
        }
        self.names["output"] = [*self.names["branch"], DESCRIPTOR_KEY]

    def add(self, path: str, message: str, suggestion: str | None = None) -> None:
        self.problems.append(Problem(path, message, self.recipe.origin(path), suggestion))

    # -- generic pieces ---------------------------------------------------------------
    def check_component(
        self, path: str, config: Any, registry: Registry[Any], extra: Mapping[str, Any] = ()
    ) -> Component | None:
        """A ``{name: ..., **settings}`` mapping against its registry (``extra``: core keys
        of this kind, checked by type and left in the returned component)."""
        kind = registry.singular
        if isinstance(config, str):
            config = {"name": config}
        if not isinstance(config, dict):
            self.add(path, f"must be a mapping with a 'name' key (a {kind}); got {config!r}")
            return None
        name = config.get("name")
        if name is None:
            self.add(f"{path}.name", f"missing: the {kind} to use; valid: {registry.list()}")
            return None
        if not isinstance(name, str) or name not in registry:
            valid = ", ".join(registry.list()) or "none registered"
            self.add(
                f"{path}.name",
                f"unknown {kind} '{name}'; valid: {valid}",
                closest(str(name), registry.list()),
            )
            return None
        before = len(self.problems)
        entry = registry.entry(name)
        settings: dict[str, Setting] = entry.settings()
        refs = references(entry.obj)
        extra = dict(extra)
        for key, value in config.items():
            if key == "name":
                continue
            if key in extra:
                if not type_matches(value, extra[key]):
                    self.add(f"{path}.{key}", f"expected {type_name(extra[key])}, got {value!r}")
                continue
            if key not in settings:
                valid = ", ".join(settings) or "none"
                self.add(
                    f"{path}.{key}",
                    f"{kind} '{name}' has no setting '{key}'; valid: {valid}",
                    closest(key, list(settings)),
                )
                continue
            setting = settings[key]
            if not type_matches(value, setting.annotation):
                self.add(
                    f"{path}.{key}",
                    f"expected {type_name(setting.annotation)}, got {value!r} "
                    f"({type(value).__name__})",
                )
                continue
            bounds = getattr(setting, "problem", None)
            problem = bounds(value) if callable(bounds) else None
            if problem:
                self.add(f"{path}.{key}", str(problem))
            elif key in refs and isinstance(value, str):
                self.check_reference(f"{path}.{key}", value, refs[key])
        for key, setting in settings.items():
            if setting.required and key not in config and key not in INJECTED:
                self.add(f"{path}.{key}", f"required setting of {kind} '{name}' is missing")
        return Component.of(config) if len(self.problems) == before else None

    def check_reference(self, path: str, value: str, ref: RefersTo) -> None:
        """A setting marked ``BranchRef`` / ``SensorRef`` / ``OutputRef`` names a real one."""
        valid = self.names[ref.kind]
        if value in valid:
            return
        if ref.kind == "output":
            message = f"'{value}' is not a branch or '{DESCRIPTOR_KEY}'"
        else:
            plural = "branches" if ref.kind == "branch" else "sensors"
            message = f"'{value}' is not a {ref.kind}; {plural}: {', '.join(valid) or 'none'}"
        self.add(path, message, closest(value, valid))

    def check_dataclass(self, path: str, values: Any, cls: type, skip: Sequence[str] = ()) -> bool:
        """A core section against its settings dataclass; True when it has no problem."""
        if values is None:
            return True
        if not isinstance(values, dict):
            self.add(path, f"must be a mapping; got {type(values).__name__}")
            return False
        before = len(self.problems)
        hints = typing.get_type_hints(cls)
        names = [f.name for f in dataclasses.fields(cls)]
        for key, value in values.items():
            if key in skip:
                continue
            if key not in hints:
                self.add(
                    f"{path}.{key}",
                    f"unknown key; valid: {', '.join([*names, *skip])}",
                    closest(key, [*names, *skip]),
                )
                continue
            hint = hints[key]
            if dataclasses.is_dataclass(hint) and isinstance(value, dict):
                self.check_dataclass(f"{path}.{key}", value, hint)  # type: ignore[arg-type]
            elif not type_matches(value, hint):
                self.add(f"{path}.{key}", f"expected {type_name(hint)}, got {value!r}")
        return len(self.problems) == before

    def settings(self, path: str, cls: type, skip: Sequence[str] = ()) -> Any:
        """The section ``path`` checked and built as ``cls`` (None when it has problems)."""
        values = self.data.get(path)
        if not self.check_dataclass(path, values, cls, skip):
            return None
        if not isinstance(values, dict):
            return cls()
        return from_mapping(cls, {k: v for k, v in values.items() if k not in skip})

    # -- sections ---------------------------------------------------------------------
    def run(self) -> RunSpec | None:
        """Check every section; the spec, or None when any problem was found."""
        run = self.check_run()
        sensors = self.data.get("sensors")
        branches = self.data.get("branches")
        if not isinstance(sensors, dict) or not sensors:
            self.add("sensors", "a recipe needs at least one sensor")
            sensors = {}
        if not isinstance(branches, dict) or not branches:
            self.add("branches", "a recipe needs at least one branch")
            branches = {}
        sensor_specs = self.check_sensors(sensors)
        branch_specs = self.check_branches(branches, sensors)
        descriptor = self.check_descriptor(branches)
        losses = self.check_losses()
        data = self.check_data()
        train = self.settings("train", TrainSettings)
        if train is not None:
            for key in POSITIVE_TRAIN_KEYS:
                value = getattr(train, key)
                if value < 1:
                    self.add(f"train.{key}", f"must be a positive integer, got {value!r}")
        evaluation = self.settings("eval", EvalSettings)
        tracking = self.settings("tracking", TrackingSettings)
        query_augmentations = self.augmentation_list("eval.query_augmentations")
        train_weather = self.augmentation_list("train.augment.weather")
        raw_retriever = (self.data.get("eval") or {}).get("retriever")
        retriever = None
        if raw_retriever is not None:
            retriever = self.check_component("eval.retriever", raw_retriever, self.reg.retrievers)
        elif evaluation is not None and evaluation.index not in INDEXES:
            self.add("eval.index", f"'{evaluation.index}' is not one of {', '.join(INDEXES)}",
                     closest(evaluation.index, list(INDEXES)))
        if self.problems:
            return None
        assert run is not None and evaluation is not None
        if train is not None and train_weather:
            augment = dataclasses.replace(train.augment, weather=train_weather)
            train = dataclasses.replace(train, augment=augment)
        evaluation = dataclasses.replace(
            evaluation, query_augmentations=query_augmentations, retriever=retriever
        )
        return RunSpec(
            sensors=sensor_specs,
            branches=branch_specs,
            registries=self.reg,
            run=run,
            descriptor=descriptor,
            losses=losses,
            data=data,
            train=train,
            eval=evaluation,
            tracking=tracking,
            origins=dict(self.recipe.origins),
            path=self.recipe.path,
            given=_given_keys(self.data),
        )

    def augmentation_list(self, path: str) -> tuple[Component, ...]:
        """The augmentation configs listed at the dotted ``path`` (e.g.
        ``train.augment.weather``), each checked against the augmentations registry (a problem
        is recorded per entry; entries with problems are left out)."""
        raw: Any = self.data
        for key in path.split("."):
            raw = raw.get(key) if isinstance(raw, dict) else None
        if not isinstance(raw, list):
            return ()
        checked = [
            self.check_component(f"{path}.{i}", aug, self.reg.augmentations)
            for i, aug in enumerate(raw)
        ]
        return tuple(c for c in checked if c is not None)

    def check_run(self) -> RunSettings | None:
        before = len(self.problems)
        for key, value in self.data.items():
            if key not in TOP_LEVEL:
                self.add(key, f"unknown top-level key; valid: {', '.join(TOP_LEVEL)}",
                         closest(key, list(TOP_LEVEL)))
            elif not isinstance(value, TOP_LEVEL[key]) and value is not None:
                self.add(key, f"expected {TOP_LEVEL[key].__name__}, got {value!r}")
        for key, valid in CHOICES.items():
            if key in self.data and self.data[key] not in valid:
                self.add(key, f"'{self.data[key]}' is not one of {', '.join(valid)}",
                         closest(str(self.data[key]), list(valid)))
        if len(self.problems) > before:
            return None
        d = self.data
        defaults = RunSettings()
        return RunSettings(
            name=d.get("name"),
            description=d.get("description"),
            seed=_or_default(d.get("seed"), defaults.seed),
            device=_or_default(d.get("device"), defaults.device),
            precision=_or_default(d.get("precision"), defaults.precision),
            init=_or_default(d.get("init"), defaults.init),
        )

    def check_sensors(self, sensors: dict[str, Any]) -> dict[str, SensorSpec]:
        out: dict[str, SensorSpec] = {}
        for name, sensor in sensors.items():
            path = f"sensors.{name}"
            if not isinstance(sensor, dict):
                self.add(path, "must be a mapping with 'representation' and 'encoder'")
                continue
            for key in sensor:
                if key not in SENSOR_KEYS:
                    self.add(f"{path}.{key}", f"unknown key; valid: {', '.join(SENSOR_KEYS)}",
                             closest(key, list(SENSOR_KEYS)))
            source = sensor.get("source")
            if "source" in sensor and not isinstance(source, str):
                self.add(f"{path}.source", f"expected the dataset's sensor name, got {source!r}")
            parts: dict[str, Component | None] = {}
            for key, registry in (("representation", self.reg.representations),
                                  ("encoder", self.reg.encoders)):
                if key not in sensor:
                    self.add(f"{path}.{key}", f"missing; valid {registry.kind}: {registry.list()}")
                    parts[key] = None
                else:
                    parts[key] = self.check_component(f"{path}.{key}", sensor[key], registry)
            rep, enc = parts["representation"], parts["encoder"]
            if rep is not None and enc is not None:
                out[str(name)] = SensorSpec(rep, enc, source if isinstance(source, str) else None)
        return out

    def check_branches(
        self, branches: dict[str, Any], sensors: dict[str, Any]
    ) -> dict[str, BranchSpec]:
        out: dict[str, BranchSpec] = {}
        for name, branch in branches.items():
            path = f"branches.{name}"
            if not isinstance(branch, dict):
                self.add(path, "must be a mapping with 'inputs' and 'aggregator'")
                continue
            before = len(self.problems)
            for key in branch:
                if key not in BRANCH_KEYS:
                    self.add(f"{path}.{key}", f"unknown key; valid: {', '.join(BRANCH_KEYS)}",
                             closest(key, list(BRANCH_KEYS)))
            inputs = branch.get("inputs")
            if not isinstance(inputs, list) or not inputs:
                self.add(f"{path}.inputs", "must be a non-empty list of declared sensors")
                inputs = []
            for i, s in enumerate(inputs):
                if s not in sensors:
                    self.add(
                        f"{path}.inputs.{i}",
                        f"sensor '{s}' is not declared under 'sensors' "
                        f"(declared: {', '.join(sensors) or 'none'})",
                        closest(str(s), list(sensors)),
                    )
            if len(inputs) > 1 and not branch.get("fuser"):
                self.add(f"{path}.fuser", f"{len(inputs)} inputs need a fuser; valid: "
                         f"{self.reg.fusers.list()}")
            if len(inputs) == 1 and branch.get("fuser"):
                self.add(f"{path}.fuser", "a branch with one input has no fuser")
            fuser = None
            if branch.get("fuser") and len(inputs) > 1:
                fuser = self.check_component(f"{path}.fuser", branch["fuser"], self.reg.fusers)
            aggregator = None
            if "aggregator" not in branch:
                self.add(f"{path}.aggregator", f"missing; valid: {self.reg.aggregators.list()}")
            else:
                aggregator = self.check_component(f"{path}.aggregator", branch["aggregator"],
                                                  self.reg.aggregators)
            weight = self.check_branch_weight(path, branch.get("weight", 1.0))
            gate = self.check_gate(f"{path}.gate", branch.get("gate"), inputs)
            if aggregator is not None and len(self.problems) == before:
                out[str(name)] = BranchSpec(tuple(str(s) for s in inputs), aggregator, fuser,
                                            weight, gate)
        return out

    def check_gate(self, path: str, value: Any, inputs: list[Any]) -> GateSpec | None:
        """``branches.<name>.gate``: {sensor: one of the branch's inputs, low: a factor in
        [0, 1], percentile: in (0, 50]}; None (or no key) for no gate."""
        if value is None:
            return None
        before = len(self.problems)
        if not isinstance(value, dict):
            self.add(path, "must be a mapping {sensor: SENSOR, low: FACTOR, percentile: P}, "
                     f"not {value!r}")
            return None
        for key in value:
            if key not in GATE_KEYS:
                self.add(f"{path}.{key}", f"unknown key; valid: {', '.join(GATE_KEYS)}",
                         closest(str(key), list(GATE_KEYS)))
        sensor = value.get("sensor")
        if sensor not in inputs:
            self.add(f"{path}.sensor", f"must be one of the branch's inputs "
                     f"({', '.join(map(str, inputs)) or 'none'}), not {sensor!r}",
                     closest(str(sensor), [str(i) for i in inputs]))
        low = value.get("low", GateSpec.low)
        if isinstance(low, bool) or not isinstance(low, int | float) or not 0 <= low <= 1:
            self.add(f"{path}.low", f"must be a factor from 0 to 1 on the branch's weight "
                     f"(0 leaves the branch out of a gated query), not {low!r}")
        pct = value.get("percentile", GateSpec.percentile)
        if isinstance(pct, bool) or not isinstance(pct, int | float) or not 0 < pct <= 50:
            self.add(f"{path}.percentile", f"must be a number above 0 and at most 50 (the "
                     f"share of database frames, in percent, that would count as degraded), "
                     f"not {pct!r}")
        if len(self.problems) > before:
            return None
        return GateSpec(str(sensor), float(low), float(pct))

    def check_branch_weight(self, path: str, value: Any) -> float:
        """A branch's factor in the final descriptor: a finite number above 0."""
        if isinstance(value, bool) or not isinstance(value, int | float) or not (
            math.isfinite(value) and value > 0
        ):
            self.add(f"{path}.weight", f"must be a number above 0 (1 keeps the branch's unit "
                     f"descriptor as it is), not {value!r}")
            return 1.0
        return float(value)

    def check_descriptor(self, branches: dict[str, Any]) -> tuple[str, ...]:
        parts = self.data.get("descriptor")
        if parts is None:
            return ()
        if isinstance(parts, str):
            parts = [parts]
        if not isinstance(parts, list):
            self.add("descriptor", "must be a list of branch names")
            return ()
        for i, p in enumerate(parts):
            if p not in branches:
                self.add(f"descriptor.{i}", f"'{p}' is not a branch; branches: "
                         f"{', '.join(branches) or 'none'}", closest(str(p), list(branches)))
        return tuple(str(p) for p in parts)

    def check_losses(self) -> tuple[LossSpec, ...]:
        losses = self.data.get("losses")
        if losses is None:
            return ()
        if not isinstance(losses, list):
            self.add("losses", "must be a list of loss configs")
            return ()
        out: list[LossSpec] = []
        for i, loss in enumerate(losses):
            checked = self.check_component(f"losses.{i}", loss, self.reg.losses,
                                           extra=CORE_COMPONENT_KEYS["losses"])
            if checked is not None:
                weight = checked.get(WEIGHT_KEY)
                settings = {k: v for k, v in checked.settings.items() if k != WEIGHT_KEY}
                out.append(LossSpec(Component(checked.name, settings), weight))
        return tuple(out)

    def check_data(self) -> DataSpec:
        data = self.data.get("data")
        if not isinstance(data, dict):
            return DataSpec()
        settings = self.settings("data", DataSettings, skip=DATASET_KEYS)
        train = None
        if data.get("train") is not None:
            train = self.check_component("data.train", data["train"], self.reg.datasets)
        tests: dict[str, Component] = {}
        raw_tests = data.get("test")
        if raw_tests is not None and not isinstance(raw_tests, dict):
            self.add("data.test", "must map split labels to dataset configs")
        elif raw_tests is not None:
            for label, cfg in raw_tests.items():
                checked = self.check_component(f"data.test.{label}", cfg, self.reg.datasets)
                if checked is not None:
                    tests[str(label)] = checked
        return DataSpec(settings or DataSettings(), train, tests)


def parse_recipe(
    recipe: Recipe | Mapping[str, Any], registries: Registries
) -> tuple[RunSpec | None, list[Problem]]:
    """The spec of a resolved recipe (None when it has problems) and every problem."""
    resolved = recipe if isinstance(recipe, Recipe) else recipe_from_dict(recipe)
    builder = SpecBuilder(resolved, registries)
    spec = builder.run()
    return spec, builder.problems


def check_recipe(recipe: Recipe | Mapping[str, Any], registries: Registries) -> list[Problem]:
    """Every problem of a resolved recipe; empty when it is valid."""
    return parse_recipe(recipe, registries)[1]


def problems_error(where: str, problems: Iterable[Problem]) -> RecipeError:
    """One ``RecipeError`` listing every problem."""
    found = list(problems)
    listed = "\n  ".join(str(p) for p in found)
    return RecipeError(f"{where}: {len(found)} problem(s):\n  {listed}")


def build_spec(
    recipe: Recipe | Mapping[str, Any], registries: Registries, where: str | None = None
) -> RunSpec:
    """The spec of a resolved recipe (a ``Recipe`` or a plain mapping); a recipe with
    problems raises one ``RecipeError`` listing them (``where`` names it in the message)."""
    spec, problems = parse_recipe(recipe, registries)
    if spec is None:
        path = recipe.path if isinstance(recipe, Recipe) else None
        raise problems_error(where or (str(path) if path else "recipe"), problems)
    return spec


def load_spec(
    path: str | Path, overrides: Iterable[str], registries: Registries
) -> RunSpec:
    """Read, resolve and check a recipe file: its spec, or one ``RecipeError``."""
    return build_spec(load_recipe(path, overrides), registries, where=str(path))


def check_spec(spec: RunSpec) -> RunSpec:
    """A spec made in code, checked like a recipe (with the registries it carries)."""
    return build_spec(spec.to_mapping(), spec.registries, where="spec")


def with_values(spec: RunSpec, values: Mapping[str, Any]) -> RunSpec:
    """The spec with some key paths set (``{"train.epochs": 20}``), checked again."""
    data = spec.to_mapping()
    for keypath, value in values.items():
        apply_override(data, keypath.split("."), value)
    recipe = Recipe(data=data, path=spec.path, origins=dict(spec.origins))
    return build_spec(recipe, spec.registries, where=str(spec.path or "spec"))
