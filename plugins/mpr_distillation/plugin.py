"""Registers the ``lazy_triplet``, ``triplet`` and ``structure_aware`` losses."""

from __future__ import annotations

from mpr import ScopedRegistries, hookimpl


@hookimpl
def mpr_register_components(registries: ScopedRegistries) -> None:
    from .structure_aware import StructureAwareLoss
    from .triplet import LazyTripletLoss, TripletLoss

    registries.losses.register("lazy_triplet", LazyTripletLoss)
    registries.losses.register("triplet", TripletLoss)
    registries.losses.register("structure_aware", StructureAwareLoss)
