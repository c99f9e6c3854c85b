"""The exceptions eventsim raises for bad input.

Each one subclasses the builtin a caller would naturally catch as well, so ``except ValueError``
keeps working. Messages name the file or argument, what was wrong with it, and the fix.
The command line turns any of them into one line on stderr and exit status 2.
"""

__all__ = ["EventsimError", "ConfigError", "FormatError", "SceneError", "GLUnavailableError"]


class EventsimError(Exception):
    """Base class of every error eventsim reports to users."""


class ConfigError(EventsimError, ValueError):
    """An argument or configuration value is out of range."""


class FormatError(EventsimError, ValueError):
    """A file is missing, truncated, foreign, or does not match its schema."""


class SceneError(EventsimError, ValueError):
    """A town or scene cannot be built as asked (unknown town, bad layout)."""


class GLUnavailableError(EventsimError, RuntimeError):
    """No off-screen OpenGL context could be created."""
