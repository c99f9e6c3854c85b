"""Checkpoints that rebuild themselves: weights, build options and the depth encoding.

The depth encoding (Dmax, alpha) fixes what the network's output means, so it is stored with every
checkpoint (the released ``test.py`` re-derived alpha from a default and silently used 5.7 for a
model trained with another value).
"""

from pathlib import Path
from typing import Any, Optional

import torch
from torch import nn

from ramnet.registry import build_model, build_options
from ramnet.representations import DepthEncoding

__all__ = ["save_checkpoint", "load_checkpoint"]

_FORMAT = "ramnet-checkpoint/1"


def save_checkpoint(path: Path, model: nn.Module, *, depth_encoding: DepthEncoding, extra: Optional[dict[str, Any]] = None) -> None:
    """Write ``model`` (built by :func:`ramnet.build_model`) with its options and depth encoding."""
    torch.save(
        {
            "format": _FORMAT,
            "build_options": dict(build_options(model)),
            "depth_encoding": depth_encoding.to_dict(),
            "state_dict": model.state_dict(),
            "extra": dict(extra or {}),
        },
        Path(path),
    )


def load_checkpoint(path: Path, *, map_location: Any = "cpu") -> tuple[nn.Module, DepthEncoding, dict[str, Any]]:
    """Rebuild the model from ``path``; returns (model, depth encoding, extra)."""
    data = torch.load(Path(path), map_location=map_location, weights_only=True)
    if not isinstance(data, dict) or data.get("format") != _FORMAT:
        raise ValueError(f"{path}: not a ramnet checkpoint (expected format {_FORMAT!r})")
    options = dict(data["build_options"])
    model = build_model(options.pop("name"), **options)
    model.load_state_dict(data["state_dict"])
    return model, DepthEncoding.from_dict(data["depth_encoding"]), data["extra"]
