"""Checkpoints that rebuild themselves: weights, build options and the depth encoding.

The depth encoding (Dmax, alpha) fixes what the network's output means, so it is stored with every
checkpoint (the released ``test.py`` re-derived alpha from a default and silently used 5.7 for a
model trained with another value).

Every file here is a plain dict of tensors and numbers (:func:`save_state`, :func:`load_state`):
written whole or not at all, so a full disk or a kill never leaves a half-written checkpoint, and
read with ``weights_only=True``, so a damaged or foreign file is a :class:`FormatError` that names
it, whatever torch's reader happened to raise.
"""

import io
import warnings
from pathlib import Path
from typing import Any, Optional

import torch
from torch import nn

from eventsim.errors import FormatError
from eventsim.formats.manifest import atomic_write_bytes
from ramnet.registry import build_model, build_options
from ramnet.representations import DepthEncoding

__all__ = ["save_checkpoint", "load_checkpoint", "save_state", "load_state"]

_FORMAT = "ramnet-checkpoint/1"
_FIX = "write it again"


def save_state(path: Path, state: dict[str, Any]) -> None:
    """``torch.save`` of ``state`` to ``path`` through a temporary name and a rename.

    It is serialised in memory first: written by :func:`eventsim.formats.manifest.atomic_write_bytes`,
    a full disk is an OSError that says so (``torch.save`` to a file reports an internal RuntimeError).

    Raises:
        OSError: the file could not be written; the previous one, if any, is left as it was.
    """
    buffer = io.BytesIO()
    torch.save(state, buffer)
    atomic_write_bytes(Path(path), buffer.getvalue())


def load_state(path: Path, *, map_location: Any = "cpu", fix: str = _FIX) -> dict[str, Any]:
    """The dict :func:`save_state` wrote to ``path``; ``fix`` ends the error message (the caller knows the remedy).

    Raises:
        FormatError: the file is missing, truncated, or not a torch file of plain tensors and numbers.
    """
    path = Path(path)
    if not path.is_file():
        raise FormatError(f"{path}: {'a folder, not a file' if path.is_dir() else 'missing'}; {fix}")
    try:
        with warnings.catch_warnings():  # a foreign pickle draws a protocol warning before the error that matters
            warnings.simplefilter("ignore", UserWarning)
            state = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch's reader raises RuntimeError, EOFError, KeyError, UnpicklingError, OSError...
        raise FormatError(f"{path}: not a readable checkpoint ({_reason(exc)}: truncated, damaged or not a torch file); {fix}") from exc
    if not isinstance(state, dict):
        raise FormatError(f"{path}: holds a {type(state).__name__}, not a checkpoint dict; {fix}")
    return state


def _reason(exc: Exception) -> str:
    """What torch's reader said, in a few words: its first sentence, or the exception's name where it said nothing useful."""
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror
    sentence = str(exc).split("\n", 1)[0].split(". ", 1)[0]
    return sentence if " " in sentence else type(exc).__name__


def save_checkpoint(path: Path, model: nn.Module, *, depth_encoding: DepthEncoding, extra: Optional[dict[str, Any]] = None) -> None:
    """Write ``model`` (built by :func:`ramnet.build_model`) with its options and depth encoding, whole or not at all."""
    save_state(Path(path), {
        "format": _FORMAT,
        "build_options": dict(build_options(model)),
        "depth_encoding": depth_encoding.to_dict(),
        "state_dict": model.state_dict(),
        "extra": dict(extra or {}),
    })


def load_checkpoint(path: Path, *, map_location: Any = "cpu", fix: str = _FIX) -> tuple[nn.Module, DepthEncoding, dict[str, Any]]:
    """Rebuild the model from ``path``; returns (model, depth encoding, extra). ``fix`` ends an error message.

    Raises:
        FormatError: the file is unreadable (see :func:`load_state`) or not a ramnet checkpoint.
    """
    data = load_state(path, map_location=map_location, fix=fix)
    if data.get("format") != _FORMAT:
        raise FormatError(f"{path}: not a ramnet checkpoint (expected format {_FORMAT!r}); {fix}")
    options = dict(data["build_options"])
    model = build_model(options.pop("name"), **options)
    model.load_state_dict(data["state_dict"])
    return model, DepthEncoding.from_dict(data["depth_encoding"]), data["extra"]
