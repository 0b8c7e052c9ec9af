"""Registers the ``lazy_triplet`` and ``structure_aware`` losses."""

from __future__ import annotations

from mpr import hookimpl


@hookimpl
def mpr_register_components(registries) -> None:  # type: ignore[no-untyped-def]
    from .structure_aware import StructureAwareLoss
    from .triplet import LazyTripletLoss

    registries.losses.register("lazy_triplet", LazyTripletLoss)
    registries.losses.register("structure_aware", StructureAwareLoss)
