"""Registers the ``lrfusionpr`` checkpoint converter."""

from __future__ import annotations

from mpr import hookimpl


@hookimpl
def mpr_register_components(registries) -> None:  # type: ignore[no-untyped-def]
    from .converter import LRFusionPRConverter

    registries.converters.register("lrfusionpr", LRFusionPRConverter)
