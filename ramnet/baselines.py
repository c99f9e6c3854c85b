"""The paper's baselines (Sec. IV-B, Tab. II): recurrent U-Nets E, I, E+I and the feed-forward E+I.

**E, I, E+I** (:class:`RecurrentUNet`) are the released ``StateNetPhasedRecurrent`` with
``baseline`` = ``"e"``, ``"rgb"``, ``"ergb0"`` and ``state_combination='convlstm'`` (uzh-rpg/rpg_ramnet
@ dbce4e3, ``model/statenet.py``): one head, and per scale a conv k5 stride 2 followed by a ConvLSTM
(k3). The LSTM's hidden state feeds the next encoder and is the skip connection. The decoder is RAM
Net's (no first-decoder skip, no head skip). The input per step:

* ``"e"``: one voxel grid (5 channels); the K grids of a package are K steps, only the last
  (at the frame time) is supervised (the released dataset stores it under the key ``image``);
* ``"i"``: one gray frame (1 channel), one step per package;
* ``"ei"``: voxel grid then gray frame, stacked (6 channels, that order). The frame channel holds
  the *last frame received*: zeros before the first frame, the previous package's frame for the
  first K-1 grids, and the package's own frame for its last grid (released ``dataset.py:342-372``).
  The last frame is part of the state (:class:`RecurrentUNetState`), so streaming works too.

Parameters at base 32, 3 encoders: E 10,710,401; I 10,707,201; E+I 10,711,201.

**E+I no recurrency** (:class:`FeedForwardUNet`) is ``ERGB2Depth`` = ``unet.py:UNet(6 -> 1)``: plain
conv encoders, a skip at every decoder including the first, and the head skip. Its input is one
5-bin voxel grid of all events of the last 200 ms (a package) stacked with the current frame.
4,516,257 parameters.

Deviations from the released code: no device handling inside the models; state is an explicit
argument (``None`` = zeros); the released "baseline" string flag becomes the ``mode`` argument.
"""

from typing import NamedTuple, Optional

import torch
from torch import Tensor, nn

from ramnet.decoder import Decoder, encoder_channels
from ramnet.layers import ConvLayer
from ramnet.recurrent import ConvLSTM, LSTMState

__all__ = ["RecurrentUNet", "RecurrentUNetState", "FeedForwardUNet"]

_MODES = ("e", "i", "ei")


class RecurrentUNetState(NamedTuple):
    """State of a :class:`RecurrentUNet`: one (hidden, cell) per scale, and for ``"ei"`` the last frame."""

    lstm: Optional[tuple[LSTMState, ...]] = None
    last_image: Optional[Tensor] = None


def _check_divisible(x: Tensor, divisor: int, name: str) -> None:
    if x.shape[-1] % divisor or x.shape[-2] % divisor:
        raise ValueError(f"{name}: H and W must be divisible by {divisor} (2 ** num_encoders), got {tuple(x.shape[-2:])}")


