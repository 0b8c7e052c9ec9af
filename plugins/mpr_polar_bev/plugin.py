"""Registers the polar and Cartesian BEV representations."""

from __future__ import annotations

from mpr import hookimpl


@hookimpl
def mpr_register_components(registries) -> None:  # type: ignore[no-untyped-def]
    from .cartesian import CartesianBEV
    from .polar import PolarBEV

    registries.representations.register("polar_bev", PolarBEV)
    registries.representations.register("cartesian_bev", CartesianBEV)
