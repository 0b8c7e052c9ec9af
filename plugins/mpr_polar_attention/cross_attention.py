"""The ``polar_cross_attention`` fuser of LRFusionPR."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import torch
from torch import nn

from mpr.errors import RecipeError
from mpr.nn import AZIMUTH_PADDINGS, LearnedPositionalEmbedding2d, conv2d

from .grid import check_pair, shared_grid


def _tokens(x: torch.Tensor) -> torch.Tensor:
    """B x C x H x W -> B x (H*W) x C, row-major."""
    return x.flatten(2).transpose(1, 2)


class PolarCrossAttention(nn.Module):
    """Bidirectional LiDAR-radar cross-attention on a shared polar grid.

    Inputs ``[lidar, radar]`` (B x C_l x H x W, B x C_r x H x W). A 3x3 convolution (no bias)
    aligns the LiDAR channels to ``dim``; radar queries attend to the aligned LiDAR tokens and
    LiDAR queries attend to the radar tokens; each output is LayerNorm'ed and the two are
    summed into the enhanced radar feature, which is concatenated after the LiDAR tokens.
    Output: B x (C_l + dim) x H x W.
    """

    def __init__(
        self,
        dim: int = 128,
        heads: int = 8,
        ffn_dim: int = 0,
        dropout: float = 0.0,
        positional_embedding: bool = False,
        azimuth_padding: Literal["zeros", "circular"] = "zeros",
        residual: bool = False,
        in_channels: Sequence[int] = (512, 128),
        in_shapes: Sequence[Sequence[int]] | None = None,
    ) -> None:
        """
        Args:
            dim: attention width; the radar channels are projected (1x1, no bias) only when
                they differ from it (the reference: dim = radar channels = 128).
            heads: attention heads (dim must be divisible by it).
            ffn_dim: hidden width of a feed-forward block (residual + LayerNorm) after the
                sum; 0 = none, as in the reference code (the paper names 1024).
            dropout: attention dropout.
            positional_embedding: add learned row/column embeddings to both inputs first. Off
                by default: LRFusionPR adds them in the encoders (``resnet``
                ``positional_embedding: true``), so that the radar-only branch sees the radar
                embedding too, as in the reference forward. With circular azimuth padding
                the embeddings cover range rows only.
            azimuth_padding: "zeros" (the reference) or "circular": the 3x3 alignment
                convolution pads the azimuth (column) axis across the seam. Attention itself
                is blind to token order, so with circular padding here and in the encoders a
                column shift of the inputs shifts the output by the same columns.
            residual: add the (projected) radar tokens to the enhanced radar feature, so that
                it keeps each radar cell's own content in place; off in the reference, whose
                enhanced feature holds only attention outputs.
            in_channels: channels of [lidar, radar] (injected).
            in_shapes: (C, H, W) of [lidar, radar] (injected; sizes the embeddings).
        """
        super().__init__()
        grid = shared_grid("polar_cross_attention", in_channels, in_shapes)
        if dim < 1 or heads < 1 or dim % heads:
            raise RecipeError(
                f"polar_cross_attention: dim ({dim}) must be a positive multiple of heads ({heads})"
            )
        if ffn_dim < 0:
            raise RecipeError(f"polar_cross_attention: ffn_dim must be >= 0, got {ffn_dim}")
        if azimuth_padding not in AZIMUTH_PADDINGS:
            raise RecipeError(
                "polar_cross_attention: azimuth_padding must be one of "
                f"{', '.join(AZIMUTH_PADDINGS)}, got {azimuth_padding!r}"
            )
        c_lidar, c_radar = (int(c) for c in in_channels)
        self.dim = dim
        self.residual = bool(residual)
        self.out_channels = c_lidar + dim
        self.position_lidar: LearnedPositionalEmbedding2d | None = None
        self.position_radar: LearnedPositionalEmbedding2d | None = None
        if positional_embedding:
            if grid is None:
                raise RecipeError(
                    "polar_cross_attention: positional_embedding needs in_shapes (injected by "
                    "mpr.model.build_model)"
                )
            columns = azimuth_padding == "zeros"
            self.position_lidar = LearnedPositionalEmbedding2d(c_lidar, *grid, columns=columns)
            self.position_radar = LearnedPositionalEmbedding2d(c_radar, *grid, columns=columns)
        self.align = conv2d(c_lidar, dim, 3, 1, 1, bias=False, azimuth_padding=azimuth_padding)
        self.project_radar: nn.Conv2d | None = None
        if c_radar != dim:
            self.project_radar = nn.Conv2d(c_radar, dim, 1, bias=False)
        self.radar_queries = nn.MultiheadAttention(dim, heads, dropout=dropout, batch_first=True)
        self.lidar_queries = nn.MultiheadAttention(dim, heads, dropout=dropout, batch_first=True)
        self.radar_norm = nn.LayerNorm(dim)
        self.lidar_norm = nn.LayerNorm(dim)
        self.ffn: nn.Sequential | None = None
        self.ffn_norm: nn.LayerNorm | None = None
        if ffn_dim:
            self.ffn = nn.Sequential(
                nn.Linear(dim, ffn_dim), nn.ReLU(inplace=True), nn.Linear(ffn_dim, dim)
            )
            self.ffn_norm = nn.LayerNorm(dim)

    def forward(self, features: Sequence[torch.Tensor]) -> torch.Tensor:
        lidar, radar = check_pair("polar_cross_attention", features)
        if self.position_lidar is not None and self.position_radar is not None:
            lidar, radar = self.position_lidar(lidar), self.position_radar(radar)
        b, _, h, w = lidar.shape
        aligned = _tokens(self.align(lidar))
        if self.project_radar is not None:
            radar = self.project_radar(radar)
        radar_t = _tokens(radar)
        # need_weights=True takes the explicit (non-fused) attention path of the reference
        from_lidar = self.radar_queries(radar_t, aligned, aligned)[0]
        from_radar = self.lidar_queries(aligned, radar_t, radar_t)[0]
        enhanced = self.radar_norm(from_lidar) + self.lidar_norm(from_radar)
        if self.residual:
            enhanced = enhanced + radar_t
        if self.ffn is not None and self.ffn_norm is not None:
            enhanced = self.ffn_norm(enhanced + self.ffn(enhanced))
        fused = torch.cat([_tokens(lidar), enhanced], dim=-1)
        return fused.transpose(1, 2).reshape(b, self.out_channels, h, w)
