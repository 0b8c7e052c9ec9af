"""Discovery of plugins through the ``mpr`` entry-point group, with pluggy."""

from __future__ import annotations

import os
import traceback
from dataclasses import dataclass, field
from importlib import metadata
from typing import Any

import pluggy

from . import hooks
from .registry import Registries

DISABLE_ENV = "MPR_DISABLE_PLUGINS"


@dataclass
class PluginInfo:
    """A loaded plugin and what it registered."""

    name: str
    distribution: str
    version: str
    components: dict[str, list[str]] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "distribution": self.distribution,
            "version": self.version,
            "components": self.components,
        }


@dataclass
class PluginError:
    """A plugin that failed to import or to register."""

    name: str
    distribution: str
    error: str
    detail: str = ""

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "distribution": self.distribution, "error": self.error}


def _plugin_error(name: str, dist: str, exc: BaseException) -> PluginError:
    return PluginError(name, dist, f"{type(exc).__name__}: {exc}", traceback.format_exc())


def disabled_from_env() -> set[str]:
    raw = os.environ.get(DISABLE_ENV, "")
    return {p.strip() for p in raw.split(",") if p.strip()}


class PluginSystem:
    """Loads every plugin of the entry-point group and fills the registries."""

    def __init__(
        self,
        disabled: set[str] | None = None,
        entry_points: list[metadata.EntryPoint] | None = None,
    ) -> None:
        self.disabled = disabled_from_env() if disabled is None else set(disabled)
        self.manager = pluggy.PluginManager(hooks.PROJECT)
        self.manager.add_hookspecs(hooks)
        self.registries = Registries()
        self.plugins: list[PluginInfo] = []
        self.errors: list[PluginError] = []
        self._load(entry_points)

    def _load(self, entry_points: list[metadata.EntryPoint] | None) -> None:
        eps = entry_points
        if eps is None:
            eps = list(metadata.entry_points(group=hooks.ENTRY_POINT_GROUP))
        seen: set[str] = set()
        for ep in sorted(eps, key=lambda e: e.name):
            if ep.name in seen:
                continue
            seen.add(ep.name)
            dist = ep.dist.metadata["Name"] if ep.dist is not None else "<unknown>"
            version = ep.dist.version if ep.dist is not None else "<unknown>"
            if ep.name in self.disabled:
                continue
            try:
                module = ep.load()
                self.manager.register(module, name=ep.name)
            except Exception as exc:  # a broken plugin must not stop the others
                self.errors.append(_plugin_error(ep.name, dist, exc))
                continue
            impls = [
                i
                for i in self.manager.hook.mpr_register_components.get_hookimpls()
                if i.plugin_name == ep.name
            ]
            try:
                for impl in impls:
                    impl.function(registries=self.registries.scoped(ep.name))
            except Exception as exc:
                self.errors.append(_plugin_error(ep.name, dist, exc))
            self.plugins.append(
                PluginInfo(ep.name, dist, version, self.registries.components_of(ep.name))
            )

    def report(self) -> dict[str, Any]:
        """The ``mpr plugins --json`` document."""
        return {
            "plugins": [p.as_dict() for p in self.plugins],
            "errors": [e.as_dict() for e in self.errors],
        }


_SYSTEM: PluginSystem | None = None


def get_plugin_system(disabled: set[str] | None = None, reload: bool = False) -> PluginSystem:
    """The process-wide plugin system (loaded once; ``reload`` or new ``disabled`` rebuilds)."""
    global _SYSTEM
    if (
        _SYSTEM is None
        or reload
        or (disabled is not None and set(disabled) != _SYSTEM.disabled)
    ):
        _SYSTEM = PluginSystem(disabled)
    return _SYSTEM


def get_registries() -> Registries:
    """The registries filled by every enabled plugin."""
    return get_plugin_system().registries
