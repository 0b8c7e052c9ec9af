"""Small neural-network building blocks shared by plugins."""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["LearnedPositionalEmbedding2d"]


class LearnedPositionalEmbedding2d(nn.Module):
    """Adds a learned embedding per row and per column of a fixed grid to a feature map.

    The embedding map has ``channels`` channels: the column embedding in the first half and the
    row embedding in the second half (the layout of the LRFusionPR reference). The parameters
    are ``row_embed.weight`` (rows x channels/2) and ``col_embed.weight`` (cols x channels/2);
    converted checkpoints rely on these names.
    """

    def __init__(self, channels: int, rows: int, cols: int) -> None:
        super().__init__()
        if channels % 2:
            raise ValueError(f"positional embeddings need an even channel count, got {channels}")
        self.rows, self.cols = rows, cols
        self.row_embed = nn.Embedding(rows, channels // 2)
        self.col_embed = nn.Embedding(cols, channels // 2)

    def embedding(self) -> torch.Tensor:
        """The C x rows x cols embedding map."""
        h, w = self.rows, self.cols
        col = self.col_embed.weight.t()[:, None, :].expand(-1, h, w)
        row = self.row_embed.weight.t()[:, :, None].expand(-1, h, w)
        return torch.cat([col, row], dim=0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if tuple(x.shape[-2:]) != (self.rows, self.cols):
            raise ValueError(
                f"feature map is {tuple(x.shape[-2:])} but the positional embedding was built "
                f"for {(self.rows, self.cols)}"
            )
        return x + self.embedding().to(x.dtype)
