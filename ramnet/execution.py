"""Where and how a model runs: the device, the precision and the memory format, the same for
training and evaluation.

* device ``"auto"``: CUDA when torch sees a GPU, else the CPU (:func:`resolve_device`);
* precision ``"bf16"``: ``torch.autocast`` to bfloat16 (convolutions and matrix products in bf16,
  8 bits of mantissa; reductions stay float32). bf16 has float32's range, so unlike fp16 it needs
  no loss scaling. The caller computes losses and metrics in float32 from ``predictions.float()``;
* channels-last: weights (and so every activation, which convolutions return in their weights'
  format) stored NHWC, the layout of the fastest cuDNN and oneDNN convolution kernels. The same
  numbers in another order: predictions agree with NCHW ones to float rounding
  (tests/test_ramnet_execution.py).
"""

from contextlib import AbstractContextManager
from typing import Union

import torch
from torch import nn

from ramnet.names import PRECISIONS

__all__ = ["resolve_device", "autocast", "place_model", "PRECISIONS"]

#: precision -> the type autocast computes in (None: no autocast)
_AUTOCAST_DTYPE: dict[str, "torch.dtype | None"] = dict(zip(PRECISIONS, (None, torch.bfloat16), strict=True))


def resolve_device(device: Union[str, torch.device] = "auto") -> torch.device:
    """``device`` as a torch device; ``"auto"``: ``cuda`` when torch sees a GPU, else ``cpu``.

    Raises:
        ValueError: ``cuda`` asked for where torch sees no GPU (none here, or a CPU-only torch).
    """
    if str(device) == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {device}: torch sees no CUDA GPU (none here, or a CPU-only torch); use cpu or auto")
    return device


def autocast(device: torch.device, precision: str) -> AbstractContextManager:
    """The context a forward pass runs in: bf16 autocast on ``device`` for ``"bf16"``, nothing for ``"fp32"``.

    Raises:
        ValueError: an unknown precision.
    """
    if precision not in _AUTOCAST_DTYPE:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    dtype = _AUTOCAST_DTYPE[precision]
    return torch.autocast(device.type, dtype=dtype, enabled=dtype is not None)


def place_model(model: nn.Module, device: torch.device, *, channels_last: bool = False) -> nn.Module:
    """``model`` moved to ``device``, its 4-d weights stored channels-last if asked (in place; returned)."""
    model.to(device)
    return model.to(memory_format=torch.channels_last) if channels_last else model
