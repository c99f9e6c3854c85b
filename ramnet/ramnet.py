"""RAM Net: Recurrent Asynchronous Multimodal network (Gehrig et al., RA-L 2021, Sec. III, Tab. I).

Per modality, a head (conv k5) and a plain convolutional encoder (conv k5 stride 2 per scale,
32 -> 64 -> 128 -> 256 at base 32). At every scale one hidden state ``Sigma`` is *shared* by both
modalities and updated by that modality's own ConvGRU (k3, Eq. 3-4). The encoder's output, not the
state, feeds the next encoder. The decoder reads only the states (:class:`ramnet.decoder.Decoder`
without the first-decoder and head skips), so a prediction can be decoded at any time (Eq. 5).

This matches ``ERGB2DepthRecurrent`` with ``baseline=False, state_combination='convgru'`` of the
released code (uzh-rpg/rpg_ramnet @ dbce4e3, ``model/statenet.py:StateNetPhasedRecurrent``):
14,884,353 parameters at base 32 with 3 encoders. Deviations from the released code:

* the model never picks a device or moves tensors (the released one calls ``.to(self.gpu)`` inside
  ``forward``); the state is an explicit argument and return value, ``None`` = zeros;
* the asynchronous interface (:meth:`RAMNet.update_events`, :meth:`RAMNet.update_image`,
  :meth:`RAMNet.decode`) is public; the released ``forward`` hard-codes "5 voxel grids, then one
  frame". :meth:`RAMNet.forward` keeps that order for training;
* the released ``RecurrentConvLayer`` takes a kernel size of 5 and silently uses 3 for the GRU; here
  the GRU kernel is its own argument (default 3, as the released nets effectively have).
"""

from typing import Optional

import torch
from torch import Tensor, nn

from ramnet.decoder import Decoder, encoder_channels
from ramnet.layers import ConvLayer
from ramnet.recurrent import ConvGRU

__all__ = ["RAMNet", "RAMNetState"]

# One (N, base * 2**(i+1), H / 2**(i+1), W / 2**(i+1)) tensor per scale, shallowest first.
RAMNetState = tuple[Tensor, ...]


def _check_input(x: Tensor, channels: int, divisor: int, name: str) -> None:
    if x.ndim != 4 or x.shape[1] != channels:
        raise ValueError(f"{name} must be (N, {channels}, H, W), got shape {tuple(x.shape)}")
    if x.shape[2] % divisor or x.shape[3] % divisor:
        raise ValueError(
            f"{name}: H and W must be divisible by {divisor} (2 ** num_encoders), got {tuple(x.shape[2:])}; crop or pad"
        )


