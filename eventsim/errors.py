"""The exceptions eventsim raises for bad input, and the world's that it reports the same way.

Each one subclasses the builtin a caller would naturally catch as well, so ``except ValueError``
keeps working. Messages name the file or argument, what was wrong with it, and the fix.
The command line turns any of :data:`USER_ERRORS` into one line on stderr and exit status 2.

scenes raises its own errors (``scenes.errors``): the world does not know the generator that
renders it. They are re-exported here, the very classes, so ``from eventsim.errors import
SceneError`` catches what ``scenes.build_scene`` raises.
"""

from scenes.errors import SceneConfigError, SceneError, ScenesError

__all__ = [
    "EventsimError",
    "ConfigError",
    "FormatError",
    "GLUnavailableError",
    "ScenesError",
    "SceneError",
    "SceneConfigError",
    "USER_ERRORS",
]


class EventsimError(Exception):
    """Base class of every error eventsim reports to users."""


class ConfigError(EventsimError, ValueError):
    """An argument or configuration value is out of range."""


class FormatError(EventsimError, ValueError):
    """A file is missing, truncated, foreign, or does not match its schema."""


class GLUnavailableError(EventsimError, RuntimeError):
    """No off-screen OpenGL context could be created."""


# What a user can fix (a bad option, file or town): reported as one line, never as a traceback.
USER_ERRORS: tuple[type[Exception], ...] = (EventsimError, ScenesError)
