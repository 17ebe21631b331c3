"""LPB-Offline: a diffusion policy kept near the expert's states by a dynamics model.

The paper's offline adaptation of Latent Policy Barrier (Sun et al. 2025), in lcgym's state
version: LPB works on image latents; here the "latent" is the normalised state itself.

* Training: the DP of :mod:`lcgym_algos.dp` on D_E, unchanged (Eq. L_DP), and beside it a
  dynamics model f(s, a) = s + Δ(s, a) (MLP on normalised (s, a)) fitted on D_G by the mean
  squared error of s_{t+1} (the paper's dynamics batch, learning rate and epochs).
* Acting: the DP samples its plan; the first ``action_horizon`` actions (those executed) are
  then refined by ``refine_steps`` gradient steps (``refine_optimizer``, ``refine_lr``) on
  Σ_j [min_i ‖f(ŝ_j, a_j) − s^E_i‖² + ``anchor`` ‖a_j − a_j^DP‖²], ŝ_0 = s_t and
  ŝ_{j+1} = f(ŝ_j, a_j): each predicted next state is pulled to its nearest expert state
  (the barrier), the anchor keeps the action near the DP's, and actions stay in [−1, 1].
  The expert states s^E are D_E's next states, stored with the model.

Shapes: as DP (obs (B, T_o, O), actions (B, T_p, A)); dynamics (B, O + A) → (B, O).
Logged: ``dynamics`` (training MSE in normalised units).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import torch
from torch import nn

from lcgym_algos.data import TransitionData, normalized_batch
from lcgym_algos.dp import DPConfig, DPLearner
from lcgym_algos.fields import one_of, positive
from lcgym_algos.init import init_weights
from lcgym_algos.nets import mlp

if TYPE_CHECKING:
    from lcgym_algos.loop import Batches


REFINE_OPTIMIZERS = {"adam": torch.optim.Adam, "sgd": torch.optim.SGD}


@dataclasses.dataclass
class LPBConfig(DPConfig):
    """LPB-Offline (paper's tables: DP as DP; dynamics MLP [256, 256] ReLU, batch 256).

    Attributes:
        dynamics_hidden: hidden sizes of the dynamics model.
        dynamics_lr: its learning rate.
        dynamics_batch_size: its batch (from D_G).
        refine_steps: gradient steps on each executed action at evaluation (0: plain DP).
        refine_lr: the refinement optimizer's step size (normalised action units).
        anchor: weight of ‖a − a^DP‖² in the refinement objective.
        refine_optimizer: ``"adam"`` (its first steps move every coordinate by about
            ``refine_lr`` whatever the gradient's size) or ``"sgd"`` (steps in proportion
            to the gradient).
    """

    dynamics_hidden: tuple[int, ...] = (256, 256)
    dynamics_lr: float = positive(1e-4)
    dynamics_batch_size: int = positive(256)
    refine_steps: int = 10
    refine_lr: float = positive(0.05)
    anchor: float = 1.0
    refine_optimizer: str = one_of("adam", REFINE_OPTIMIZERS)


class Dynamics(nn.Module):
    """f(s, a) = s + Δ(s, a) on normalised (s, a); holds the expert states of the barrier."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.delta = mlp(obs_dim + act_dim, hidden, obs_dim)
        self.register_buffer("expert_states", torch.zeros(0, obs_dim))

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return obs + self.delta(torch.cat([obs, action], -1))

    def _load_from_state_dict(self, state_dict: dict[str, Any], prefix: str, *args: Any) -> None:
        # the stored expert states decide the buffer's size (a fresh model has none)
        key = prefix + "expert_states"
        if key in state_dict:
            self.expert_states = torch.zeros_like(state_dict[key])
        super()._load_from_state_dict(state_dict, prefix, *args)

    def barrier(self, states: torch.Tensor) -> torch.Tensor:
        """min_i ‖s − s^E_i‖² (B,) of predicted states (B, O)."""
        return torch.cdist(states, self.expert_states).pow(2).min(dim=-1).values


class LPBLearner(DPLearner):
    """DP + a D_G dynamics model that refines the executed actions toward expert states."""

    config: LPBConfig
    data_needs = ("expert", "dataset")

    def build(self, obs_dim: int, act_dim: int) -> None:
        config = self.config
        super().build(obs_dim, act_dim)
        self.dynamics = init_weights(
            Dynamics(obs_dim, act_dim, config.dynamics_hidden), self.critic_generator
        )
        self.dynamics_optimizer = torch.optim.Adam(
            self.dynamics.parameters(), lr=config.dynamics_lr
        )

    def modules(self) -> dict[str, nn.Module]:
        return {**super().modules(), "dynamics": self.dynamics}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {**super().optimizers(), "dynamics": self.dynamics_optimizer}

    def use_data(self, expert: TransitionData, general: TransitionData) -> None:
        """Store D_E's next states (normalised) as the barrier's expert states."""
        assert self.normalizer is not None
        self.dynamics.expert_states = self.normalizer.obs(expert.next_obs.to(self.device))

    def batch_tensors(
        self, data: TransitionData, index: torch.Tensor, kind: str = "expert"
    ) -> dict[str, torch.Tensor]:
        """DP's sequences for D_E; single normalised (s, a, s') for the dynamics' D_G."""
        if kind != "dataset":
            return super().batch_tensors(data, index, kind)
        assert self.normalizer is not None
        return normalized_batch(data, self.normalizer, self.device, index, fields=("next_obs",))

    def train_step(self, batches: Batches) -> dict[str, float]:
        sums = super().train_step(batches)
        general = batches.dataset()
        predicted = self.dynamics(general["obs"], general["action"])
        loss = ((predicted - general["next_obs"]) ** 2).sum(-1).mean()
        self.dynamics_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.dynamics_optimizer.step()
        return {**sums, "dynamics": float(loss.detach())}

    def plan(self, obs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """DP's plan with its executed actions refined toward expert states (module doc)."""
        plan = super().plan(obs, generator)
        config = self.config
        if config.refine_steps == 0 or len(self.dynamics.expert_states) == 0:
            return plan
        horizon = min(config.action_horizon, plan.shape[1])
        base = plan[:, :horizon].detach()
        actions = base.clone().requires_grad_(True)
        optimizer = REFINE_OPTIMIZERS[config.refine_optimizer]([actions], lr=config.refine_lr)
        with torch.enable_grad():
            for _ in range(config.refine_steps):
                state, objective = obs[:, -1], 0.0
                for j in range(horizon):
                    state = self.dynamics(state, actions[:, j])
                    objective = objective + self.dynamics.barrier(state).sum()
                objective = objective + config.anchor * ((actions - base) ** 2).sum()
                # the gradient w.r.t. the actions only (the dynamics stay untouched)
                (actions.grad,) = torch.autograd.grad(objective, actions)
                optimizer.step()
                with torch.no_grad():
                    actions.clamp_(-1.0, 1.0)
        refined = plan.clone()
        refined[:, :horizon] = actions.detach()
        return refined
