"""Registers the Oxford Radar RobotCar dataset."""

from __future__ import annotations

from typing import Any

from mpr import hookimpl


@hookimpl
def mpr_register_components(registries: Any) -> None:
    from .dataset import OxfordRadarRobotCar

    registries.datasets.register("oxford", OxfordRadarRobotCar)
