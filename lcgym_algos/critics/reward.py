"""Reward model R_φ (the LC-*-reward baselines): MLP(s, a) → r, MSE to the label reward."""

from __future__ import annotations

import dataclasses

import torch

from lcgym_algos.critics.base import Critic, CriticConfig, Targets
from lcgym_algos.data import TransitionData
from lcgym_algos.nets import mlp


@dataclasses.dataclass
class RewardConfig(CriticConfig):
    """R_φ hyperparameters (paper: [256, 256, 256] ReLU, batch 256, lr 1e-4 for LC-BC-reward).

    Attributes:
        hidden: hidden layer sizes.
        activation: hidden activation.
    """

    kind: str = "reward"
    hidden: tuple[int, ...] = (256, 256, 256)
    activation: str = "relu"


class RewardCritic(Critic):
    """Per-sample loss ‖R_φ(s, a) − r‖² (Eq. of L_R)."""

    config: RewardConfig

    def __init__(self, config: RewardConfig, obs_dim: int, act_dim: int) -> None:
        super().__init__(config, obs_dim, act_dim)
        self.net = mlp(obs_dim + act_dim, config.hidden, 1, config.activation)

    def targets(self, data: TransitionData) -> Targets:
        return {"reward": data.label_reward}

    def predict(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """R_φ(s, a), shape (B,)."""
        return self.net(torch.cat([obs, action], dim=-1)).squeeze(-1)

    def loss(self, obs: torch.Tensor, action: torch.Tensor, targets: Targets) -> torch.Tensor:
        return (self.predict(obs, action) - targets["reward"]) ** 2
