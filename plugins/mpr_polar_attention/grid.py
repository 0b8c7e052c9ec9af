"""Checks shared by the fusers: two inputs on one feature grid."""

from __future__ import annotations

from collections.abc import Sequence

import torch

from mpr.errors import RecipeError


def shared_grid(
    fuser: str, in_channels: Sequence[int], in_shapes: Sequence[Sequence[int]] | None
) -> tuple[int, int] | None:
    """The (H, W) grid both inputs share, or None when the shapes are not known."""
    if len(in_channels) != 2:
        raise RecipeError(
            f"fuser '{fuser}' fuses exactly two inputs ([lidar, radar] order), got "
            f"{len(in_channels)}"
        )
    if in_shapes is None:
        return None
    grids = [tuple(int(v) for v in s[-2:]) for s in in_shapes]
    if grids[0] != grids[1]:
        raise RecipeError(
            f"fuser '{fuser}' needs both feature maps on the same grid, got {grids[0]} and "
            f"{grids[1]}: change the representations' sizes or the encoders' stages"
        )
    return grids[0][0], grids[0][1]


def check_pair(fuser: str, features: Sequence[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    """The two feature maps, checked to share batch and grid."""
    if len(features) != 2:
        raise ValueError(f"fuser '{fuser}' takes two feature maps, got {len(features)}")
    a, b = features
    if a.shape[0] != b.shape[0] or a.shape[-2:] != b.shape[-2:]:
        raise ValueError(
            f"fuser '{fuser}': feature maps {tuple(a.shape)} and {tuple(b.shape)} do not share "
            "batch and grid"
        )
    return a, b
