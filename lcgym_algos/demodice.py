"""DemoDICE: offline imitation by stationary-distribution matching (Kim et al. 2022).

Three networks, one update each per step (D_E batch e, D_G batch g with s', initial states
s₀ of D_G's episodes):

* cost: a discriminator c(s, a) (logit; D = σ(c)) trained as a GAN with D_E real and D_G
  fake, plus a gradient penalty (‖∇ₓ cost‖ − 1)² on interpolated inputs; the cost of a D_G
  step is cost(s, a) = log(1/D − 1) (low for expert-like steps);
* ν(s): minimises (1 − γ) E_{s₀}[ν(s₀)] + (1 + α) log Σ_g exp(A_g / (1 + α)) with the
  advantage A = −cost(s, a) + γ ν(s') − ν(s), plus a small gradient penalty
  ‖∇ₛ ν‖² on D_G and interpolated states;
* π: weighted BC on D_G, −E_g[w log π(a|s)] with w = exp((A − max A)/(1 + α)) normalised to
  mean 1 (detached).

α is the KL weight toward D_G (the paper's per-task α). Terminal steps lead to an absorbing
state s_T that loops on itself (Kostrikov et al.'s absorbing states): the loop's advantage
−cost − (1 − γ) ν(s_T) joins the log-sum-exp as 1/(1 − γ) copies (its share of the
discounted visits). The official code bootstraps ν(s') with no loop; on lcgym's short,
success-terminated episodes that lets ν(s_T) fall without bound (s_T is never a step's s) and
success terminations look costly: on 5%-scale BoxClose, ν(s_T) ≈ −11 against ≈ 0 on expert
states, expert steps got a mean weight of 0.67 against 1.02 and the policy 8% success; with
the loops ν(s_T) ≈ ν(s), the weights are 2.48 against 0.93 and success 72% (BC: 70%; one
seed, the sanity runs in docs/algorithms.md).
Shapes: obs (B, O) normalised, actions (B, A) in [−1, 1].

Logged: the three losses and the mean weight of D_G's expert and non-expert steps
(``w_expert``, ``w_other``; their ratio says how strongly DemoDICE prefers expert data).
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import torch
from torch import nn

from lcgym_algos.base import Learner
from lcgym_algos.config import LearnerConfig
from lcgym_algos.data import RL_FIELDS, TransitionData, normalized_batch
from lcgym_algos.fields import positive
from lcgym_algos.init import init_weights
from lcgym_algos.nets import TanhGaussianPolicy, mlp

if TYPE_CHECKING:
    from lcgym_algos.loop import Batches

EPS = 1e-3  # inside log(1/D − 1), as in the official code


@dataclasses.dataclass
class DemoDICEConfig(LearnerConfig):
    """DemoDICE (paper's tables: policy MLP as BC; cost and ν MLPs [256, 256] ReLU).

    Attributes:
        hidden: hidden sizes of the policy trunk.
        activation: hidden activation of the policy.
        alpha: α, the KL weight toward D_G (per task; the objective uses 1 + α).
        gamma: discount γ.
        critic_hidden: hidden sizes of the cost and ν networks.
        critic_lr: learning rate of the cost and ν networks.
        cost_penalty: weight of the cost network's gradient penalty.
        nu_penalty: weight of ν's gradient penalty.
    """

    hidden: tuple[int, ...] = (256, 256)
    activation: str = "relu"
    alpha: float = 0.1
    gamma: float = 0.99
    critic_hidden: tuple[int, ...] = (256, 256)
    critic_lr: float = positive(3e-4)
    cost_penalty: float = 10.0
    nu_penalty: float = 1e-4
    lr: float = positive(3e-4)


def _input_gradient(output: torch.Tensor, inputs: torch.Tensor) -> torch.Tensor:
    (grad,) = torch.autograd.grad(output.sum(), inputs, create_graph=True)
    return grad


class DemoDICELearner(Learner):
    """Cost discriminator, ν network and weighted-BC tanh-Gaussian policy."""

    config: DemoDICEConfig
    data_needs = ("expert", "dataset")

    def build(self, obs_dim: int, act_dim: int) -> None:
        config = self.config
        self.policy = init_weights(
            TanhGaussianPolicy(obs_dim, config.hidden, act_dim, config.activation), self.generator
        )
        self.cost = init_weights(mlp(obs_dim + act_dim, config.critic_hidden, 1), self.generator)
        self.nu = init_weights(mlp(obs_dim, config.critic_hidden, 1), self.generator)
        self.policy_optimizer = torch.optim.Adam(self.policy.parameters(), lr=config.lr)
        self.cost_optimizer = torch.optim.Adam(self.cost.parameters(), lr=config.critic_lr)
        self.nu_optimizer = torch.optim.Adam(self.nu.parameters(), lr=config.critic_lr)

    def modules(self) -> dict[str, nn.Module]:
        return {"policy": self.policy, "cost": self.cost, "nu": self.nu}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {
            "policy": self.policy_optimizer,
            "cost": self.cost_optimizer,
            "nu": self.nu_optimizer,
        }

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        return self.policy.mode(obs)

    def use_data(self, expert: TransitionData, general: TransitionData) -> None:
        """Keep D_G's initial states s₀ (the first step of each episode), normalised."""
        assert self.normalizer is not None
        episode = general.episode
        first = torch.ones(len(episode), dtype=torch.bool)
        first[1:] = episode[1:] != episode[:-1]
        self.initial_obs = self.normalizer.obs(general.obs[first].to(self.device))

    def advantage(
        self, cost: torch.Tensor, nu_s: torch.Tensor, nu_next: torch.Tensor
    ) -> torch.Tensor:
        """A = −cost(s, a) + γ ν(s') − ν(s), all (B,)."""
        return -cost + self.config.gamma * nu_next - nu_s

    def policy_weight(self, advantage: torch.Tensor) -> torch.Tensor:
        """w = exp((A − max A)/(1 + α)) normalised to mean 1 over ``advantage`` (B,)."""
        weight = torch.exp((advantage - advantage.max()) / (1.0 + self.config.alpha))
        return weight / weight.mean()

    def batch_tensors(
        self, data: TransitionData, index: torch.Tensor, kind: str = "expert"
    ) -> dict[str, torch.Tensor]:
        """(s, a, s', terminal, ...) of every stream, and whether each row is an expert step."""
        assert self.normalizer is not None
        batch = normalized_batch(data, self.normalizer, self.device, index, fields=RL_FIELDS)
        batch["is_expert"] = data.is_expert[index].to(self.device)
        return batch

    def train_step(self, batches: Batches) -> dict[str, float]:
        config = self.config
        expert, general = batches.expert(), batches.dataset()
        rows = torch.randint(
            len(self.initial_obs), (len(general["obs"]),), generator=self.generator
        )
        initial = self.initial_obs[rows.to(self.device)]
        x_e = torch.cat([expert["obs"], expert["action"]], -1)
        x_g = torch.cat([general["obs"], general["action"]], -1)
        n = min(len(x_e), len(x_g))
        # cost: expert real, D_G fake; gradient penalty on the cost of interpolated inputs
        logit_e, logit_g = self.cost(x_e).squeeze(-1), self.cost(x_g).squeeze(-1)
        gan = nn.functional.softplus(-logit_e).mean() + nn.functional.softplus(logit_g).mean()
        mix = torch.rand((n, 1), generator=self.generator).to(self.device)
        shuffled = x_g[torch.randperm(len(x_g), generator=self.generator)[:n].to(self.device)]
        mixed = torch.cat(
            [mix * x_e[:n] + (1 - mix) * x_g[:n], mix * shuffled + (1 - mix) * x_g[:n]]
        )
        mixed.requires_grad_(True)
        mixed_cost = self._cost_of(self.cost(mixed).squeeze(-1))
        penalty = ((_input_gradient(mixed_cost, mixed).norm(dim=-1) - 1) ** 2).mean()
        cost_loss = gan + config.cost_penalty * penalty
        cost_g = self._cost_of(logit_g).detach()
        # ν: the DICE objective (Kim et al.); terminal states stand for absorbing ones
        scale = 1.0 + config.alpha
        nu_s, nu_next = (
            self.nu(general["obs"]).squeeze(-1),
            self.nu(general["next_obs"]).squeeze(-1),
        )
        advantage = self.advantage(cost_g, nu_s, nu_next)
        # a terminal step enters an absorbing state s_T that loops on itself forever: its
        # loop (advantage −cost − (1 − γ) ν(s_T)) joins the sum as 1/(1 − γ) copies, its share
        # of the discounted visits; else ν(s_T) (never a step's s) is pushed down for free and
        # every success termination looks costly
        terminal = general["terminals"].bool()
        loops = -cost_g[terminal] - (1 - config.gamma) * nu_next[terminal]
        copies = scale * math.log(1 / (1 - config.gamma))
        terms = torch.cat([advantage, loops + copies])
        nu_loss = scale * torch.logsumexp(terms / scale, dim=0)
        nu_loss = nu_loss + (1 - config.gamma) * self.nu(initial).mean()
        between = mix * expert["obs"][:n] + (1 - mix) * general["obs"][:n]
        states = torch.cat([general["obs"], between]).requires_grad_(True)
        nu_penalty = (_input_gradient(self.nu(states).squeeze(-1), states).norm(dim=-1) ** 2).mean()
        nu_loss = nu_loss + config.nu_penalty * nu_penalty
        # π: weighted BC on D_G
        weight = self.policy_weight(advantage.detach())
        log_pi = self.policy.log_prob(general["obs"], general["action"]).sum(-1)
        pi_loss = -(weight * log_pi).mean()
        for optimizer in self.optimizers().values():
            optimizer.zero_grad(set_to_none=True)
        # each loss reaches only its own network (the others' outputs are detached)
        (cost_loss + nu_loss + pi_loss).backward()
        for optimizer in self.optimizers().values():
            optimizer.step()
        stats = {
            "loss": float(pi_loss.detach()),
            "cost_loss": float(cost_loss.detach()),
            "nu_loss": float(nu_loss.detach()),
        }
        is_expert = general["is_expert"].bool()
        if is_expert.any():
            stats["w_expert"] = float(weight[is_expert].mean())
        if (~is_expert).any():
            stats["w_other"] = float(weight[~is_expert].mean())
        return stats

    @staticmethod
    def _cost_of(logit: torch.Tensor) -> torch.Tensor:
        """cost = log(1/D − 1) of the discriminator logit (D = σ(logit))."""
        return torch.log(1 / (torch.sigmoid(logit) + EPS) - 1 + EPS)
