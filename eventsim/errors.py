"""The exceptions eventsim raises for bad input, and the world's that it reports the same way.

Each one subclasses the builtin a caller would naturally catch as well, so ``except ValueError``
keeps working. Messages name the file or option, what was wrong with it, and the fix.
The command line turns any of :data:`USER_ERRORS` into one line on stderr and exit status 2, and
an ``OSError`` (a full disk, a read-only folder) into one line worded by :func:`os_error_message`.

scenes raises its own errors (``scenes.errors``): the world does not know the generator that
renders it. They are re-exported here, the very classes, so ``from eventsim.errors import
SceneError`` catches what ``scenes.build_scene`` raises.
"""

import errno
import math
import numbers
import os

from scenes.errors import SceneConfigError, SceneError, ScenesError

__all__ = [
    "EventsimError",
    "ConfigError",
    "FormatError",
    "GLUnavailableError",
    "SequenceErrors",
    "ScenesError",
    "SceneError",
    "SceneConfigError",
    "USER_ERRORS",
    "os_error_message",
    "check_number",
]


class EventsimError(Exception):
    """Base class of every error eventsim reports to users."""


class ConfigError(EventsimError, ValueError):
    """An argument or configuration value is out of range."""


class FormatError(EventsimError, ValueError):
    """A file is missing, truncated, foreign, or does not match its schema."""


class GLUnavailableError(EventsimError, RuntimeError):
    """No off-screen OpenGL context could be created."""


class SequenceErrors(EventsimError):
    """Some sequences of a batch failed; every other one was finished.

    A batch command goes on past a broken sequence, so one bad folder does not leave the others
    undone; this is raised at the end. ``str()`` is one line per failed sequence (its message,
    which names the file, the problem and the fix, led by the sequence's key unless it names it),
    then a line that says what a rerun does.

    Attributes:
        failures: sequence key (``townNN/seq_NNNN``) -> its message.
        summary: what the call did for the other sequences (the stage's summary object).
    """

    def __init__(self, failures: dict[str, str], total: int, summary: object = None):
        self.failures = dict(failures)
        self.summary = summary
        lines = [message if key in message else f"{key}: {message}" for key, message in sorted(self.failures.items())]
        others = total - len(self.failures)
        done = f"; {others} other{'s are' if others > 1 else ' is'} finished" if others else ""
        lines.append(f"{len(self.failures)} of {total} sequences failed (above){done}; after fixing them, rerun the same "
                     "command: it redoes only what is not finished")
        super().__init__("\n".join(lines))


# What a user can fix (a bad option, file or town): reported as one line, never as a traceback.
USER_ERRORS: tuple[type[Exception], ...] = (EventsimError, ScenesError)

_OS_PROBLEMS = {
    errno.ENOSPC: "no space left on device: free some space (or choose a folder on another disk), then rerun the same command; what was finished is kept",
    errno.EDQUOT: "disk quota exceeded: free some space (or choose a folder on another disk), then rerun the same command; what was finished is kept",
    errno.EROFS: "read-only file system: choose a folder you can write to",
    errno.EACCES: "permission denied: choose a path you may use, or change its permissions",
    errno.EPERM: "operation not permitted: choose a path you may use, or change its permissions",
    errno.ENOENT: "no such file or folder (moved or deleted while the command ran?): check the path and rerun",
    errno.ENOTDIR: "a file is where a folder should be: move the file away or choose another path",
    errno.EISDIR: "a folder is where a file should be: move the folder away or choose another path",
    errno.EEXIST: "already exists: move it away or choose another path",
    errno.ENOTEMPTY: "folder not empty: move it away or choose another path",
}


def os_error_message(exc: OSError) -> str:
    """One line for an ``OSError``: the file it names (``exc.filename``), the problem, and the fix."""
    problem = _OS_PROBLEMS.get(exc.errno) or f"{exc.strerror or exc}: check the path and rerun"
    names = [os.fsdecode(name) if isinstance(name, (str, bytes, os.PathLike)) else str(name)
             for name in (exc.filename, exc.filename2) if name is not None]
    return f"{' -> '.join(names)}: {problem}" if names else problem


def check_number(option: str, value: object, low: float, high: float, *, unit: str = "", integer: bool = False,
                 low_open: bool = False) -> float | int:
    """``value`` if it is a finite number in [low, high] (``low_open``: (low, high]); else ConfigError.

    The validators of every configuration use it, so that infinite, NaN, huge and wrongly typed
    values all end in one message that names ``option`` as the user typed it (``--seconds``) and
    the range. ``integer``: a whole number, returned as ``int``.
    """
    if not _in_range(value, low, high, low_open) or (integer and not float(value).is_integer()):
        kind = "a whole number" if integer else "a number"
        bounds = f"{'(' if low_open else '['}{_shown(low)}, {_shown(high)}]{' ' + unit if unit else ''}"
        shown = value if isinstance(value, numbers.Real) else repr(value)
        raise ConfigError(f"{option} must be {kind} in {bounds}, got {shown}")
    return int(value) if integer else value


def _shown(bound: float) -> str:
    return str(int(bound)) if float(bound).is_integer() else f"{bound:g}"


def _in_range(value: object, low: float, high: float, low_open: bool) -> bool:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return False
    if not isinstance(value, numbers.Integral) and not math.isfinite(value):  # an int of any size is finite
        return False
    return bool(value > low if low_open else value >= low) and bool(value <= high)
