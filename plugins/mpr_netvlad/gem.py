"""The ``gem`` aggregator: generalised-mean pooling, optionally projected."""

from __future__ import annotations

import torch
from torch import nn

from mpr.errors import RecipeError


class GeM(nn.Module):
    """``(mean over tokens of clamp(x, eps)^p)^(1/p)`` per channel, then an optional linear map.

    Input B x C x H x W; output B x C (or B x ``dim``).
    """

    def __init__(
        self,
        p: float = 3.0,
        learn_p: bool = True,
        eps: float = 1e-6,
        dim: int = 0,
        in_channels: int = 128,
    ) -> None:
        """
        Args:
            p: pooling exponent (1 = average pooling, large = max pooling).
            learn_p: make p a trained parameter.
            eps: lower clamp of the features (GeM needs positive inputs).
            dim: size of a linear projection after pooling; 0 = none (out_dim = in_channels).
            in_channels: feature channels C (injected).
        """
        super().__init__()
        if p <= 0 or eps <= 0 or dim < 0:
            raise RecipeError(f"gem: p and eps must be > 0 and dim >= 0, got {p}, {eps}, {dim}")
        self.eps = eps
        self.p = nn.Parameter(torch.tensor(float(p)), requires_grad=learn_p)
        self.projection = nn.Linear(in_channels, dim) if dim else None
        self.out_dim = dim or in_channels

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        pooled = x.clamp(min=self.eps).pow(self.p).mean(dim=(-2, -1)).pow(1.0 / self.p)
        return pooled if self.projection is None else self.projection(pooled)
