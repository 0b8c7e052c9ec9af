"""A rotation-equivariant encoder: one shared CNN over rotated copies of the BEV, its features
turned back and max-pooled over the rotations (BEVPlace++'s rotation equivariant module)."""

from __future__ import annotations

from typing import Literal

import torch
from torch import nn

from mpr.errors import RecipeError

BACKBONES = ("conv", "resnet")


def conv_block(cin: int, cout: int, pool: bool) -> nn.Sequential:
    layers: list[nn.Module] = [
        nn.Conv2d(cin, cout, 3, padding=1, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    ]
    if pool:
        layers.append(nn.MaxPool2d(2))
    return nn.Sequential(*layers)


def conv_stack(channels: list[int], pools: int, in_channels: int) -> tuple[nn.Module, int]:
    """3x3 conv blocks, the first ``pools`` ending with a 2x2 max pool; (module, channels)."""
    if not channels or any(c < 1 for c in channels):
        raise RecipeError(f"rotation_equivariant: channels must be positive, got {channels}")
    if not 0 <= pools <= len(channels):
        raise RecipeError(
            f"rotation_equivariant: pools must be in 0..{len(channels)}, got {pools}"
        )
    blocks, cin = [], in_channels
    for i, cout in enumerate(channels):
        blocks.append(conv_block(cin, cout, pool=i < pools))
        cin = cout
    return nn.Sequential(*blocks), cin


class RotationEquivariantEncoder(nn.Module):
    """Features ``F(x) = max_r rot_{-r}(CNN(rot_r(x)))`` over the four quarter turns ``rot_r``.

    For a square input, ``F(rot(x)) = rot(F(x))`` exactly for every quarter turn, whatever the
    CNN learns; an orderless aggregator (NetVLAD) then gives the same descriptor. The CNN is
    ``backbone``:

    - ``conv``: 3x3 conv, batch norm and ReLU blocks (``channels``); the first ``pools`` end
      with a 2x2 max pool, so the side must divide by ``2**pools``.
    - ``resnet``: the ``resnet`` encoder's trunk (``depth``, ``stages``, ``width``), as the
      original uses a ResNet. The trunk alone is not equivariant (its strided layers sample
      a grid that a turn moves on an even side), but the maximum over the turns is.
    """

    def __init__(
        self,
        channels: list[int] | None = None,
        pools: int = 3,
        rotations: int = 4,
        backbone: Literal["conv", "resnet"] = "conv",
        depth: int = 18,
        stages: int = 3,
        width: int = 16,
        in_channels: int = 1,
        input_shape: tuple[int, ...] = (1, 200, 200),
    ) -> None:
        """
        Args:
            channels: ``conv``: output channels of each block (default 32, 64, 128, 128).
            pools: ``conv``: how many leading blocks halve the resolution.
            rotations: 4 (quarter turns, exact) or 1 (no group: a plain CNN).
            backbone: "conv" or "resnet" (see the class).
            depth, stages, width: ``resnet``: the trunk's settings (see the resnet encoder).
            in_channels: input channels (injected).
            input_shape: the rendered image shape (injected; must be square for 4 rotations).
        """
        super().__init__()
        if rotations not in (1, 4):
            raise RecipeError(f"rotation_equivariant: rotations must be 1 or 4, got {rotations}")
        if backbone not in BACKBONES:
            raise RecipeError(
                f"rotation_equivariant: backbone must be one of {', '.join(BACKBONES)}, got "
                f"{backbone!r}"
            )
        h, w = int(input_shape[-2]), int(input_shape[-1])
        if rotations == 4 and h != w:
            raise RecipeError(
                f"rotation_equivariant: quarter turns need a square input; got {h} x {w}"
            )
        if backbone == "conv":
            self.cnn, self.out_channels = conv_stack(list(channels or [32, 64, 128, 128]),
                                                     pools, in_channels)
            if rotations == 4 and h % (2**pools):
                raise RecipeError(
                    f"rotation_equivariant: quarter turns need a square input whose side "
                    f"divides by 2**pools = {2**pools}; got {h} x {w}"
                )
        else:
            from mpr_resnet.encoder import ResNetEncoder

            trunk = ResNetEncoder(depth=depth, stages=stages, width=width,
                                  in_channels=in_channels, input_shape=input_shape)
            self.cnn, self.out_channels = trunk, trunk.out_channels
        self.rotations = rotations

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # all turns go through the CNN as one channels-last batch (batch norm takes one
        # statistic over every turn): a training step on a CPU took 5.4 s instead of 9.1 s
        # (96 frames of 128 x 128, the conv backbone, one thread)
        b = x.shape[0]
        turned = torch.cat([torch.rot90(x, r, dims=(2, 3)) for r in range(self.rotations)])
        y = self.cnn(turned.contiguous(memory_format=torch.channels_last))
        feats = [torch.rot90(y[r * b:(r + 1) * b], -r, dims=(2, 3))
                 for r in range(self.rotations)]
        return torch.stack(feats).amax(dim=0).contiguous()
