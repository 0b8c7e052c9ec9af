"""Registers the ``netvlad`` and ``gem`` aggregators."""

from __future__ import annotations

from mpr import hookimpl


@hookimpl
def mpr_register_components(registries) -> None:  # type: ignore[no-untyped-def]
    from .gem import GeM
    from .netvlad import NetVLAD

    registries.aggregators.register("netvlad", NetVLAD)
    registries.aggregators.register("gem", GeM)
