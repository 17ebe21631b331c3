"""EDP: Efficient Diffusion Policy (Kang et al. 2023), TD3 variant, on label rewards.

lcgym's DP (UNet, DDPM schedule, one-step reconstruction) plus twin Q-networks. Per update:

* critic: y = r + γ (1 − d) min_i Q̄_i(s', a'), a' the first action the acting (EMA) policy
  plans at s' with a short DDIM run (``target_sample_steps``; EDP samples with DPM-Solver);
  loss Σ_i (Q_i(s, a) − y)²; targets Q̄ follow by Polyak averaging (τ);
* policy: L_DP + λ · (−Q_1(s, â⁰)), λ = α / sg(mean |Q_1(s, â⁰)|), â⁰ the first action of the
  one-step reconstruction (Eq. one-step â⁰) — EDP's action approximation, which avoids
  back-propagating through the sampler.

Two stages as in the paper's table (Pretrain / Policy, each with its α, learning rate and
epochs): pretraining on D_G, then training on D_E
(:func:`lcgym_algos.loop.two_stage_plan`). Not taken from
EDP: DPM-Solver (lcgym's DDIM instead), its energy-based variants, TD3's target smoothing
noise (the diffusion policy's target action is already a sample).

Shapes: obs (B, T_o, O), actions (B, T_p, A) in [−1, 1]; Q sees (s_t, a_t) (B, O + A).
"""

from __future__ import annotations

import copy
import dataclasses
from typing import TYPE_CHECKING

import torch
from torch import nn

from lcgym_algos.data import RL_FIELDS, TransitionData
from lcgym_algos.dp import DPConfig, DPLearner
from lcgym_algos.fields import positive
from lcgym_algos.init import init_weights
from lcgym_algos.loop import PolicyStage, two_stage_plan
from lcgym_algos.nets import mlp

if TYPE_CHECKING:
    from lcgym_algos.loop import Batches


@dataclasses.dataclass
class EDPConfig(DPConfig):
    """EDP (paper's table "Hyperparameters", EDP rows; the DP family's UNet and schedule).

    Attributes:
        lr: policy learning rate while pretraining ("Pretrain Policy Learning Rate").
        alpha: α of the Q-guidance while pretraining ("Pretrain Policy Alpha").
        finetune_lr: policy learning rate on D_E ("Policy Learning Rate").
        finetune_alpha: α on D_E ("Policy Alpha").
        finetune_epochs: passes over D_E ("Policy Epochs").
        finetune_steps: updates on D_E when > 0 (overrides ``finetune_epochs``).
        critic_hidden: hidden sizes of each Q-network.
        critic_lr: Q-network learning rate (TD3's; the paper's table gives none).
        gamma: discount.
        tau: Polyak rate of the target Q-networks.
        target_sample_steps: DDIM steps of the target action a'.

    The run setting ``epochs`` counts the pretraining passes over D_G ("Pretrain Policy
    Epochs").
    """

    lr: float = positive(1e-4)
    alpha: float = 1e-3
    finetune_lr: float = positive(1e-4)
    finetune_alpha: float = 1e-3
    finetune_epochs: float = 1001
    finetune_steps: int = 0
    critic_hidden: tuple[int, ...] = (256, 256)
    critic_lr: float = positive(3e-4)
    gamma: float = 0.99
    tau: float = 0.005
    target_sample_steps: int = 5


