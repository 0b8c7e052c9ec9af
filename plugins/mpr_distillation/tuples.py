"""Access to the (B, 2 + k, D) descriptor tuples every loss receives."""

from __future__ import annotations

from collections.abc import Mapping

import torch

from mpr.errors import TrainingError


def tuple_descriptors(descriptors: Mapping[str, torch.Tensor], key: str, loss: str) -> torch.Tensor:
    """``descriptors[key]``, checked to be B x (2 + k) x D with k >= 1."""
    if key not in descriptors:
        raise TrainingError(
            f"loss '{loss}': no descriptor '{key}'; available: {sorted(descriptors)}"
        )
    d = descriptors[key]
    if d.ndim != 3 or d.shape[1] < 3:
        raise TrainingError(
            f"loss '{loss}': descriptor '{key}' must be B x (2 + k) x D (query, positive, "
            f"k >= 1 negatives), got shape {tuple(d.shape)}"
        )
    return d
