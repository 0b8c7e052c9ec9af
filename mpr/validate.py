"""``mpr recipe check``: validate a resolved recipe without building tensors.

Every problem is collected (not only the first) with its key path, the file that set it,
what would be valid and the closest valid name.
"""

from __future__ import annotations

import dataclasses
import inspect
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from .recipe import Recipe
from .registry import Registries, Registry, Setting, closest
from .settings import DataSettings, EvalSettings, TrackingSettings, TrainSettings

TOP_LEVEL = {
    "name": str,
    "description": str,
    "seed": int,
    "device": str,
    "precision": str,
    "sensors": dict,
    "branches": dict,
    "descriptor": list,
    "losses": list,
    "data": dict,
    "train": dict,
    "eval": dict,
    "tracking": dict,
}
CHOICES = {"device": ("auto", "cpu", "cuda"), "precision": ("fp32", "bf16")}
SENSOR_KEYS = ("source", "representation", "encoder")
BRANCH_KEYS = ("inputs", "fuser", "aggregator")
#: Constructor arguments the core supplies itself (never required from a recipe).
INJECTED = {"in_channels", "input_shape", "in_shapes", "in_shape"}
#: Keys of a component config the core consumes before building it.
CORE_COMPONENT_KEYS = {"losses": {"weight": float}}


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
    if annotation is inspect.Parameter.empty:
        return "any"
    if isinstance(annotation, type) and not typing.get_args(annotation):
        return annotation.__name__
    return str(annotation).replace("typing.", "").replace("NoneType", "None")


