"""Checks shared by the formats' readers, the stages that validate their input and output, and ``eventsim validate``.

A reader stops at the first problem (:func:`check_strictly_increasing` raises); ``validate``
collects every problem and words its own report from the same finding (:func:`order_violation`).
A stage checks the folder it writes into before any work starts (:func:`check_writable`).
"""

import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from eventsim.errors import ConfigError, FormatError

__all__ = ["OrderViolation", "order_violation", "check_strictly_increasing", "check_writable"]


@dataclass(frozen=True)
class OrderViolation:
    """Where a time array breaks its order: how many steps do, and the first offending element."""

    count: int
    index: int  # of the offending element in the array checked
    previous: Any  # the value before it
    value: Any


def order_violation(t: np.ndarray, *, strict: bool = True, before: int | None = None) -> OrderViolation | None:
    """The steps of ``t`` that do not increase (``strict``) or that decrease (not ``strict``); None if none.

    ``before`` is the timestamp that precedes ``t`` when ``t`` is one chunk of a longer array.
    """
    t = np.asarray(t)
    full = t if before is None else np.concatenate([[before], t])
    if full.dtype.kind == "u":  # a difference of unsigned times would wrap around instead of going negative
        full = full.astype(np.int64)
    steps = np.diff(full)
    bad = np.flatnonzero(~(steps > 0) if strict else ~(steps >= 0))  # negated, so that a NaN step counts as out of order
    if not bad.size:
        return None
    first = int(bad[0])
    return OrderViolation(int(bad.size), first + 1 - (before is not None), full[first], full[first + 1])


def check_strictly_increasing(t: np.ndarray, where: str, name: str, *, before: int | None = None) -> None:
    """Raise FormatError naming ``where`` unless ``t`` strictly increases.

    ``before`` is the timestamp that precedes ``t`` when ``t`` is one chunk of a longer array;
    the index in the message is the offending element's index in ``t``.
    """
    found = order_violation(t, before=before)
    if found is not None:
        raise FormatError(f"{where}: {name} is not strictly increasing (index {found.index}: {found.previous} -> {found.value})")


def check_writable(folder: Path, fix: str) -> None:
    """Create ``folder`` if missing and check that a file can be written in it; ConfigError otherwise.

    Called before any work starts, so that a read-only folder, or a file where the folder should
    be, stops a command at once rather than after its first sequence. ``fix`` ends the message.
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"{folder}: a file is where the folder should be: {fix}")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".write-test"):
            pass
    except OSError as exc:
        raise ConfigError(f"{folder}: not writable ({exc.strerror}): {fix}") from None
