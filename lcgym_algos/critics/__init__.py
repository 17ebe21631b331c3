"""Critics trained on D_G and frozen: captioner μ_φ, reward model R_φ, classifier C_φ."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from lcgym.core.task import get_task
from lcgym_algos.critics.base import Critic, CriticConfig, Targets, holdout_split, take
from lcgym_algos.critics.captioner import Captioner, CaptionerConfig
from lcgym_algos.critics.classifier import ClassifierConfig, ClassifierCritic
from lcgym_algos.critics.reward import RewardConfig, RewardCritic
from lcgym_algos.init import init_weights


def make_critic(
    config: CriticConfig,
    task: str,
    labels: list[str],
    generator: torch.Generator,
    extra: dict[str, Any] | None = None,
) -> Critic:
    """Build (untrained) the critic of ``config`` for ``task``.

    With ``config.features`` the critic (captioner, reward model, classifier) takes the
    task's ``critic_features`` as extra inputs.
    """
    spec = get_task(task)
    extra = extra or {}
    features = None
    if config.features:
        if spec.critic_features is None:
            raise ValueError(f"critic.features is on but task {spec.name!r} declares none")
        features = spec.critic_features
    if isinstance(config, CaptionerConfig):
        return Captioner.create(
            config,
            spec.obs_dim,
            spec.act_dim,
            labels,
            generator,
            extra.get("tokenizer_json"),
            features,
        )
    if isinstance(config, ClassifierConfig):
        classes = config.classes or tuple(len(h.classes) for h in spec.schema.heads)
        critic = ClassifierCritic(config, spec.obs_dim, spec.act_dim, classes, features)
        return init_weights(critic, generator)
    if isinstance(config, RewardConfig):
        critic = RewardCritic(config, spec.obs_dim, spec.act_dim, features)
        return init_weights(critic, generator)
    raise ValueError(f"unknown critic config {type(config).__name__}")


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
    "RewardConfig",
    "RewardCritic",
    "Targets",
    "critic_from_state",
    "critic_state",
    "holdout_split",
    "load_critic",
    "make_critic",
    "save_critic",
    "take",
]
