"""Model builders and the name -> builder registry behind :func:`ramnet.build_model`.

Names (docs/DESIGN.md): ``"ramnet"``, ``"e"``, ``"i"``, ``"ei"``, ``"ei-ff"``. Every builder is
keyword-only; ``base_channels`` and ``num_encoders`` make small profiles possible. The arguments a
model was built with are kept on it as ``model.build_options`` (with ``"name"``), so a checkpoint
can rebuild it (:mod:`ramnet.checkpoint`).
"""

from collections.abc import Callable
from typing import Any

from torch import nn

from ramnet.baselines import FeedForwardUNet, RecurrentUNet
from ramnet.ramnet import RAMNet

__all__ = ["MODELS", "build_model", "list_models"]


def _ramnet(**options: Any) -> nn.Module:
    return RAMNet(**options)


def _recurrent(mode: str) -> Callable[..., nn.Module]:
    def build(**options: Any) -> nn.Module:
        return RecurrentUNet(mode, **options)

    build.__name__ = f"_baseline_{mode}"
    return build


def _ei_ff(**options: Any) -> nn.Module:
    return FeedForwardUNet(**options)


#: name -> builder (paper names: RAM Net, E, I, E+I, E+I no recurrency).
MODELS: dict[str, Callable[..., nn.Module]] = {
    "ramnet": _ramnet,
    "e": _recurrent("e"),
    "i": _recurrent("i"),
    "ei": _recurrent("ei"),
    "ei-ff": _ei_ff,
}


def list_models() -> list[str]:
    """Registered model names."""
    return list(MODELS)


def build_model(name: str, **options: Any) -> nn.Module:
    """Build a model by name.

    Args:
        name: ``"ramnet"``, ``"e"``, ``"i"``, ``"ei"`` or ``"ei-ff"``.
        **options: keyword arguments of the model class, e.g. ``base_channels=32``,
            ``num_encoders=3``, ``num_residual_blocks=2``, ``num_bins=5``, ``kernel_size=5``.

    Raises:
        ValueError: unknown name. TypeError: an option the model does not take.
    """
    try:
        builder = MODELS[name]
    except KeyError:
        raise ValueError(f"unknown model {name!r}; choose one of {list_models()}") from None
    try:
        model = builder(**options)
    except TypeError as exc:
        raise TypeError(f"build_model({name!r}): {exc}") from None
    model.build_options = {"name": name, **options}
    return model
