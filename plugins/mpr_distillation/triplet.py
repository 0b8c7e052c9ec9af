"""The triplet losses on squared L2 distances: ``lazy_triplet`` (hardest negative, the
reference's) and ``triplet`` (the hinge averaged over every negative, as the NetVLAD authors
sum it).

Why both: with the hardest of k mined negatives, a collapsed model (every descriptor equal)
scores exactly the margin, which is lower than any model whose hardest negative is closer
than its positive; on a town with many look-alike places that makes collapse a minimum. The
averaged hinge scores a collapsed model the margin too, but a model that keeps most negatives
beyond the margin far less, so it pulls away from collapse.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Literal

import torch
from torch import nn

from mpr.errors import RecipeError
from mpr.refs import OutputRef

from .tuples import tuple_descriptors

Reduction = Literal["max", "mean"]
REDUCTIONS: tuple[str, ...] = ("max", "mean")


class LazyTripletLoss(nn.Module):
    """``reduce_i [margin + |q - p|^2 - |q - n_i|^2]_+`` per tuple, averaged over the batch;
    ``reduce`` is the max over the negatives (``reduction: max``) or their mean (``mean``)."""

    name = "lazy_triplet"
    default_reduction: Reduction = "max"

    def __init__(
        self,
        margin: float = 0.5,
        on: OutputRef = "descriptor",
        reduction: Reduction | None = None,
    ) -> None:
        """
        Args:
            margin: hinge margin alpha on squared L2 distances.
            on: which descriptor the loss is computed on (a branch name or "descriptor").
            reduction: over the negatives of a tuple: "max" (the hardest one) or "mean".
        """
        super().__init__()
        if margin < 0:
            raise RecipeError(f"{self.name}: margin must be >= 0, got {margin}")
        reduction = reduction or self.default_reduction
        if reduction not in REDUCTIONS:
            raise RecipeError(
                f"{self.name}: reduction must be one of {', '.join(REDUCTIONS)}, got {reduction!r}"
            )
        self.margin, self.on, self.reduction = margin, on, reduction

    def forward(self, descriptors: Mapping[str, torch.Tensor], epoch: int = 1) -> torch.Tensor:
        d = tuple_descriptors(descriptors, self.on, self.name)
        query = d[:, :1]
        positive = (d[:, 1] - d[:, 0]).pow(2).sum(-1)  # B
        negatives = (d[:, 2:] - query).pow(2).sum(-1)  # B x k
        hinge = (self.margin + positive[:, None] - negatives).clamp(min=0.0)
        per_tuple = hinge.max(dim=1).values if self.reduction == "max" else hinge.mean(dim=1)
        return per_tuple.mean()


class TripletLoss(LazyTripletLoss):
    """``mean_i [margin + |q - p|^2 - |q - n_i|^2]_+`` per tuple (``reduction: mean``)."""

    name = "triplet"
    default_reduction: Reduction = "mean"
