"""Registers the ``resnet`` encoder."""

from __future__ import annotations

from mpr import hookimpl


@hookimpl
def mpr_register_components(registries) -> None:  # type: ignore[no-untyped-def]
    from .encoder import ResNetEncoder

    registries.encoders.register("resnet", ResNetEncoder)
