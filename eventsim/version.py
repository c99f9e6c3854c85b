"""The installed version of eventsim, in a module of its own.

The formats stamp it into every manifest; importing it from here rather than from the package's
face keeps ``eventsim.formats`` from depending on ``eventsim/__init__.py``.
"""

from importlib.metadata import PackageNotFoundError, version as _version

__all__ = ["__version__"]

try:
    __version__ = _version("eventsim")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"
