"""Learners by name: :func:`make_learner` (fresh, resolved config) and :func:`load_learner`."""

from __future__ import annotations

import json
import pickle
import warnings
from pathlib import Path
from typing import Any

import torch

from lcgym.utils import file_sha256
from lcgym_algos.base import MODEL_CHECKSUM_KEY, Learner
from lcgym_algos.config import CONFIG_VERSION, record_overrides, resolve_config
from lcgym_algos.registry import learner_spec


class UncheckedModelWarning(UserWarning):
    """A saved learner from before checksums were recorded: loaded without verification."""


def make_learner(name: str, **overrides: Any) -> Learner:
    """A fresh learner of algorithm ``name`` (e.g. ``"lc-bc"``) with config overrides (its
    fields and the run settings: ``steps``, ``epochs``, ``eval_every``, ...)."""
    config, run, _ = resolve_config(name, layers=[("overrides", overrides)])
    return learner_spec(name).learner_cls(config, name=name, run=run)


def read_saved_config(directory: Path) -> dict[str, Any]:
    """The ``config.json`` of a :meth:`Learner.save` folder, checked for its shape and
    version (FileNotFoundError / ValueError saying what is wrong)."""
    meta_path = directory / "config.json"
    if not meta_path.exists():
        raise FileNotFoundError(f"no saved learner in {directory} (config.json missing)")
    try:
        meta = json.loads(meta_path.read_text())
    except ValueError:
        raise ValueError(
            f"{meta_path} is not valid JSON (truncated?); re-save the learner"
        ) from None
    if not isinstance(meta, dict) or not isinstance(meta.get("config"), dict):
        raise ValueError(
            f"{meta_path} is not written by Learner.save (a JSON {type(meta).__name__}, not an "
            "object with 'algorithm' and 'config'); re-save the learner"
        )
    version = meta.get("config_version")
    if version != CONFIG_VERSION:
        raise ValueError(
            f"{directory} was saved with config version {version}; this lcgym_algos reads "
            f"version {CONFIG_VERSION}. Re-train or load it with the lcgym_algos that wrote it."
        )
    return meta


def verify_weights(weights: Path, meta: dict[str, Any]) -> None:
    """``weights`` has the sha256 that ``config.json`` recorded at save time (ValueError if
    not); a save from before checksums loads unverified, with an :class:`UncheckedModelWarning`."""
    recorded = meta.get(MODEL_CHECKSUM_KEY)
    if recorded is None:
        warnings.warn(
            f"{weights.parent} has no {MODEL_CHECKSUM_KEY} (saved before checksums): loaded "
            "unverified; re-save it to add one",
            UncheckedModelWarning,
            stacklevel=3,
        )
    elif file_sha256(weights) != recorded:
        raise ValueError(
            f"{weights} does not match the sha256 recorded at save time in config.json "
            "(changed or corrupted since); re-save or re-train the learner"
        )


def load_learner(directory: str | Path, device: str | None = None) -> Learner:
    """Restore a learner saved with :meth:`Learner.save` (config, weights, normalizer),
    verifying the weights' checksum."""
    directory = Path(directory)
    meta = read_saved_config(directory)
    name = meta.get("algorithm", "")
    config = record_overrides(name, meta["config"])
    if device is not None:
        config["device"] = device
    learner = make_learner(name, **config)
    weights = directory / "model.pt"
    if weights.is_file():  # before unpickling: a changed file is never loaded
        verify_weights(weights, meta)
    try:
        state = torch.load(weights, map_location=learner.device, weights_only=False)
        learner.load_state(state)  # another learner's weights: a ValueError naming both
    except FileNotFoundError:
        raise FileNotFoundError(f"{weights} is missing; re-save the learner") from None
    except (RuntimeError, EOFError, KeyError, AttributeError, pickle.UnpicklingError) as err:
        raise ValueError(
            f"{weights} is unreadable ({err.__class__.__name__}: truncated or not written by "
            "Learner.save); re-save or re-train the learner"
        ) from None
    learner.step = int(meta.get("step", 0))
    for module in learner.modules().values():
        module.eval()
    return learner
