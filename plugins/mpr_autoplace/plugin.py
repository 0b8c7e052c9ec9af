"""Registers AutoPlace's ``static_radar_bev`` and ``rcs_histogram`` representations and the
``autoplace_rcs`` retriever (RCS histogram re-ranking)."""

from __future__ import annotations

from mpr import ScopedRegistries, hookimpl


@hookimpl
def mpr_register_components(registries: ScopedRegistries) -> None:
    from .rcs import RCSHistogram, RCSReRankRetriever
    from .static_bev import StaticRadarBEV

    registries.representations.register("static_radar_bev", StaticRadarBEV)
    registries.representations.register("rcs_histogram", RCSHistogram)
    registries.retrievers.register("autoplace_rcs", RCSReRankRetriever)
