"""Registers the Boreas dataset."""

from __future__ import annotations

from typing import Any

from mpr import hookimpl


@hookimpl
def mpr_register_components(registries: Any) -> None:
    from .dataset import Boreas

    registries.datasets.register("boreas", Boreas)
