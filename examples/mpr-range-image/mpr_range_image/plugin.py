"""Entry point of the plugin: registers its components with mpr."""

from __future__ import annotations

from mpr import hookimpl


@hookimpl
def mpr_register_components(registries) -> None:  # noqa: ANN001 (pluggy passes a scoped view)
    from .range_image import RangeImage

    registries.representations.register("range_image", RangeImage)
