"""Learners by name: :func:`make_learner` (fresh, resolved config) and :func:`load_learner`."""

from __future__ import annotations

import json
import pickle
from pathlib import Path
from typing import Any

import torch

from lcgym_algos.base import Learner
from lcgym_algos.config import CONFIG_VERSION, flatten, make_config
from lcgym_algos.registry import learner_spec


def make_learner(name: str, **overrides: Any) -> Learner:
    """A fresh learner of algorithm ``name`` (e.g. ``"lc-bc"``) with config overrides."""
    config = make_config(name, **overrides)
    return learner_spec(name).learner_cls(config, name=name)


def load_learner(directory: str | Path, device: str | None = None) -> Learner:
    """Restore a learner saved with :meth:`Learner.save` (config, weights, normalizer)."""
    directory = Path(directory)
    meta_path = directory / "config.json"
    if not meta_path.exists():
        raise FileNotFoundError(f"no saved learner in {directory} (config.json missing)")
    try:
        meta = json.loads(meta_path.read_text())
    except ValueError:
        raise ValueError(
            f"{meta_path} is not valid JSON (truncated?); re-save the learner"
        ) from None
    version = meta.get("config_version")
    if version != CONFIG_VERSION:
        raise ValueError(
            f"{directory} was saved with config version {version}; this lcgym_algos reads "
            f"version {CONFIG_VERSION}. Re-train or load it with the lcgym_algos that wrote it."
        )
    config = dict(meta["config"])
    if device is not None:
        config["device"] = device
    learner = make_learner(meta["algorithm"], **flatten(config))
    weights = directory / "model.pt"
    try:
        state = torch.load(weights, map_location=learner.device, weights_only=False)
        learner.load_state(state)
    except FileNotFoundError:
        raise FileNotFoundError(f"{weights} is missing; re-save the learner") from None
    except (RuntimeError, EOFError, KeyError, pickle.UnpicklingError) as err:
        raise ValueError(
            f"{weights} is unreadable ({err.__class__.__name__}: truncated or not written by "
            "Learner.save); re-save or re-train the learner"
        ) from None
    learner.step = int(meta.get("step", 0))
    for module in learner.modules().values():
        module.eval()
    return learner
