"""Convolutional building blocks shared by RAM Net and its baselines.

Adapted from the released code (uzh-rpg/rpg_ramnet @ dbce4e3, ``RAM_Net/model/submodules.py``,
itself a copy of rpg_e2vid's): every convolution is followed by a ReLU unless stated otherwise, and
there is no normalisation layer (the released configs set ``norm: "none"``; Sec. III-B of the
paper: "All layers use a ReLU activation function").
"""

import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["ConvLayer", "UpsampleConvLayer", "ResidualBlock"]


class ConvLayer(nn.Module):
    """Conv2d with 'same' padding for odd kernels, then ReLU (or no activation)."""

    def __init__(
        self, in_channels: int, out_channels: int, kernel_size: int, stride: int = 1, *, activation: bool = True
    ) -> None:
        super().__init__()
        self.conv = nn.Conv2d(in_channels, out_channels, kernel_size, stride=stride, padding=kernel_size // 2)
        self.activation = activation

    def forward(self, x: Tensor) -> Tensor:
        x = self.conv(x)
        return F.relu(x) if self.activation else x


class UpsampleConvLayer(nn.Module):
    """Bilinear x2 upsampling (``align_corners=False``), then conv and ReLU (released ``UpsampleConvLayer``)."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(in_channels, out_channels, kernel_size, padding=kernel_size // 2)

    def forward(self, x: Tensor) -> Tensor:
        x = F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False)
        return F.relu(self.conv(x))


class ResidualBlock(nn.Module):
    """conv3 -> ReLU -> conv3, plus identity, then ReLU (released ``ResidualBlock`` with ``norm=None``)."""

    def __init__(self, channels: int, kernel_size: int = 3) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, kernel_size, padding=kernel_size // 2)
        self.conv2 = nn.Conv2d(channels, channels, kernel_size, padding=kernel_size // 2)

    def forward(self, x: Tensor) -> Tensor:
        out = F.relu(self.conv1(x))
        out = self.conv2(out)
        return F.relu(out + x)
