"""One registry per component kind: register, get, list, build from a config mapping."""

from __future__ import annotations

import difflib
import fnmatch
import inspect
import typing
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from .errors import RegistryError

T = TypeVar("T")

KINDS: tuple[str, ...] = (
    "representations",
    "encoders",
    "fusers",
    "aggregators",
    "losses",
    "datasets",
    "augmentations",
    "synthesizers",
    "converters",
)

_MISSING = inspect.Parameter.empty


@dataclass(frozen=True)
class Setting:
    """One constructor keyword argument of a component."""

    name: str
    annotation: Any
    default: Any = _MISSING

    @property
    def required(self) -> bool:
        return self.default is _MISSING

    def type_name(self) -> str:
        ann = self.annotation
        if ann is _MISSING:
            return "any"
        return getattr(ann, "__name__", None) or str(ann).replace("typing.", "")


@dataclass(frozen=True)
class Entry(Generic[T]):
    """A registered component."""

    name: str
    obj: Callable[..., T]
    plugin: str

    def settings(self) -> dict[str, Setting]:
        return component_settings(self.obj)


def component_settings(obj: Callable[..., Any]) -> dict[str, Setting]:
    """The settings of a component: its constructor's keyword arguments."""
    target = obj.__init__ if inspect.isclass(obj) else obj
    try:
        hints = typing.get_type_hints(target)
    except Exception:  # unresolvable forward references: fall back to raw annotations
        hints = getattr(target, "__annotations__", {})
    params = inspect.signature(obj).parameters
    out: dict[str, Setting] = {}
    for p in params.values():
        if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD) or p.name == "self":
            continue
        out[p.name] = Setting(p.name, hints.get(p.name, _MISSING), p.default)
    return out


def closest(name: object, candidates: list[str] | tuple[str, ...]) -> str | None:
    """The closest candidate to a misspelt name, if any is close."""
    found = difflib.get_close_matches(str(name), [str(c) for c in candidates], n=1, cutoff=0.5)
    return found[0] if found else None


def did_you_mean(name: str, candidates: list[str] | tuple[str, ...]) -> str:
    best = closest(name, candidates)
    return f" (did you mean {best}?)" if best else ""


class Registry(Generic[T]):
    """Components of one kind, by name."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._entries: dict[str, Entry[T]] = {}

    def register(
        self,
        name: str,
        obj: Callable[..., T] | None = None,
        *,
        plugin: str = "<unknown>",
    ) -> Any:
        """Register ``obj`` under ``name``; without ``obj`` returns a decorator."""
        if obj is None:

            def decorator(target: Callable[..., T]) -> Callable[..., T]:
                self.register(name, target, plugin=plugin)
                return target

            return decorator
        if not isinstance(name, str) or not name:
            raise RegistryError(f"{self.kind}: component names must be non-empty strings")
        if name in self._entries:
            other = self._entries[name].plugin
            raise RegistryError(
                f"{self.kind} '{name}' is registered twice: by plugin '{other}' and by "
                f"plugin '{plugin}'"
            )
        self._entries[name] = Entry(name, obj, plugin)
        return obj

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(sorted(self._entries))

    def __len__(self) -> int:
        return len(self._entries)

    def entry(self, name: str) -> Entry[T]:
        try:
            return self._entries[name]
        except KeyError:
            valid = ", ".join(sorted(self._entries)) or "none registered"
            raise RegistryError(
                f"unknown {self.kind[:-1]} '{name}'{did_you_mean(name, list(self._entries))}; "
                f"valid: {valid}"
            ) from None

    def get(self, name: str) -> Callable[..., T]:
        """The registered class or factory."""
        return self.entry(name).obj

    def list(self, pattern: str = "*") -> list[str]:
        """Registered names matching a shell-style wildcard, sorted."""
        return sorted(n for n in self._entries if fnmatch.fnmatchcase(n, pattern))

    def by_plugin(self, plugin: str) -> list[str]:
        return sorted(n for n, e in self._entries.items() if e.plugin == plugin)

    def build(self, config: Mapping[str, Any] | str, **injected: Any) -> T:
        """Instantiate from ``{"name": ..., **settings}``.

        ``injected`` values (e.g. ``in_channels``) are passed only where the constructor
        accepts them and the config does not set them.
        """
        if isinstance(config, str):
            config = {"name": config}
        if "name" not in config:
            raise RegistryError(f"{self.kind}: a component config needs a 'name' key")
        entry = self.entry(str(config["name"]))
        settings = entry.settings()
        kwargs = {k: v for k, v in config.items() if k != "name"}
        unknown = [k for k in kwargs if k not in settings]
        if unknown:
            k = unknown[0]
            raise RegistryError(
                f"{self.kind[:-1]} '{entry.name}' has no setting '{k}'"
                f"{did_you_mean(k, list(settings))}; valid: {', '.join(settings) or 'none'}"
            )
        for key, value in injected.items():
            if key in settings and key not in kwargs:
                kwargs[key] = value
        return entry.obj(**kwargs)


class Registries:
    """The registries of every kind; a plugin registers through a scoped view of them."""

    def __init__(self, kinds: tuple[str, ...] = KINDS) -> None:
        self._registries: dict[str, Registry[Any]] = {k: Registry(k) for k in kinds}

    def __getattr__(self, kind: str) -> Registry[Any]:
        try:
            return self.__dict__["_registries"][kind]
        except KeyError:
            raise AttributeError(
                f"no component kind '{kind}'{did_you_mean(kind, KINDS)}; valid: {', '.join(KINDS)}"
            ) from None

    def kind(self, kind: str) -> Registry[Any]:
        return getattr(self, kind)

    @property
    def kinds(self) -> tuple[str, ...]:
        return tuple(self._registries)

    def scoped(self, plugin: str) -> ScopedRegistries:
        return ScopedRegistries(self, plugin)

    def components_of(self, plugin: str) -> dict[str, list[str]]:
        """Kind -> names registered by ``plugin`` (kinds with none left out)."""
        out = {k: r.by_plugin(plugin) for k, r in self._registries.items()}
        return {k: v for k, v in out.items() if v}


class _ScopedRegistry:
    def __init__(self, registry: Registry[Any], plugin: str) -> None:
        self._registry = registry
        self._plugin = plugin

    def register(self, name: str, obj: Callable[..., Any] | None = None) -> Any:
        return self._registry.register(name, obj, plugin=self._plugin)

    def __getattr__(self, attr: str) -> Any:
        return getattr(self._registry, attr)


class ScopedRegistries:
    """What a plugin's hook receives: registrations are attributed to that plugin."""

    def __init__(self, registries: Registries, plugin: str) -> None:
        self._registries = registries
        self.plugin = plugin

    def __getattr__(self, kind: str) -> _ScopedRegistry:
        return _ScopedRegistry(getattr(self._registries, kind), self.plugin)
