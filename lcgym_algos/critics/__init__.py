"""Critics trained on D_G and frozen: captioner μ_φ, reward model R_φ, classifier C_φ.

Each kind registers itself in its module (:func:`~.registry.register_critic`); importing this
package registers the built-in ones.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from lcgym.core.task import get_task
from lcgym_algos.critics.base import Critic, CriticConfig, Targets, holdout_split, take
from lcgym_algos.critics.captioner import Captioner, CaptionerConfig
from lcgym_algos.critics.classifier import ClassifierConfig, ClassifierCritic
from lcgym_algos.critics.registry import (
    CriticSpec,
    UnknownCriticError,
    critic_kinds,
    critic_spec,
    learners_using,
    register_critic,
)
from lcgym_algos.critics.reward import RewardConfig, RewardCritic


def make_critic(
    config: CriticConfig,
    task: str,
    labels: list[str],
    generator: torch.Generator,
    extra: dict[str, Any] | None = None,
) -> Critic:
    """Build (untrained) the critic of ``config`` for ``task``.

    The registered builder of ``config.kind`` makes it; with ``config.features`` the critic
    takes the task's ``critic_features`` as extra inputs.
    """
    spec = get_task(task)
    features = None
    if config.features:
        if spec.critic_features is None:
            raise ValueError(f"critic.features is on but task {spec.name!r} declares none")
        features = spec.critic_features
    kind = critic_spec(config.kind)
    if not isinstance(config, kind.config_cls):
        raise ValueError(
            f"critic kind {config.kind!r} needs a {kind.config_cls.__name__}, "
            f"got a {type(config).__name__}"
        )
    return kind.build(config, spec, labels, generator, extra or {}, features)


def critic_state(critic: Critic) -> dict[str, Any]:
    """Weights and extra state (e.g. a tokenizer) of a trained critic."""
    return {"weights": critic.state_dict(), "extra": critic.extra_state()}


def critic_from_state(
    config: CriticConfig, task: str, state: dict[str, Any], device: torch.device | str = "cpu"
) -> Critic:
    """A frozen critic rebuilt for ``config`` from :func:`critic_state`."""
    critic = make_critic(config, task, [], torch.Generator().manual_seed(0), state["extra"])
    critic.load_state_dict(state["weights"])
    critic.to(device)
    critic.freeze()
    return critic


def save_critic(critic: Critic, path: str | Path) -> None:
    """Write a trained critic's state to ``path`` (atomic)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    torch.save(critic_state(critic), tmp)
    tmp.replace(path)


def load_critic(
    config: CriticConfig, task: str, path: str | Path, device: torch.device | str = "cpu"
) -> Critic:
    """A frozen critic from :func:`save_critic`, rebuilt for ``config``."""
    state = torch.load(path, map_location=device, weights_only=False)
    return critic_from_state(config, task, state, device)


__all__ = [
    "Captioner",
    "CaptionerConfig",
    "ClassifierConfig",
    "ClassifierCritic",
    "Critic",
    "CriticConfig",
    "CriticSpec",
    "RewardConfig",
    "RewardCritic",
    "Targets",
    "UnknownCriticError",
    "critic_from_state",
    "critic_kinds",
    "critic_spec",
    "critic_state",
    "holdout_split",
    "learners_using",
    "load_critic",
    "make_critic",
    "register_critic",
    "save_critic",
    "take",
]
