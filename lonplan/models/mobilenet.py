"""MobileNetV2 building blocks (Sandler et al. 2018), shared by LaneOccupancyNet and MTP.

Shapes: B batch, C channels, H x W feature map.
"""

from __future__ import annotations

import copy
import itertools
from typing import TypeVar

import torch
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

ModuleT = TypeVar("ModuleT", bound=nn.Module)


def make_divisible(channels: float, divisor: int = 8) -> int:
    """Round a channel count to a multiple of ``divisor`` (as MobileNetV2 does), never -10 %."""
    rounded = max(divisor, int(channels + divisor / 2) // divisor * divisor)
    return rounded + divisor if rounded < 0.9 * channels else rounded


class ConvBNReLU(nn.Sequential):
    """Conv -> BatchNorm -> ReLU6."""

    def __init__(self, c_in: int, c_out: int, kernel: int = 3, stride: int = 1, groups: int = 1):
        super().__init__(
            nn.Conv2d(c_in, c_out, kernel, stride, kernel // 2, groups=groups, bias=False),
            nn.BatchNorm2d(c_out),
            nn.ReLU6(inplace=True),
        )


class InvertedResidual(nn.Module):
    """Expand (1x1) -> depthwise 3x3 -> project (1x1), with a skip when shapes allow."""

    def __init__(self, c_in: int, c_out: int, stride: int, expansion: int):
        super().__init__()
        hidden = c_in * expansion
        layers: list[nn.Module] = []
        if expansion != 1:
            layers.append(ConvBNReLU(c_in, hidden, kernel=1))
        layers += [
            ConvBNReLU(hidden, hidden, stride=stride, groups=hidden),
            nn.Conv2d(hidden, c_out, 1, bias=False),
            nn.BatchNorm2d(c_out),
        ]
        self.block = nn.Sequential(*layers)
        self.skip = stride == 1 and c_in == c_out

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C_in, H, W) -> (B, C_out, H / stride, W / stride)."""
        y = self.block(x)
        return x + y if self.skip else y


def stages(
    c_in: int, spec: tuple[tuple[int, int, int, int], ...], width_mult: float
) -> tuple[nn.Sequential, int]:
    """Inverted-residual stages from (expansion, channels, repeats, stride) -> (net, C_out)."""
    layers: list[nn.Module] = []
    c = c_in
    for expansion, channels, repeats, stride in spec:
        c_out = make_divisible(channels * width_mult)
        for i in range(repeats):
            layers.append(InvertedResidual(c, c_out, stride if i == 0 else 1, expansion))
            c = c_out
    return nn.Sequential(*layers), c


def init_weights(module: nn.Module) -> None:
    """Kaiming-normal convolutions, unit batch norms, small linear layers."""
    for m in module.modules():
        if isinstance(m, nn.Conv2d):
            nn.init.kaiming_normal_(m.weight, mode="fan_out")
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.BatchNorm2d):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)
        elif isinstance(m, nn.Linear):
            nn.init.normal_(m.weight, 0.0, 0.01)
            nn.init.zeros_(m.bias)


def fuse_batch_norms(net: ModuleT) -> ModuleT:
    """An eval-mode copy of ``net`` with each Conv2d -> BatchNorm2d pair folded into the conv.

    In eval mode a batch norm is a per-channel affine map, so folding it into the preceding
    convolution's weights and bias gives the same function (to float rounding) without the
    memory-bound normalization pass: on one CPU thread LaneOccupancyNet's LITE forward takes
    about half the time. For inference only: the copy has no batch norms left to train.
    ``net`` itself is left unchanged.
    """
    fused = copy.deepcopy(net).eval()
    for module in fused.modules():
        if not isinstance(module, nn.Sequential):
            continue
        children = list(module.named_children())
        for (conv_name, conv), (bn_name, bn) in itertools.pairwise(children):
            if isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d):
                setattr(module, conv_name, fuse_conv_bn_eval(conv, bn))
                setattr(module, bn_name, nn.Identity())
    return fused