class RecurrentUNet(nn.Module):
    """E2Depth-style recurrent U-Net with ConvLSTM encoders (the baselines E, I and E+I).

    Args:
        mode: ``"e"`` (voxel grids), ``"i"`` (frames) or ``"ei"`` (voxel grid + last frame).
        num_bins, image_channels: input sizes; the head reads num_bins, image_channels or their sum.
        base_channels, num_encoders, num_residual_blocks, kernel_size, recurrent_kernel_size: as RAM Net.
    """

    event_input = "packages"
    num_supervised_steps = 1

    def __init__(
        self,
        mode: str,
        *,
        num_bins: int = 5,
        image_channels: int = 1,
        base_channels: int = 32,
        num_encoders: int = 3,
        num_residual_blocks: int = 2,
        kernel_size: int = 5,
        recurrent_kernel_size: int = 3,
    ) -> None:
        super().__init__()
        if mode not in _MODES:
            raise ValueError(f"mode must be one of {_MODES}, got {mode!r}")
        self.mode = mode
        self.num_bins = num_bins
        self.image_channels = image_channels
        self.num_encoders = num_encoders
        in_channels = {"e": num_bins, "i": image_channels, "ei": num_bins + image_channels}[mode]
        self.in_channels = in_channels
        channels = encoder_channels(base_channels, num_encoders)
        self.head = ConvLayer(in_channels, base_channels, kernel_size)
        c_in = [base_channels] + channels[:-1]
        self.encoders = nn.ModuleList(ConvLayer(a, b, kernel_size, stride=2) for a, b in zip(c_in, channels))
        self.recurrent = nn.ModuleList(ConvLSTM(c, c, recurrent_kernel_size) for c in channels)
        self.decoder = Decoder(base_channels, num_encoders, num_residual_blocks, kernel_size)

    def step(self, x: Tensor, state: Optional[tuple[LSTMState, ...]] = None) -> tuple[Tensor, tuple[LSTMState, ...]]:
        """One recurrent step on a stacked input (N, in_channels, H, W): (prediction (N, 1, H, W), LSTM states)."""
        if x.ndim != 4 or x.shape[1] != self.in_channels:
            raise ValueError(f"input must be (N, {self.in_channels}, H, W), got shape {tuple(x.shape)}")
        _check_divisible(x, 2**self.num_encoders, "input")
        x = self.head(x)
        new_state = []
        for i, (encoder, lstm) in enumerate(zip(self.encoders, self.recurrent)):
            hidden, cell = lstm(encoder(x), None if state is None else state[i])
            new_state.append((hidden, cell))
            x = hidden  # the LSTM output feeds the next encoder and is the skip
        prediction = self.decoder([h for h, _ in new_state])
        return prediction, tuple(new_state)

    def forward(
        self, events: Optional[Tensor], images: Optional[Tensor], state: Optional[RecurrentUNetState] = None
    ) -> tuple[Tensor, RecurrentUNetState]:
        """Run L packages (same tensors as :meth:`ramnet.RAMNet.forward`).

        Args:
            events: (N, L, K, num_bins, H, W), unused (may be None) for ``"i"``.
            images: (N, L, image_channels, H, W) frame at the end of each package, unused for ``"e"``.
            state: from a previous call, or None (zeros, and no frame seen yet).

        Returns:
            predictions (N, L, S, 1, H, W) with S = K for ``"e"``/``"ei"`` and 1 for ``"i"``; the
            last step is at the frame time. And the new state.
        """
        lstm = None if state is None else state.lstm
        last_image = None if state is None else state.last_image
        predictions = []
        num_packages = (images if self.mode == "i" else events).shape[1]
        for l in range(num_packages):
            package = []
            if self.mode == "i":
                pred, lstm = self.step(images[:, l], lstm)
                package.append(pred)
            else:
                num_grids = events.shape[2]
                for k in range(num_grids):
                    x = events[:, l, k]
                    if self.mode == "ei":
                        if k == num_grids - 1:
                            last_image = images[:, l]  # the frame arrives with the package's last grid
                        elif last_image is None:
                            last_image = x.new_zeros((x.shape[0], self.image_channels, *x.shape[2:]))
                        x = torch.cat([x, last_image], dim=1)
                    pred, lstm = self.step(x, lstm)
                    package.append(pred)
            predictions.append(torch.stack(package, dim=1))
        return torch.stack(predictions, dim=1), RecurrentUNetState(lstm, last_image if self.mode == "ei" else None)


class FeedForwardUNet(nn.Module):
    """The "E+I no recurrency" baseline: E2VID's UNet on [200 ms voxel grid, current frame].

    Args:
        num_bins, image_channels: the input is their stack (6 channels).
        base_channels, num_encoders, num_residual_blocks, kernel_size: as RAM Net.
    """

    #: "window": one voxel grid of all events of a package (200 ms), not K grids.
    event_input = "window"
    num_supervised_steps = 1

    def __init__(
        self,
        *,
        num_bins: int = 5,
        image_channels: int = 1,
        base_channels: int = 32,
        num_encoders: int = 3,
        num_residual_blocks: int = 2,
        kernel_size: int = 5,
    ) -> None:
        super().__init__()
        self.num_bins = num_bins
        self.image_channels = image_channels
        self.num_encoders = num_encoders
        self.in_channels = num_bins + image_channels
        channels = encoder_channels(base_channels, num_encoders)
        self.head = ConvLayer(self.in_channels, base_channels, kernel_size)
        c_in = [base_channels] + channels[:-1]
        self.encoders = nn.ModuleList(ConvLayer(a, b, kernel_size, stride=2) for a, b in zip(c_in, channels))
        self.decoder = Decoder(base_channels, num_encoders, num_residual_blocks, kernel_size, skip_deepest=True, skip_head=True)

    def predict(self, x: Tensor) -> Tensor:
        """Depth (N, 1, H, W) from a stacked input (N, num_bins + image_channels, H, W), voxels first."""
        if x.ndim != 4 or x.shape[1] != self.in_channels:
            raise ValueError(f"input must be (N, {self.in_channels}, H, W), got shape {tuple(x.shape)}")
        _check_divisible(x, 2**self.num_encoders, "input")
        head = self.head(x)
        features = []
        x = head
        for encoder in self.encoders:
            x = encoder(x)
            features.append(x)
        return self.decoder(features, head)

    def forward(self, events: Tensor, images: Tensor, state: None = None) -> tuple[Tensor, None]:
        """Run L packages independently.

        Args:
            events: (N, L, 1, num_bins, H, W), one voxel grid per package over its whole window.
            images: (N, L, image_channels, H, W).
            state: ignored (the net has none); accepted so every model has one call signature.

        Returns:
            predictions (N, L, 1, 1, H, W) and None.
        """
        if events.ndim != 6 or events.shape[2] != 1:
            raise ValueError(f"events must be (N, L, 1, B, H, W): one 200 ms grid per package; got {tuple(events.shape)}")
        n, num_packages = images.shape[:2]
        x = torch.cat([events[:, :, 0], images], dim=2).flatten(0, 1)
        predictions = self.predict(x)
        return predictions.unflatten(0, (n, num_packages)).unsqueeze(2), None
