"""mpr: a plugin-based framework for multimodal place recognition."""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from .api import PlaceDatabase, PlaceModel, load
    from .hooks import hookimpl
    from .plugins import get_plugin_system, get_registries
    from .registry import Range, ScopedRegistries

    __version__: str

__all__ = [
    "PlaceDatabase",
    "PlaceModel",
    "Range",
    "ScopedRegistries",
    "__version__",
    "get_plugin_system",
    "get_registries",
    "hookimpl",
    "load",
]

#: The public names and the module of each, imported on first use so ``import mpr`` stays
#: cheap (the ``mpr`` command's launcher handles Ctrl-C only once ``mpr`` is imported).
_LAZY = {
    "PlaceDatabase": "api",
    "PlaceModel": "api",
    "load": "api",
    "hookimpl": "hooks",
    "get_plugin_system": "plugins",
    "get_registries": "plugins",
    "Range": "registry",
    "ScopedRegistries": "registry",
}


def _version() -> str:
    from importlib import metadata

    try:
        return metadata.version("mpr")
    except metadata.PackageNotFoundError:  # running from a source tree without install
        return "0.0.0"


def __getattr__(name: str) -> Any:
    if name == "__version__":
        value: Any = _version()
    elif name in _LAZY:
        value = getattr(import_module(f".{_LAZY[name]}", __name__), name)
    else:
        raise AttributeError(f"module 'mpr' has no attribute '{name}'")
    globals()[name] = value
    return value