class TwinQ(nn.Module):
    """Q_1, Q_2 (s, a) → (2, B)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.heads = nn.ModuleList(mlp(obs_dim + act_dim, hidden, 1) for _ in range(2))

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        x = torch.cat([obs, action], -1)
        return torch.stack([head(x).squeeze(-1) for head in self.heads])


class EDPLearner(DPLearner):
    """Diffusion policy with TD3-style Q-guidance on the one-step reconstruction."""

    config: EDPConfig
    data_needs = ("expert", "dataset")

    def build(self, obs_dim: int, act_dim: int) -> None:
        super().build(obs_dim, act_dim)
        self.q = init_weights(TwinQ(obs_dim, act_dim, self.config.critic_hidden), self.generator)
        self.q_target = copy.deepcopy(self.q)
        for parameter in self.q_target.parameters():
            parameter.requires_grad_(False)
        self.q_optimizer = torch.optim.Adam(self.q.parameters(), lr=self.config.critic_lr)

    def modules(self) -> dict[str, nn.Module]:
        return {**super().modules(), "q": self.q, "q_target": self.q_target}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {**super().optimizers(), "q": self.q_optimizer}

    def batch_tensors(
        self, data: TransitionData, index: torch.Tensor, kind: str = "expert"
    ) -> dict[str, torch.Tensor]:
        """DP's sequences plus s_{t+1}, r_t, d_t of row t (both streams train the critic)."""
        batch = self.sequences(data, index, RL_FIELDS)
        return {**batch, **{k: batch[k][:, -1] for k in RL_FIELDS}}

    def policy_plan(self, expert_rows: int, general_rows: int) -> list[PolicyStage]:
        rows = expert_rows if self.epoch_data == "expert" else general_rows
        return two_stage_plan(self, rows, expert_rows, self.stage_step, ("model",))

    def train_step(self, batches: Batches) -> dict[str, float]:
        """A pretraining update (see :meth:`stage_step`)."""
        return self.stage_step(batches, False)

    def stage_step(self, batches: Batches, finetune: bool) -> dict[str, float]:
        """One update at the stage's α: on D_G batches, or on D_E batches when fine-tuning."""
        config = self.config
        batch = batches.expert() if finetune else batches.dataset()
        obs, state, action = batch["obs"], batch["obs"][:, -1], batch["action"][:, 0]
        critic_loss = self.update_critic(batch, obs, state, action)
        losses = self.losses(batch)
        a0 = losses.pop("a0")
        q = self.q(state, a0)[0]
        scale = (config.finetune_alpha if finetune else config.alpha) / q.abs().mean().detach()
        guidance = -scale * q.mean()
        self.optimizer.zero_grad(set_to_none=True)
        (losses["dp"] + guidance).backward()
        self.optimizer.step()
        self.after_update()
        with torch.no_grad():
            for target, source in zip(self.q_target.parameters(), self.q.parameters(), strict=True):
                target.lerp_(source, config.tau)
        return {
            "loss": float((losses["dp"] + guidance).detach()),
            "dp": float(losses["dp"].detach()),
            "q_guidance": float(guidance.detach()),
            "q": float(q.detach().mean()),
            "critic_loss": critic_loss,
            "finetune": float(finetune),
        }

    def update_critic(
        self,
        batch: dict[str, torch.Tensor],
        obs: torch.Tensor,
        state: torch.Tensor,
        action: torch.Tensor,
    ) -> float:
        """One TD step of the twin Q on (s, a, r, s', d); returns its loss."""
        config = self.config
        with torch.no_grad():
            history = torch.cat([obs[:, 1:], batch["next_obs"][:, None]], 1)  # s' and its past
            next_action = self.plan(history, self.generator, config.target_sample_steps)[:, 0]
            target_q = self.q_target(batch["next_obs"], next_action).min(0).values
            done = batch["terminals"].float()
            y = batch["label_reward"] + config.gamma * (1.0 - done) * target_q
        critic_loss = ((self.q(state, action) - y) ** 2).mean(1).sum()
        self.q_optimizer.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.q_optimizer.step()
        return float(critic_loss.detach())

    def losses(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """L_DP and the first action of the one-step reconstruction â⁰ (B, A), in [−1, 1]."""
        dp, xk, eps, k = self.denoise(batch)
        a0 = self.schedule.reconstruct(xk, eps, k)[:, 0].clamp(-1.0, 1.0)
        return {"loss": dp, "dp": dp, "a0": a0}
