"""Names a command line lists without loading torch: the paper's models and the precisions.

A module of its own, free of torch, so that ``benchmark run --help`` lists them without loading
the networks. :mod:`ramnet.registry` maps each model name to its builder, :mod:`ramnet.execution`
each precision to its autocast type.
"""

__all__ = ["MODEL_NAMES", "PRECISIONS"]

#: RAM Net, E, I, E+I, E+I no recurrency (paper Sec. IV-B), in the order of its figures: the registry's keys.
MODEL_NAMES: tuple[str, ...] = ("ramnet", "e", "i", "ei", "ei-ff")

#: how a model computes (:func:`ramnet.execution.autocast`): full float32, or bfloat16 autocast.
PRECISIONS: tuple[str, ...] = ("fp32", "bf16")
