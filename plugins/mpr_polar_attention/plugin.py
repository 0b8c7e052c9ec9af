"""Registers the ``polar_cross_attention`` and ``concat`` fusers."""

from __future__ import annotations

from mpr import hookimpl


@hookimpl
def mpr_register_components(registries) -> None:  # type: ignore[no-untyped-def]
    from .concat import ConcatFuser
    from .cross_attention import PolarCrossAttention

    registries.fusers.register("polar_cross_attention", PolarCrossAttention)
    registries.fusers.register("concat", ConcatFuser)