class RecipeChecker:
    """Collects every problem of one recipe."""

    def __init__(self, recipe: Recipe, registries: Registries) -> None:
        self.recipe = recipe
        self.data = recipe.data
        self.reg = registries
        self.problems: list[Problem] = []

    def add(self, path: str, message: str, suggestion: str | None = None) -> None:
        self.problems.append(Problem(path, message, self.recipe.origin(path), suggestion))

    # -- generic pieces ---------------------------------------------------------------
    def check_component(
        self, path: str, config: Any, registry: Registry[Any], extra: Mapping[str, Any] = ()
    ) -> None:
        """A ``{name: ..., **settings}`` mapping against its registry."""
        kind = registry.kind[:-1]
        if isinstance(config, str):
            config = {"name": config}
        if not isinstance(config, dict):
            self.add(path, f"must be a mapping with a 'name' key (a {kind}); got {config!r}")
            return
        name = config.get("name")
        if name is None:
            self.add(f"{path}.name", f"missing: the {kind} to use; valid: {registry.list()}")
            return
        if not isinstance(name, str) or name not in registry:
            valid = ", ".join(registry.list()) or "none registered"
            self.add(
                f"{path}.name",
                f"unknown {kind} '{name}'; valid: {valid}",
                closest(str(name), registry.list()),
            )
            return
        settings: dict[str, Setting] = registry.entry(name).settings()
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
        for key, setting in settings.items():
            if setting.required and key not in config and key not in INJECTED:
                self.add(f"{path}.{key}", f"required setting of {kind} '{name}' is missing")

    def check_dataclass(self, path: str, values: Any, cls: type, skip: Sequence[str] = ()) -> None:
        if values is None:
            return
        if not isinstance(values, dict):
            self.add(path, f"must be a mapping; got {type(values).__name__}")
            return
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

    # -- sections ---------------------------------------------------------------------
    def run(self) -> list[Problem]:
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
        sensors = self.data.get("sensors")
        branches = self.data.get("branches")
        if not isinstance(sensors, dict) or not sensors:
            self.add("sensors", "a recipe needs at least one sensor")
            sensors = {}
        if not isinstance(branches, dict) or not branches:
            self.add("branches", "a recipe needs at least one branch")
            branches = {}
        self.check_sensors(sensors)
        self.check_branches(branches, sensors)
        self.check_descriptor(branches)
        self.check_losses(branches)
        self.check_data()
        self.check_dataclass("train", self.data.get("train"), TrainSettings)
        self.check_dataclass("eval", self.data.get("eval"), EvalSettings)
        self.check_dataclass("tracking", self.data.get("tracking"), TrackingSettings)
        augs = (self.data.get("eval") or {}).get("query_augmentations") or []
        if isinstance(augs, list):
            for i, aug in enumerate(augs):
                self.check_component(f"eval.query_augmentations.{i}", aug, self.reg.augmentations)
        return self.problems

    def check_sensors(self, sensors: dict[str, Any]) -> None:
        for name, sensor in sensors.items():
            path = f"sensors.{name}"
            if not isinstance(sensor, dict):
                self.add(path, "must be a mapping with 'representation' and 'encoder'")
                continue
            for key in sensor:
                if key not in SENSOR_KEYS:
                    self.add(f"{path}.{key}", f"unknown key; valid: {', '.join(SENSOR_KEYS)}",
                             closest(key, list(SENSOR_KEYS)))
            if "source" in sensor and not isinstance(sensor["source"], str):
                self.add(f"{path}.source",
                         f"expected the dataset's sensor name, got {sensor['source']!r}")
            for key, registry in (("representation", self.reg.representations),
                                  ("encoder", self.reg.encoders)):
                if key not in sensor:
                    self.add(f"{path}.{key}", f"missing; valid {registry.kind}: {registry.list()}")
                else:
                    self.check_component(f"{path}.{key}", sensor[key], registry)

    def check_branches(self, branches: dict[str, Any], sensors: dict[str, Any]) -> None:
        for name, branch in branches.items():
            path = f"branches.{name}"
            if not isinstance(branch, dict):
                self.add(path, "must be a mapping with 'inputs' and 'aggregator'")
                continue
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
            if branch.get("fuser") and len(inputs) > 1:
                self.check_component(f"{path}.fuser", branch["fuser"], self.reg.fusers)
            if "aggregator" not in branch:
                self.add(f"{path}.aggregator", f"missing; valid: {self.reg.aggregators.list()}")
            else:
                self.check_component(f"{path}.aggregator", branch["aggregator"],
                                     self.reg.aggregators)

    def check_descriptor(self, branches: dict[str, Any]) -> None:
        parts = self.data.get("descriptor")
        if parts is None:
            return
        if isinstance(parts, str):
            parts = [parts]
        if not isinstance(parts, list):
            self.add("descriptor", "must be a list of branch names")
            return
        for i, p in enumerate(parts):
            if p not in branches:
                self.add(f"descriptor.{i}", f"'{p}' is not a branch; branches: "
                         f"{', '.join(branches) or 'none'}", closest(str(p), list(branches)))

    def check_losses(self, branches: dict[str, Any]) -> None:
        losses = self.data.get("losses")
        if losses is None:
            return
        if not isinstance(losses, list):
            self.add("losses", "must be a list of loss configs")
            return
        for i, loss in enumerate(losses):
            self.check_component(f"losses.{i}", loss, self.reg.losses,
                                 extra=CORE_COMPONENT_KEYS["losses"])
            if isinstance(loss, dict):
                for key in ("on", "teacher", "student"):
                    ref = loss.get(key)
                    if isinstance(ref, str) and ref != "descriptor" and ref not in branches:
                        self.add(f"losses.{i}.{key}", f"'{ref}' is not a branch or 'descriptor'",
                                 closest(ref, [*branches, "descriptor"]))

    def check_data(self) -> None:
        data = self.data.get("data")
        if data is None:
            return
        if not isinstance(data, dict):
            return
        self.check_dataclass("data", data, DataSettings, skip=("train", "test"))
        train = data.get("train")
        if train is not None:
            self.check_component("data.train", train, self.reg.datasets)
        tests = data.get("test")
        if tests is None:
            return
        if not isinstance(tests, dict):
            self.add("data.test", "must map split labels to dataset configs")
            return
        for label, cfg in tests.items():
            self.check_component(f"data.test.{label}", cfg, self.reg.datasets)


def check_recipe(recipe: Recipe, registries: Registries | None = None) -> list[Problem]:
    """Every problem of a resolved recipe; empty when it is valid."""
    if registries is None:
        from .plugins import get_registries

        registries = get_registries()
    return RecipeChecker(recipe, registries).run()
