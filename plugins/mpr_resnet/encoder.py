"""The ``resnet`` encoder: a ResNet18/34 trunk cut after 1..4 stages."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import torch
from torch import nn

from mpr.errors import RegistryError
from mpr.nn import AZIMUTH_PADDINGS, LearnedPositionalEmbedding2d, conv2d, max_pool2d

from .blocks import make_layer
from .pretrained import load_torchvision_weights

BLOCKS: dict[int, tuple[int, int, int, int]] = {18: (2, 2, 2, 2), 34: (3, 4, 6, 3)}


def _conv_out(size: int, kernel: int, stride: int, padding: int) -> int:
    return (size + 2 * padding - kernel) // stride + 1


def output_grid(height: int, width: int, stages: int) -> tuple[int, int]:
    """The feature-map size after the stem (conv7/2 + maxpool3/2) and ``stages`` stages."""
    sizes = []
    for size in (height, width):
        size = _conv_out(_conv_out(size, 7, 2, 3), 3, 2, 1)
        for _ in range(stages - 1):
            size = _conv_out(size, 3, 2, 1)
        sizes.append(size)
    return sizes[0], sizes[1]


class ResNetEncoder(nn.Module):
    """ResNet BasicBlock encoder; parameter names match torchvision (conv1, bn1, layer1..).

    Output: B x (width * 2**(stages-1)) x H/(4 * 2**(stages-1)) x W/... (stride 4 after the
    stem, doubled by every stage after the first).
    """

    def __init__(
        self,
        depth: int = 18,
        stages: int = 4,
        width: int = 64,
        in_channels: int = 1,
        input_shape: Sequence[int] | None = None,
        stem_relu: bool = True,
        repeat_input: int = 1,
        positional_embedding: bool = False,
        pretrained: str | None = None,
        azimuth_padding: Literal["zeros", "circular"] = "zeros",
    ) -> None:
        """
        Args:
            depth: 18 or 34 (BasicBlocks per stage 2-2-2-2 or 3-4-6-3).
            stages: how many of the four stages to keep (1..4).
            width: channels of the stem and of stage 1 (doubled by every later stage).
            in_channels: input image channels (injected from the representation).
            input_shape: (C, H, W) of the input image (injected; sizes the positional grid).
            stem_relu: apply ReLU after the stem's batch norm; False reproduces the
                LRFusionPR reference radar encoder, which has none.
            repeat_input: feed the input's channels this many times to the stem. The reference
                repeats its 1-channel BEV 3 times to use the ImageNet stem unchanged; 1 (the
                default) gives the same output with the stem's 3 kernels summed (see
                ``pretrained``) at a third of the stem's cost.
            positional_embedding: add learned row/column embeddings to the output map (the
                reference adds them right after both encoders, so the radar-only branch sees
                them too).
            pretrained: path of a torchvision ResNet state_dict file to start from (fc.* and
                stages beyond ``stages`` are ignored; a 3-channel stem is summed over its
                input channels for 1-channel input). Nothing is downloaded.
            azimuth_padding: "zeros" (the reference) or "circular": every convolution and the
                max-pool pad the column (azimuth) axis of a polar image with the columns
                across the seam, so that a column shift by a multiple of the total stride
                (4 * 2**(stages-1)) shifts the output map by whole columns: an aggregator that
                ignores token order (netvlad, gem) then gives the same descriptor. With
                "circular", ``positional_embedding`` embeds range rows only (an absolute
                azimuth embedding would break that invariance). Meant for polar
                representations only.
        """
        super().__init__()
        if depth not in BLOCKS:
            raise RegistryError(f"resnet: depth must be one of {sorted(BLOCKS)}, got {depth}")
        if not 1 <= stages <= 4:
            raise RegistryError(f"resnet: stages must be 1..4, got {stages}")
        if min(width, in_channels, repeat_input) < 1:
            raise RegistryError(
                "resnet: width, in_channels and repeat_input must be positive, got "
                f"{width}, {in_channels}, {repeat_input}"
            )
        if azimuth_padding not in AZIMUTH_PADDINGS:
            raise RegistryError(
                f"resnet: azimuth_padding must be one of {', '.join(AZIMUTH_PADDINGS)}, got "
                f"{azimuth_padding!r}"
            )
        self.depth, self.stages, self.stem_relu = depth, stages, stem_relu
        self.repeat_input = repeat_input
        self.azimuth_padding = azimuth_padding
        pad = {"azimuth_padding": azimuth_padding}
        self.conv1 = conv2d(in_channels * repeat_input, width, 7, 2, 3, bias=False, **pad)
        self.bn1 = nn.BatchNorm2d(width)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = max_pool2d(3, 2, 1, **pad)
        channels = width
        for i in range(stages):
            out = width * 2**i
            stride = 1 if i == 0 else 2
            layer = make_layer(channels, out, BLOCKS[depth][i], stride, azimuth_padding)
            self.add_module(f"layer{i + 1}", layer)
            channels = out
        self.out_channels = channels
        self.position: LearnedPositionalEmbedding2d | None = None
        if positional_embedding:
            if input_shape is None:
                raise RegistryError(
                    "resnet: positional_embedding needs the input shape (injected by "
                    "mpr.model.build_model, or pass input_shape=[C, H, W])"
                )
            rows, cols = output_grid(int(input_shape[-2]), int(input_shape[-1]), stages)
            self.position = LearnedPositionalEmbedding2d(
                channels, rows, cols, columns=azimuth_padding == "zeros"
            )
        self._init_weights()
        if pretrained:
            load_torchvision_weights(self, pretrained)

    def _init_weights(self) -> None:
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    @property
    def total_stride(self) -> int:
        """Input columns per output column: 4 after the stem, doubled by every later stage."""
        return 4 * 2 ** (self.stages - 1)

    def layers(self) -> list[nn.Sequential]:
        """The kept stages, in order."""
        return [getattr(self, f"layer{i + 1}") for i in range(self.stages)]

    def simplify_for_inference(self) -> bool:
        """Fold the repeated input into the stem (a convolution of R copies of x is one of x
        with the R weight slices summed); True when something changed. The fast inference
        path calls it on its copy of the model; training never does."""
        if self.repeat_input == 1:
            return False
        weight = self.conv1.weight.detach()
        out, channels, kh, kw = weight.shape
        single = channels // self.repeat_input
        summed = weight.view(out, self.repeat_input, single, kh, kw).sum(1)
        self.conv1.weight = nn.Parameter(summed, requires_grad=False)
        self.conv1.in_channels = single
        self.repeat_input = 1
        return True

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.repeat_input > 1:
            x = x.repeat(1, self.repeat_input, 1, 1)
        x = self.bn1(self.conv1(x))
        if self.stem_relu:
            x = self.relu(x)
        x = self.maxpool(x)
        for layer in self.layers():
            x = layer(x)
        if self.position is not None:
            x = self.position(x)
        return x
