"""Registers the ``mulran`` dataset."""

from __future__ import annotations

from mpr import hookimpl


@hookimpl
def mpr_register_components(registries) -> None:  # type: ignore[no-untyped-def]
    from .dataset import MulRanDataset

    registries.datasets.register("mulran", MulRanDataset)
