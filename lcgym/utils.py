"""Small helpers shared across lcgym."""

from __future__ import annotations

import importlib.util


class MissingDependencyError(ImportError):
    """An optional dependency is not installed; the message carries the install line."""


def require(module: str, install: str) -> None:
    """Raise :class:`MissingDependencyError` naming ``pip install <install>`` if absent."""
    if importlib.util.find_spec(module) is None:
        raise MissingDependencyError(
            f"this feature needs the Python package {module!r}: pip install '{install}'"
        )
