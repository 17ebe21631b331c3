"""BC and LC-BC: an MLP policy trained with L_BC (+ λ L_LC through a frozen critic).

L_BC = E_{(s, a^E) ~ D_E} ‖a^E − π_θ(s)‖²           (Eq. L_BC)
LC-BC: L_BC + λ [L_critic(π_θ) − sg(L_critic(π_E))]_+  (Eq. L_LC), the hinge per micro-batch
of ``lc_group`` samples on ``lc_microbatches`` of them (see :mod:`lcgym_algos.critique`)

Shapes: obs (B, O) normalized, actions (B, A) in [-1, 1].
"""

from __future__ import annotations

import dataclasses

import torch
from torch import nn

from lcgym_algos.base import GradientLearner
from lcgym_algos.config import CritiqueConfig, LearnerConfig
from lcgym_algos.init import init_weights
from lcgym_algos.nets import mlp


@dataclasses.dataclass
class BCConfig(LearnerConfig):
    """BC policy (paper, Sweep/BoxClose: MLP [256, 256] ReLU, batch 128, 1001 epochs).

    The learning rate is per task (``lcgym_algos/configs/<task>.toml``).

    Attributes:
        hidden: hidden layer sizes of π_θ.
        activation: hidden activation (``relu`` / ``tanh``).
    """

    hidden: tuple[int, ...] = (256, 256)
    activation: str = "relu"


@dataclasses.dataclass
class LCBCConfig(CritiqueConfig, BCConfig):
    """LC-BC (and -reward / -classifier): BC's policy with the critique of its critic."""


class BCLearner(GradientLearner):
    """Deterministic MLP policy; with ``config.critic`` it is LC-BC (or -reward/-classifier)."""

    config: BCConfig

    def build(self, obs_dim: int, act_dim: int) -> None:
        self.policy = init_weights(
            mlp(obs_dim, self.config.hidden, act_dim, self.config.activation), self.generator
        )
        self.optimizer = torch.optim.Adam(self.policy.parameters(), lr=self.config.lr)

    def modules(self) -> dict[str, nn.Module]:
        return {"policy": self.policy}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"policy": self.optimizer}

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        return self.policy(obs)

    def losses(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """L_BC (Eq. L_BC), plus λ L_LC (Eq. L_LC) with a critic."""
        predicted = self.policy(batch["obs"])
        bc = ((predicted - batch["action"]) ** 2).sum(dim=-1).mean()
        losses = {"loss": bc, "bc": bc}
        if self.critique is not None:
            lc = self.critique.loss(
                batch["index"],
                batch["obs"],
                predicted,
                group=self.config.lc_group,
                microbatches=self.config.lc_microbatches,
            )
            losses.update(
                loss=bc + self.config.lc_weight * lc, lc=lc, lc_active=self.critique.active
            )
        return losses
