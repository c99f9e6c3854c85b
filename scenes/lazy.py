"""Package members that load on first use (PEP 562), for packages whose members import heavy libraries.

A package lists ``name -> module`` and installs the two functions this returns as its module-level
``__getattr__`` and ``__dir__``; ``import package`` then costs only the package's light modules, and
``package.name`` imports its module once and caches the member in the package's namespace. It lives
in scenes, the bottom of the import order (docs/ARCHITECTURE.md), so that every package can use it.
"""

from importlib import import_module
from typing import Any, Callable

__all__ = ["lazy_members"]


def lazy_members(package: str, namespace: dict[str, Any], table: dict[str, str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for ``package`` (its ``globals()`` is ``namespace``) serving ``table``'s members."""

    def __getattr__(name: str) -> Any:
        if name not in table:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(import_module(table[name]), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(table))

    return __getattr__, __dir__
