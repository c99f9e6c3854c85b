"""Model builders and the name -> builder registry behind :func:`ramnet.build_model`.

The one list of model names (the paper's models, README.md "Benchmark"): ``"ramnet"``, ``"e"``,
``"i"``, ``"ei"``, ``"ei-ff"``, in that order. Every builder is keyword-only; ``base_channels`` and
``num_encoders`` make small profiles possible. The arguments a model was built with are kept on it
as ``model.build_options`` (with ``"name"``), so a checkpoint can rebuild it
(:mod:`ramnet.checkpoint`) and the benchmark can look up how to feed it by name
(:func:`model_name`), not by its type.
"""

from collections.abc import Callable
from typing import Any

from torch import nn

from ramnet.baselines import FeedForwardUNet, RecurrentUNet
from ramnet.names import MODEL_NAMES
from ramnet.ramnet import RAMNet

__all__ = ["MODELS", "build_model", "build_options", "list_models", "model_name"]


def _ramnet(**options: Any) -> nn.Module:
    return RAMNet(**options)


def _recurrent(mode: str) -> Callable[..., nn.Module]:
    def build(**options: Any) -> nn.Module:
        return RecurrentUNet(mode, **options)

    build.__name__ = f"_baseline_{mode}"
    return build


def _ei_ff(**options: Any) -> nn.Module:
    return FeedForwardUNet(**options)


#: name -> builder, in the order of :data:`ramnet.names.MODEL_NAMES` (RAM Net, E, I, E+I, E+I no recurrency).
MODELS: dict[str, Callable[..., nn.Module]] = dict(
    zip(MODEL_NAMES, (_ramnet, _recurrent("e"), _recurrent("i"), _recurrent("ei"), _ei_ff), strict=True)
)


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


def build_options(model: nn.Module) -> dict[str, Any]:
    """The arguments ``model`` was built with, ``"name"`` included (kept by :func:`build_model`).

    Raises:
        ValueError: ``model`` was not built by :func:`build_model`.
    """
    options = getattr(model, "build_options", None)
    if options is None:
        raise ValueError(f"{type(model).__name__} has no build_options: build it with ramnet.build_model(name, ...)")
    return options


def model_name(model: nn.Module) -> str:
    """The registry name ``model`` was built under, e.g. ``"ei"``.

    Raises:
        ValueError: ``model`` was not built by :func:`build_model`.
    """
    return build_options(model)["name"]
