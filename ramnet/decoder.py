"""The depth decoder shared by RAM Net and every baseline (paper Sec. III-B, Tab. I-II).

Residual blocks on the deepest feature map, then one bilinear-upsample + conv k5 + ReLU decoder per
scale with sum skips, a 1x1 prediction conv and a sigmoid (the output is normalised log depth in
(0, 1), Sec. III-D).

Two skip layouts exist in the released code, and both are kept:

* recurrent nets (``StateNetPhasedRecurrent.forward_decoder``, RAM Net and E / I / E+I): the first
  decoder gets no skip and there is no full-resolution head skip; the skips are the two shallower
  states (``skip_deepest=False, skip_head=False``);
* the feed-forward U-Net of "E+I no recurrency" (``unet.py:UNet``): a skip at every decoder,
  including the first, plus the head skip before the prediction (``skip_deepest=True, skip_head=True``).
"""

from collections.abc import Sequence
from typing import Optional

import numpy as np
import torch
from torch import Tensor, nn

from ramnet.layers import ConvLayer, ResidualBlock, UpsampleConvLayer

__all__ = ["Decoder", "encoder_channels"]


def encoder_channels(base_channels: int, num_encoders: int) -> list[int]:
    """Output channels of each encoder: base * 2, base * 4, ... (32 -> 64 -> 128 -> 256 at base 32)."""
    return [base_channels * 2 ** (i + 1) for i in range(num_encoders)]


class Decoder(nn.Module):
    """Decodes per-scale features (shallow to deep: base*2 at H/2 ... at H/2**n) into (N, out, H, W)."""

    def __init__(
        self,
        base_channels: int = 32,
        num_encoders: int = 3,
        num_residual_blocks: int = 2,
        kernel_size: int = 5,
        out_channels: int = 1,
        *,
        skip_deepest: bool = False,
        skip_head: bool = False,
    ) -> None:
        super().__init__()
        channels = encoder_channels(base_channels, num_encoders)
        self.skip_deepest = skip_deepest
        self.skip_head = skip_head
        self.resblocks = nn.ModuleList(ResidualBlock(channels[-1]) for _ in range(num_residual_blocks))
        # 256 -> 128 -> 64 -> 32 at base 32
        decoder_in = channels[::-1]
        decoder_out = channels[::-1][1:] + [base_channels]
        self.decoders = nn.ModuleList(
            UpsampleConvLayer(c_in, c_out, kernel_size) for c_in, c_out in zip(decoder_in, decoder_out)
        )
        self.pred = ConvLayer(base_channels, out_channels, 1, activation=False)

    def forward(self, features: Sequence[Tensor], head: Optional[Tensor] = None) -> Tensor:
        """``features[i]`` is the scale-i map (shallowest first); ``head`` only with ``skip_head``."""
        x = features[-1]
        for block in self.resblocks:
            x = block(x)
        for i, decoder in enumerate(self.decoders):
            if i > 0 or self.skip_deepest:
                x = x + features[-1 - i]
            x = decoder(x)
        if self.skip_head:
            if head is None:
                raise ValueError("this decoder has a head skip: pass head=, the (N, base, H, W) head output")
            x = x + head
        return torch.sigmoid(self.pred(x))

    @torch.no_grad()
    def start_at(self, log_depth: float) -> None:
        """Set the prediction conv's bias so that an untrained net predicts about ``log_depth`` (normalised,
        in (0, 1)) everywhere: the sigmoid's inverse of it. PyTorch's default bias (the released code's)
        starts every prediction near 0.5, 58 m at the EventScape encoding, whatever the data's depths."""
        if not 0.0 < log_depth < 1.0:
            raise ValueError(f"start_at: normalised log depth must lie in (0, 1), got {log_depth}")
        self.pred.conv.bias.fill_(float(np.log(log_depth / (1.0 - log_depth))))

    @torch.no_grad()
    def shift(self, logit: float) -> None:
        """Add ``logit`` to the prediction conv's bias: every prediction moves by that much before the sigmoid."""
        self.pred.conv.bias.add_(float(logit))
