"""The exceptions scenes raises for bad input.

The world knows nothing of the generator that renders it, so scenes has its own errors;
``eventsim.errors`` includes them in its hierarchy and the ``eventsim`` command line reports any
:class:`ScenesError` as one line on stderr. Each one also subclasses ``ValueError``, so ``except
ValueError`` keeps working. Messages name the argument, what was wrong with it, and the fix.
"""

__all__ = ["ScenesError", "SceneError", "SceneConfigError"]


class ScenesError(Exception):
    """Base class of every error scenes raises, so a caller can catch the world's errors in one clause."""


class SceneError(ScenesError, ValueError):
    """A town or scene cannot be built as asked (unknown town, bad split or layout)."""


class SceneConfigError(ScenesError, ValueError):
    """A scene configuration value (e.g. a ``CameraConfig`` field) is out of range."""
