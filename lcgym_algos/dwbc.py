"""DWBC: discriminator-weighted behaviour cloning (Xu et al. 2022), a baseline of the paper.

A discriminator d(s, a, log π(a|s)) ∈ [0.1, 0.9] separates D_E (positive) from D_G
(unlabelled, D_G ⊇ D_E) with the positive-unlabelled loss of class prior η:

L_d = η E_E[−log d + log(1 − d)] + E_G[−log(1 − d)]

and the tanh-Gaussian policy minimises, with the discriminator's outputs held fixed,

L_π = α E_E[−log π] − E_E[−log π · (η / (d(1 − d)) + 1)] + E_G[−log π · (1/(1 − d) − 1)]

where d on D_G below 0.5 counts as 0 (those samples get no weight). log π is summed over
action dimensions in L_π; the discriminator sees it per dimension, detached, clipped to
[−10, 10] and divided by 10 (lcgym's normalisation of that input; the official code feeds
it raw). Shapes: obs (B, O) normalised, actions (B, A) in [−1, 1].

Logged: the losses and the discriminator's mean output on D_E and on D_G's expert and
non-expert steps (``d_expert``, ``d_general_expert``, ``d_general_other``) and its accuracy
at 0.5 on D_G (``d_accuracy``: expert steps above, others below) beside the expert base rate
(``d_base_rate``).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import torch
from torch import nn

from lcgym_algos.base import Learner
from lcgym_algos.config import LearnerConfig
from lcgym_algos.data import TransitionData
from lcgym_algos.fields import fraction, positive
from lcgym_algos.init import init_weights
from lcgym_algos.nets import TanhGaussianPolicy, mlp

if TYPE_CHECKING:
    from lcgym_algos.loop import Batches


@dataclasses.dataclass
class DWBCConfig(LearnerConfig):
    """DWBC (paper's tables: policy MLP as BC, discriminator branches of 128, batch 128).

    Attributes:
        hidden: hidden sizes of the policy trunk.
        activation: hidden activation of the policy.
        alpha: α, weight of the plain BC term on D_E (per task).
        eta: η, the positive class prior of the PU loss.
        disc_hidden: width of each discriminator input branch ((s, a) and log π) and of the
            layer after them (2 × this).
        disc_lr: discriminator learning rate.
        weight_decay: Adam weight decay of the policy (the official code's 1e-3).
    """

    hidden: tuple[int, ...] = (256, 256)
    activation: str = "relu"
    alpha: float = 7.5
    eta: float = fraction(0.5)
    disc_hidden: int = positive(128)
    disc_lr: float = positive(3e-4)
    weight_decay: float = 1e-3
    lr: float = positive(3e-4)


class Discriminator(nn.Module):
    """d(s, a, log π) (B, 1): one branch for (s, a), one for log π, then an MLP and a sigmoid
    clipped to [0.1, 0.9]."""

    def __init__(self, obs_dim: int, act_dim: int, width: int) -> None:
        super().__init__()
        self.sa = nn.Sequential(nn.Linear(obs_dim + act_dim, width), nn.ReLU())
        self.log_pi = nn.Sequential(nn.Linear(act_dim, width), nn.ReLU())
        self.head = mlp(2 * width, (2 * width,), 1)

    def forward(
        self, obs: torch.Tensor, action: torch.Tensor, log_pi: torch.Tensor
    ) -> torch.Tensor:
        features = torch.cat([self.sa(torch.cat([obs, action], -1)), self.log_pi(log_pi)], -1)
        return torch.sigmoid(self.head(features)).clamp(0.1, 0.9).squeeze(-1)


def normalised_log_pi(log_pi: torch.Tensor) -> torch.Tensor:
    """The discriminator's log π input: per dimension, detached, in [−1, 1]."""
    return log_pi.detach().clamp(-10.0, 10.0) / 10.0


class DWBCLearner(Learner):
    """Tanh-Gaussian policy + PU discriminator, one update of each per step."""

    config: DWBCConfig
    data_needs = ("expert", "general")

    def build(self, obs_dim: int, act_dim: int) -> None:
        config = self.config
        self.policy = init_weights(
            TanhGaussianPolicy(obs_dim, config.hidden, act_dim, config.activation), self.generator
        )
        self.discriminator = init_weights(
            Discriminator(obs_dim, act_dim, config.disc_hidden), self.generator
        )
        self.policy_optimizer = torch.optim.Adam(
            self.policy.parameters(), lr=config.lr, weight_decay=config.weight_decay
        )
        self.disc_optimizer = torch.optim.Adam(self.discriminator.parameters(), lr=config.disc_lr)

    def modules(self) -> dict[str, nn.Module]:
        return {"policy": self.policy, "discriminator": self.discriminator}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"policy": self.policy_optimizer, "discriminator": self.disc_optimizer}

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        return self.policy.mode(obs)

    def train_step(self, batches: Batches) -> dict[str, float]:
        config = self.config
        expert, general = batches.expert(), batches.general()
        log_pi_e = self.policy.log_prob(expert["obs"], expert["action"])  # (B, A)
        log_pi_g = self.policy.log_prob(general["obs"], general["action"])
        d_e = self.discriminator(expert["obs"], expert["action"], normalised_log_pi(log_pi_e))
        d_g = self.discriminator(general["obs"], general["action"], normalised_log_pi(log_pi_g))
        d_loss = (
            config.eta * (-torch.log(d_e) + torch.log(1 - d_e)).mean()
            + (-torch.log(1 - d_g)).mean()
        )
        self.disc_optimizer.zero_grad(set_to_none=True)
        d_loss.backward()
        self.disc_optimizer.step()
        w_e, w_g = d_e.detach(), d_g.detach()
        w_g = torch.where(w_g < 0.5, torch.zeros_like(w_g), w_g)
        nll_e, nll_g = -log_pi_e.sum(-1), -log_pi_g.sum(-1)
        p_loss = (
            config.alpha * nll_e.mean()
            - (nll_e * (config.eta / (w_e * (1 - w_e)) + 1)).mean()
            + (nll_g * (1 / (1 - w_g) - 1)).mean()
        )
        self.policy_optimizer.zero_grad(set_to_none=True)
        p_loss.backward()
        self.policy_optimizer.step()
        return {
            "loss": float(p_loss.detach()),
            "disc_loss": float(d_loss.detach()),
            "nll_expert": float(nll_e.detach().mean()),
            **discriminator_stats(d_e.detach(), d_g.detach(), general["is_expert"]),
        }

    def batch_tensors(
        self, data: TransitionData, index: torch.Tensor, kind: str = "expert"
    ) -> dict[str, torch.Tensor]:
        """Normalised (s, a) and, for the diagnostics, whether each row is an expert step."""
        batch = super().batch_tensors(data, index, kind)
        batch["is_expert"] = data.is_expert[index].to(self.device)
        return batch


def discriminator_stats(
    d_expert: torch.Tensor, d_general: torch.Tensor, is_expert: torch.Tensor
) -> dict[str, float]:
    """Mean d on D_E, on D_G's expert / other steps, accuracy at 0.5 on D_G and its base rate."""
    is_expert = is_expert.bool()
    stats = {"d_expert": float(d_expert.mean())}
    if is_expert.any():
        stats["d_general_expert"] = float(d_general[is_expert].mean())
    if (~is_expert).any():
        stats["d_general_other"] = float(d_general[~is_expert].mean())
    stats["d_accuracy"] = float(((d_general >= 0.5) == is_expert).float().mean())
    stats["d_base_rate"] = float(is_expert.float().mean())
    return stats
