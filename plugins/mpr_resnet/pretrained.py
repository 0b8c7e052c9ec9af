"""Loading a torchvision ResNet state_dict file into a ``ResNetEncoder``."""

from __future__ import annotations

import re
from pathlib import Path
from typing import TYPE_CHECKING

import torch

from mpr.errors import MprError

if TYPE_CHECKING:  # pragma: no cover
    from .encoder import ResNetEncoder

_LAYER = re.compile(r"^layer(\d)\.")


def adapt_stem(weight: torch.Tensor, in_channels: int) -> torch.Tensor:
    """An RGB stem kernel for ``in_channels`` inputs.

    For one channel the kernel is summed over its input channels: convolving a single-channel
    image with it equals convolving the image repeated three times with the RGB kernel.
    """
    if weight.shape[1] == in_channels:
        return weight
    if in_channels == 1:
        return weight.sum(dim=1, keepdim=True)
    raise ValueError(f"cannot adapt a {weight.shape[1]}-channel stem to {in_channels} channels")


def load_torchvision_weights(encoder: ResNetEncoder, path: str | Path) -> None:
    """Copy a torchvision ResNet state_dict (``torch.save``d) into ``encoder``.

    ``fc.*`` and the stages the encoder does not keep are ignored; every parameter and buffer
    of the encoder must be present with the right shape (the stem may have 3 input channels).
    """
    path = Path(path)
    if not path.is_file():
        raise MprError(f"{path}: pretrained ResNet weights not found")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # corrupt or non-torch file
        raise MprError(f"{path}: not a readable torch state_dict ({exc})") from exc
    if isinstance(state, dict) and isinstance(state.get("state_dict"), dict):
        state = state["state_dict"]
    if not isinstance(state, dict):
        raise MprError(f"{path}: expected a state_dict mapping, got {type(state).__name__}")
    own = encoder.state_dict()
    kept: dict[str, torch.Tensor] = {}
    for key, value in state.items():
        match = _LAYER.match(key)
        if key.startswith("fc.") or (match and int(match.group(1)) > encoder.stages):
            continue
        if key not in own:
            raise MprError(
                f"{path}: unexpected key '{key}' for a resnet{encoder.depth} encoder "
                "(expected torchvision ResNet names: conv1, bn1, layer1..layer4, fc)"
            )
        if key == "conv1.weight" and torch.is_tensor(value):
            try:
                value = adapt_stem(value, own[key].shape[1])
            except ValueError as exc:
                raise MprError(f"{path}: '{key}': {exc}") from None
        if not torch.is_tensor(value) or value.shape != own[key].shape:
            shape = tuple(value.shape) if torch.is_tensor(value) else type(value).__name__
            raise MprError(f"{path}: '{key}' has shape {shape}, expected {tuple(own[key].shape)}")
        kept[key] = value
    trunk = [
        k for k in own if not k.startswith("position.") and not k.endswith("num_batches_tracked")
    ]
    missing = [k for k in trunk if k not in kept]
    if missing:
        raise MprError(
            f"{path}: missing {len(missing)} key(s) for a resnet{encoder.depth} encoder with "
            f"{encoder.stages} stage(s), first: '{missing[0]}'"
        )
    encoder.load_state_dict(kept, strict=False)
