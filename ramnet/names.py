"""The names of the paper's models, in the order of its figures: the registry's keys.

A module of its own, free of torch, so that a command line can list the models (``benchmark run
--help``) without loading the networks. :mod:`ramnet.registry` maps each name to its builder.
"""

__all__ = ["MODEL_NAMES"]

#: RAM Net, E, I, E+I, E+I no recurrency (paper Sec. IV-B).
MODEL_NAMES: tuple[str, ...] = ("ramnet", "e", "i", "ei", "ei-ff")
