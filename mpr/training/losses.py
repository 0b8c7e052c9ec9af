"""The recipe's losses, summed: each term is ``weight * weight_factor(epoch) * loss``."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from ..errors import RecipeError, TrainingError
from ..registry import Registries

WEIGHT_KEY = "weight"


@dataclass
class LossTerm:
    """One built loss, its name in logs and its recipe weight."""

    name: str
    module: nn.Module
    weight: float

    def factor(self, epoch: int) -> float:
        schedule = getattr(self.module, "weight_factor", None)
        return self.weight * (float(schedule(epoch)) if callable(schedule) else 1.0)


def build_losses(configs: Sequence[Mapping[str, Any]], registries: Registries) -> list[LossTerm]:
    """Build ``recipe["losses"]``; a name used twice gets ``_2``, ``_3`` ... in the logs."""
    if not configs:
        raise RecipeError("the recipe has no 'losses'; training needs at least one loss")
    terms: list[LossTerm] = []
    seen: dict[str, int] = {}
    for i, cfg in enumerate(configs):
        if not isinstance(cfg, Mapping) or "name" not in cfg:
            raise RecipeError(f"losses[{i}] must be a mapping with a 'name'; got {cfg!r}")
        cfg = dict(cfg)
        weight = cfg.pop(WEIGHT_KEY, 1.0)
        if not isinstance(weight, (int, float)) or isinstance(weight, bool):
            raise RecipeError(f"losses[{i}].weight must be a number; got {weight!r}")
        name = str(cfg["name"])
        seen[name] = seen.get(name, 0) + 1
        label = name if seen[name] == 1 else f"{name}_{seen[name]}"
        terms.append(LossTerm(label, registries.losses.build(cfg), float(weight)))
    return terms


class NonFiniteLoss(TrainingError):
    """A loss term came out NaN or infinite."""


def total_loss(
    terms: Sequence[LossTerm],
    descriptors: Mapping[str, torch.Tensor],
    epoch: int,
    where: str,
) -> tuple[torch.Tensor, dict[str, float]]:
    """The summed loss and each weighted term's value; raises :class:`NonFiniteLoss` naming
    the term (and ``where``: epoch and step) when a term is NaN or infinite."""
    total: torch.Tensor | None = None
    values: dict[str, float] = {}
    for term in terms:
        factor = term.factor(epoch)
        value = term.module(descriptors, epoch) * factor
        if value.ndim != 0:
            raise TrainingError(
                f"loss '{term.name}' returned shape {tuple(value.shape)}; a loss returns a scalar"
            )
        number = float(value.detach())
        if not math.isfinite(number):
            raise NonFiniteLoss(
                f"loss '{term.name}' is {number} at {where}; training stopped (the last good "
                "checkpoint is kept). Lower train.lr, check the data, or try precision: fp32"
            )
        values[term.name] = number
        total = value if total is None else total + value
    assert total is not None
    return total, values
