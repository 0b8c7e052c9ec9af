"""Registers the simworld synthesizer."""

from __future__ import annotations

from mpr import hookimpl


@hookimpl
def mpr_register_components(registries) -> None:  # noqa: ANN001 (pluggy passes the registries)
    from .synthesizer import SimWorldSynthesizer

    registries.synthesizers.register("simworld", SimWorldSynthesizer)
