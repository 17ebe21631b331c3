"""Reward model R_φ (the LC-*-reward baselines): MLP(s, a) → r, MSE to the label reward."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import torch

from lcgym.core.critique import LabelSchema
from lcgym.core.task import Task
from lcgym_algos.critics.base import Critic, CriticConfig, FeatureFn, Targets
from lcgym_algos.critics.registry import register_critic
from lcgym_algos.critics.report import chunks
from lcgym_algos.data import TransitionData
from lcgym_algos.init import init_weights
from lcgym_algos.nets import mlp


@dataclasses.dataclass
class RewardConfig(CriticConfig):
    """R_φ hyperparameters (paper: [256, 256, 256] ReLU, batch 256, lr 1e-4 for LC-BC-reward).

    Attributes:
        hidden: hidden layer sizes.
        activation: hidden activation.

    The training recipe (``holdout``, ``schedule``, ``warmup_steps``, ``eval_every``,
    ``patience``, ``features``) is :class:`~lcgym_algos.critics.base.CriticConfig`'s; the
    defaults are the paper's (all of D_G, constant lr, fixed epochs, no task features).
    ``components``: the target r = ±1 (<A>) + progress (<T>) keeps the parts named; <M> is
    never in r, so it is ignored, and ``"M"`` alone is refused.
    """

    kind: str = "reward"
    hidden: tuple[int, ...] = (256, 256, 256)
    activation: str = "relu"

    def check(self, prefix: str = "critic.") -> None:
        """Also: ``components`` names <T> or <A> (the parts of the label reward)."""
        super().check(prefix)
        if not set(self.components) & set("TA"):
            raise ValueError(
                f"{prefix}components={self.components!r}: the reward model's target "
                "±1 (<A>) + progress (<T>) has no <M> part; name T or A"
            )


class RewardCritic(Critic):
    """Per-sample loss ‖R_φ(s, a) − r‖² (Eq. reward_model_objective; the policy's L_R,
    Eqs. policy_reward_loss / expert_reward_loss, at the policy's and the expert's action)."""

    config: RewardConfig

    def __init__(
        self,
        config: RewardConfig,
        obs_dim: int,
        act_dim: int,
        features: FeatureFn | None = None,
    ) -> None:
        super().__init__(config, obs_dim, act_dim, features)
        self.net = mlp(self.input_dim, config.hidden, 1, config.activation)

    def targets(self, data: TransitionData) -> Targets:
        """The label reward r = ±1 (<A>) + progress (<T>), of ``config.components``' parts."""
        parts = self.config.components
        if "T" in parts and "A" in parts:
            return {"reward": data.label_reward}
        sign = 2.0 * data.codes[:, 1].to(data.label_reward.dtype) - 1.0
        return {"reward": sign if "A" in parts else data.label_reward - sign}

    def predict(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """R_φ(s, a), shape (B,), of normalised ``obs`` (B, O) and ``action`` (B, A)."""
        return self.net(self.inputs(obs, action)).squeeze(-1)

    def loss(self, obs: torch.Tensor, action: torch.Tensor, targets: Targets) -> torch.Tensor:
        return (self.predict(obs, action) - targets["reward"]) ** 2


def _build(
    config: RewardConfig,
    task: Task,
    labels: list[str],
    generator: torch.Generator,
    extra: dict[str, Any],
    features: FeatureFn | None,
) -> RewardCritic:
    del labels, extra
    return init_weights(RewardCritic(config, task.obs_dim, task.act_dim, features), generator)


def reward_threshold(schema: LabelSchema) -> float:
    """Halfway between the largest bad and the smallest good label reward (±1 + progress)."""
    progress = [s.progress for s in schema.stages]
    return 0.5 * ((-1.0 + max(progress)) + (1.0 + min(progress)))


def _scores(
    critic: RewardCritic,
    obs: torch.Tensor,
    action: torch.Tensor,
    data: TransitionData,
    task: Task,
    chunk: int,
    max_generate: int,
) -> dict[str, Any]:
    """<A>: R_φ(s, a) above :func:`reward_threshold`; <T>: the stage whose label reward is
    nearest the score, given the predicted <A>."""
    del max_generate
    score = torch.cat([critic.predict(obs[i], action[i]) for i in chunks(len(data), chunk)])
    score = score.cpu().numpy()
    a_pred = (score > reward_threshold(task.schema)).astype(np.int64)
    progress = np.array([s.progress for s in task.schema.stages])
    sign = np.where(a_pred == 1, 1.0, -1.0)
    t_pred = np.abs(score[:, None] - (sign[:, None] + progress[None])).argmin(1)
    return {"a_score": score, "a_pred": a_pred, "t_pred": t_pred}


register_critic("reward", RewardConfig, _build, scores=_scores)
