"""The ``netvlad`` aggregator: NetVLAD "Loupe" with a learned projection and context gating."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from mpr.errors import RecipeError


class ContextGating(nn.Module):
    """Elementwise gate ``x * sigmoid(x G + g)``."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.gating_weights = nn.Parameter(torch.randn(dim, dim) / math.sqrt(dim))
        self.gating_biases = nn.Parameter(torch.randn(dim) / math.sqrt(dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * torch.sigmoid(x @ self.gating_weights + self.gating_biases)


class NetVLAD(nn.Module):
    """Soft-assignment VLAD over the feature map's tokens, projected to ``dim``.

    Input B x C x H x W (tokens taken row-major); output B x ``dim`` (not normalised: the core
    L2-normalises branch descriptors).
    """

    def __init__(
        self, clusters: int = 64, dim: int = 256, gating: bool = True, in_channels: int = 128
    ) -> None:
        """
        Args:
            clusters: number of VLAD clusters K.
            dim: output descriptor size (the learned projection of the K*C VLAD vector).
            gating: apply context gating after the projection.
            in_channels: feature channels C (injected).
        """
        super().__init__()
        if clusters < 1 or dim < 1 or in_channels < 1:
            raise RecipeError(
                f"netvlad: clusters, dim and in_channels must be positive, got {clusters}, "
                f"{dim}, {in_channels}"
            )
        c, k = in_channels, clusters
        scale = 1 / math.sqrt(c)
        self.clusters, self.out_dim = k, dim
        self.cluster_weights = nn.Parameter(torch.randn(c, k) * scale)
        self.cluster_biases = nn.Parameter(torch.randn(k) * scale)
        self.cluster_weights2 = nn.Parameter(torch.randn(1, c, k) * scale)
        self.hidden1_weights = nn.Parameter(torch.randn(k * c, dim) * scale)
        self.context_gating = ContextGating(dim) if gating else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        tokens = x.flatten(2).transpose(1, 2)  # B x N x C
        assign = F.softmax(tokens @ self.cluster_weights + self.cluster_biases, dim=-1)  # B x N x K
        residuals = tokens.transpose(1, 2) @ assign  # B x C x K
        residuals = residuals - assign.sum(dim=1, keepdim=True) * self.cluster_weights2
        vlad = F.normalize(residuals, dim=1).flatten(1)  # feature-major: index c*K + k
        out = F.normalize(vlad, dim=1) @ self.hidden1_weights
        return out if self.context_gating is None else self.context_gating(out)
