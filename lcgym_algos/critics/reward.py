"""Reward model R_φ (the LC-*-reward baselines): MLP(s, a) → r, MSE to the label reward."""

from __future__ import annotations

import dataclasses

import torch

from lcgym_algos.critics.base import Critic, CriticConfig, FeatureFn, Targets
from lcgym_algos.data import TransitionData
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
    """

    kind: str = "reward"
    hidden: tuple[int, ...] = (256, 256, 256)
    activation: str = "relu"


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
        return {"reward": data.label_reward}

    def predict(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """R_φ(s, a), shape (B,), of normalised ``obs`` (B, O) and ``action`` (B, A)."""
        return self.net(self.inputs(obs, action)).squeeze(-1)

    def loss(self, obs: torch.Tensor, action: torch.Tensor, targets: Targets) -> torch.Tensor:
        return (self.predict(obs, action) - targets["reward"]) ** 2
