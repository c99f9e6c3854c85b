"""Convolutional recurrent cells: ConvGRU (RAM Net's state combination) and ConvLSTM (the baselines).

Both follow the released code (``RAM_Net/model/submodules.py`` of uzh-rpg/rpg_ramnet @ dbce4e3,
identical to rpg_e2vid's): the same gate order, the same initialisation, and ``None`` as the zero
state. Shapes are (N, C, H, W); the hidden state has the input's spatial size.
"""

from typing import Optional

import torch
from torch import Tensor, nn
from torch.nn import init

__all__ = ["ConvGRU", "ConvLSTM", "LSTMState"]

# (hidden, cell), each (N, C, H, W)
LSTMState = tuple[Tensor, Tensor]


def _zero_state(x: Tensor, channels: int) -> Tensor:
    """Zeros (N, channels, H, W) like ``x``: its dtype, device and memory format, so a channels-last
    net (:func:`ramnet.execution.place_model`) keeps its states channels-last too."""
    channels_last = x.is_contiguous(memory_format=torch.channels_last) and not x.is_contiguous()
    zeros = x.new_zeros((x.shape[0], channels, *x.shape[2:]))
    return zeros.contiguous(memory_format=torch.channels_last) if channels_last else zeros


class ConvGRU(nn.Module):
    """Convolutional GRU (paper Sec. III-A, Eq. 3-4).

    ``z = sigmoid(W_z [x, h])``, ``r = sigmoid(W_r [x, h])``, ``o = tanh(W_o [x, r * h])``,
    ``h' = h * (1 - z) + o * z``. Three Conv2d gates over the concatenation (input first),
    orthogonal weights and zero biases, as released.
    """

    def __init__(self, input_channels: int, hidden_channels: int, kernel_size: int = 3) -> None:
        super().__init__()
        padding = kernel_size // 2
        self.hidden_channels = hidden_channels
        self.reset_gate = nn.Conv2d(input_channels + hidden_channels, hidden_channels, kernel_size, padding=padding)
        self.update_gate = nn.Conv2d(input_channels + hidden_channels, hidden_channels, kernel_size, padding=padding)
        self.out_gate = nn.Conv2d(input_channels + hidden_channels, hidden_channels, kernel_size, padding=padding)
        for gate in (self.reset_gate, self.update_gate, self.out_gate):
            init.orthogonal_(gate.weight)
            init.constant_(gate.bias, 0.0)

    def forward(self, x: Tensor, state: Optional[Tensor] = None) -> Tensor:
        """New hidden state (N, hidden, H, W) from input ``x`` (N, C, H, W); ``state=None`` is zeros."""
        if state is None:
            state = _zero_state(x, self.hidden_channels)
        stacked = torch.cat([x, state], dim=1)
        update = torch.sigmoid(self.update_gate(stacked))
        reset = torch.sigmoid(self.reset_gate(stacked))
        out = torch.tanh(self.out_gate(torch.cat([x, state * reset], dim=1)))
        return state * (1 - update) + out * update


class ConvLSTM(nn.Module):
    """Convolutional LSTM with one ``Gates`` conv (2C -> 4C) over ``[x, h]``.

    Gate order in the output channels: input, remember (forget), output, cell; PyTorch's default
    Conv2d initialisation, as released (E2VID's ``ConvLSTM``).
    """

    def __init__(self, input_channels: int, hidden_channels: int, kernel_size: int = 3) -> None:
        super().__init__()
        self.hidden_channels = hidden_channels
        self.gates = nn.Conv2d(input_channels + hidden_channels, 4 * hidden_channels, kernel_size, padding=kernel_size // 2)

    def forward(self, x: Tensor, state: Optional[LSTMState] = None) -> LSTMState:
        """New ``(hidden, cell)`` from input ``x`` (N, C, H, W); ``state=None`` is zeros."""
        if state is None:
            zeros = _zero_state(x, self.hidden_channels)
            state = (zeros, zeros)
        hidden, cell = state
        gates = self.gates(torch.cat([x, hidden], dim=1))
        in_gate, remember_gate, out_gate, cell_gate = gates.chunk(4, dim=1)
        in_gate = torch.sigmoid(in_gate)
        remember_gate = torch.sigmoid(remember_gate)
        out_gate = torch.sigmoid(out_gate)
        cell_gate = torch.tanh(cell_gate)
        cell = remember_gate * cell + in_gate * cell_gate
        hidden = out_gate * torch.tanh(cell)
        return hidden, cell
