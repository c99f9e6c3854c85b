"""Schema checks shared by the formats' readers and the stages that validate their input."""

import numpy as np

from eventsim.errors import FormatError

__all__ = ["check_strictly_increasing"]


def check_strictly_increasing(t: np.ndarray, where: str, name: str, *, before: int | None = None) -> None:
    """Raise FormatError naming ``where`` unless ``t`` strictly increases.

    ``before`` is the timestamp that precedes ``t`` when ``t`` is one chunk of a longer array;
    the index in the message is the offending element's index in ``t``.
    """
    t = np.asarray(t)
    full = t if before is None else np.concatenate([[before], t])
    if full.size > 1 and not np.all(np.diff(full) > 0):
        bad = int(np.argmin(np.diff(full) > 0))
        index = bad + 1 - (before is not None)
        raise FormatError(f"{where}: {name} is not strictly increasing (index {index}: {full[bad]} -> {full[bad + 1]})")
