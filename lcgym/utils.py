"""Small helpers shared across lcgym."""

from __future__ import annotations

import hashlib
import importlib.util
from pathlib import Path

import numpy as np


class MissingDependencyError(ImportError):
    """An optional dependency is not installed; the message carries the install line."""


def require(module: str, install: str) -> None:
    """Raise :class:`MissingDependencyError` naming ``pip install <install>`` if absent."""
    if importlib.util.find_spec(module) is None:
        raise MissingDependencyError(
            f"this feature needs the Python package {module!r}: pip install '{install}'"
        )


class RenderDeviceError(OSError):
    """Frames were asked for but the simulator's renderer has no device here; says what to
    install."""


class MissingCheckpointError(FileNotFoundError):
    """A committed expert checkpoint is missing; the message says how to make it."""


def load_checkpoint(path: Path, what: str, remedy: str) -> dict[str, np.ndarray]:
    """The arrays of an expert's ``.npz`` checkpoint, or :class:`MissingCheckpointError`
    naming ``what`` and the ``remedy`` (the command that writes it)."""
    if not path.exists():
        raise MissingCheckpointError(f"{what} checkpoint {path} not found; {remedy}")
    with np.load(path) as data:
        return {key: data[key] for key in data.files}


def file_sha256(path: Path) -> str:
    """The sha256 hex digest of a file's bytes (read in 1 MiB blocks)."""
    digest = hashlib.sha256()
    with open(path, "rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
