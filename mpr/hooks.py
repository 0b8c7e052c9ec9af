"""Hook specifications: the one module that says what a plugin may implement."""

from __future__ import annotations

from typing import Any

import pluggy

PROJECT = "mpr"
ENTRY_POINT_GROUP = "mpr"

hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


@hookspec
def mpr_register_components(registries: Any) -> None:
    """Register the plugin's components: ``registries.<kind>.register(name, obj)``.

    ``registries`` is scoped to the calling plugin, so duplicate names are reported with both
    plugins' names.
    """