class RAMNet(nn.Module):
    """RAM Net for depth from events and frames.

    Args:
        num_bins: voxel-grid bins, the event head's input channels (5, Sec. III-D).
        image_channels: 1 for the gray frames the paper uses.
        base_channels: head width; encoder i outputs ``base * 2**(i+1)`` channels.
        num_encoders: scales (3 in every released config).
        num_residual_blocks: residual blocks on the deepest state (2).
        kernel_size: head, encoder and decoder kernels (5).
        recurrent_kernel_size: ConvGRU kernel (3).

    Example::

        state = None
        state = net.update_events(voxel, state)   # (N, 5, H, W)
        state = net.update_image(frame, state)    # (N, 1, H, W), any order, any rate
        depth = net.decode(state)                 # (N, 1, H, W) normalised log depth in (0, 1)
    """

    #: predictions per package that sit at the frame time and are supervised ("events4" and "image").
    num_supervised_steps = 2
    #: the voxel grids this model reads: "packages" = K grids per package (one per 40 ms).
    event_input = "packages"

    def __init__(
        self,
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
        channels = encoder_channels(base_channels, num_encoders)
        self.num_bins = num_bins
        self.image_channels = image_channels
        self.num_encoders = num_encoders
        self.state_channels = tuple(channels)

        def encoders() -> nn.ModuleList:
            c_in = [base_channels] + channels[:-1]
            return nn.ModuleList(ConvLayer(a, b, kernel_size, stride=2) for a, b in zip(c_in, channels))

        def grus() -> nn.ModuleList:
            return nn.ModuleList(ConvGRU(c, c, recurrent_kernel_size) for c in channels)

        self.head_events = ConvLayer(num_bins, base_channels, kernel_size)
        self.head_image = ConvLayer(image_channels, base_channels, kernel_size)
        self.encoders_events = encoders()
        self.encoders_image = encoders()
        self.state_combination_events = grus()
        self.state_combination_image = grus()
        self.decoder = Decoder(base_channels, num_encoders, num_residual_blocks, kernel_size)

    # --- asynchronous interface (Sec. III-A)

    def init_state(
        self, batch_size: int, height: int, width: int, *, device: Optional[torch.device] = None, dtype: Optional[torch.dtype] = None
    ) -> RAMNetState:
        """The zero state for (height, width) inputs; equivalent to passing ``None``."""
        return tuple(
            torch.zeros(batch_size, c, height >> (i + 1), width >> (i + 1), device=device, dtype=dtype)
            for i, c in enumerate(self.state_channels)
        )

    def _update(self, x: Tensor, head: nn.Module, encoders: nn.ModuleList, grus: nn.ModuleList, state: Optional[RAMNetState]) -> RAMNetState:
        x = head(x)
        new_state = []
        for i, (encoder, gru) in enumerate(zip(encoders, grus)):
            x = encoder(x)  # the encoder output, not the state, goes on to the next encoder
            new_state.append(gru(x, None if state is None else state[i]))
        return tuple(new_state)

    def update_events(self, voxel_grid: Tensor, state: Optional[RAMNetState] = None) -> RAMNetState:
        """Fuse one voxel grid (N, num_bins, H, W) into the state; returns the new state."""
        _check_input(voxel_grid, self.num_bins, 2**self.num_encoders, "voxel_grid")
        return self._update(voxel_grid, self.head_events, self.encoders_events, self.state_combination_events, state)

    def update_image(self, image: Tensor, state: Optional[RAMNetState] = None) -> RAMNetState:
        """Fuse one frame (N, image_channels, H, W), gray in [0, 1], into the state; returns the new state."""
        _check_input(image, self.image_channels, 2**self.num_encoders, "image")
        return self._update(image, self.head_image, self.encoders_image, self.state_combination_image, state)

    def decode(self, state: RAMNetState) -> Tensor:
        """Normalised log depth (N, 1, H, W) in (0, 1) from the state alone (Eq. 5)."""
        if len(state) != self.num_encoders:
            raise ValueError(f"state must hold {self.num_encoders} tensors (one per scale), got {len(state)}")
        return self.decoder(state)

    # --- training / streaming over packages (released ERGB2DepthRecurrent.forward order)

    def forward(self, events: Tensor, images: Tensor, state: Optional[RAMNetState] = None) -> tuple[Tensor, RAMNetState]:
        """Run L packages: per package K voxel-grid updates, then one image update.

        Args:
            events: (N, L, K, num_bins, H, W) voxel grids, K per package (5 at 25 Hz).
            images: (N, L, image_channels, H, W), the frame at the end of each package (5 Hz);
                it arrives at the time of the package's last voxel grid.
            state: from a previous call, or None (zeros).

        Returns:
            predictions (N, L, K + 1, 1, H, W): after each voxel grid, then after the frame;
            the last two steps are at the frame time (``num_supervised_steps``). And the new state.
        """
        if events.ndim != 6 or images.ndim != 5 or events.shape[:2] != images.shape[:2]:
            raise ValueError(
                f"events must be (N, L, K, B, H, W) and images (N, L, C, H, W) with the same N, L; "
                f"got {tuple(events.shape)} and {tuple(images.shape)}"
            )
        predictions = []
        for l in range(events.shape[1]):
            package = []
            for k in range(events.shape[2]):
                state = self.update_events(events[:, l, k], state)
                package.append(self.decode(state))
            state = self.update_image(images[:, l], state)
            package.append(self.decode(state))
            predictions.append(torch.stack(package, dim=1))
        return torch.stack(predictions, dim=1), state
