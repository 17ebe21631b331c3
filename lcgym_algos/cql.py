"""CQL (Kumar et al. 2020) on label rewards, a baseline of the paper's Table 3 (via d3rlpy).

d3rlpy's continuous CQL (SAC actor, twin Q, the CQL(H) regulariser with importance-sampled
log-sum-exp over policy and uniform actions) trained on D_G with the label rewards
(``critique_reward``). Two paper features d3rlpy lacks are built around it:

* a **fixed α'** (the paper's "CQL α'" 5–10): d3rlpy's conservative term is
  ``exp(log α) · w · (logsumexp − Q_data − τ)``; with the Lagrange rate at 0, α = 1 and τ = 0
  it is w · (logsumexp − Q_data), w = α' (``conservative_weight``);
* the **BC warm-up** of the official code (the paper's "BC Training Epochs"): for the first
  ``bc_epochs`` passes the actor minimises E[temp · log π(ã|s) − log π(a|s)] (the entropy term
  and the likelihood of the data action, squashed Gaussian) instead of E[temp · log π − Q];
  the critic trains as usual. Data actions are clipped to [−0.99, 0.99] for its log π (the
  tanh-Gaussian's log-likelihood at ±1 is unbounded; lcgym's ``TanhGaussianPolicy`` does the
  same).

Shapes: obs (B, O) normalised, actions (B, A) in [−1, 1], rewards and terminals (B, 1).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import torch

from lcgym_algos.d3rlpy_adapter import (
    D3rlpyConfig,
    D3rlpyLearner,
    actor_critic_fields,
    make_d3rlpy_config,
)
from lcgym_algos.fields import positive
from lcgym_algos.sampling import epochs_to_steps

if TYPE_CHECKING:
    from lcgym_algos.loop import Batches


@dataclasses.dataclass
class CQLConfig(D3rlpyConfig):
    """CQL (paper's table "Hyperparameters", CQL rows; d3rlpy's defaults elsewhere).

    Attributes:
        lr: actor learning rate ("Policy Learning Rate").
        critic_lr: Q-function learning rate ("Critic Learning Rate").
        temp_lr: SAC temperature learning rate (d3rlpy's default; 0 keeps the temperature fixed).
        conservative_weight: α', the fixed weight of the CQL regulariser ("CQL α'").
        n_action_samples: actions sampled per state for the log-sum-exp ("CQL action samples").
        bc_epochs: passes over D_G of the BC warm-up of the actor ("BC Training Epochs");
            with the run's ``steps`` > 0 ``bc_steps`` counts instead.
        bc_steps: warm-up updates when > 0 (overrides ``bc_epochs``).
        hidden: hidden sizes of actor and critic MLPs (d3rlpy's default).
        gamma: discount.
        tau: target-network soft update rate.

    The run setting ``epochs`` counts passes over D_G in all ("Policy Epochs").
    """

    algo: str = "CQLConfig"
    batch_size: int = positive(128)
    lr: float = positive(1e-4)
    critic_lr: float = positive(1e-4)
    temp_lr: float = 1e-4
    conservative_weight: float = 5.0
    n_action_samples: int = positive(64)
    bc_epochs: float = 200
    bc_steps: int = 0
    hidden: tuple[int, ...] = (256, 256)
    gamma: float = 0.99
    tau: float = 0.005


class CQLLearner(D3rlpyLearner):
    """d3rlpy CQL with a fixed α' and the BC warm-up of the actor."""

    config: CQLConfig

    def d3rlpy_config(self) -> Any:
        c = self.config
        return make_d3rlpy_config(
            "CQLConfig",
            c.batch_size,
            c.options,
            actor_learning_rate=c.lr,
            critic_learning_rate=c.critic_lr,
            temp_learning_rate=c.temp_lr,
            alpha_learning_rate=0.0,
            initial_alpha=1.0,
            alpha_threshold=0.0,  # fixed α: τ only shifts the logged loss
            conservative_weight=c.conservative_weight,
            n_action_samples=c.n_action_samples,
            **actor_critic_fields(c),
        )

    def warmup_steps(self, rows: int) -> int:
        """Updates of the BC warm-up over ``rows`` D_G transitions."""
        if self.config.bc_steps > 0:
            return self.config.bc_steps
        return epochs_to_steps(self.config.bc_epochs, rows, self.config.batch_size)

    def train_step(self, batches: Batches) -> dict[str, float]:
        warm = self.step < self.warmup_steps(len(batches.data["dataset"]))
        if warm:
            self.impl.compute_actor_loss = self._bc_actor_loss  # instance attribute shadows
        try:
            losses = self.update(batches.dataset())
        finally:
            self.impl.__dict__.pop("compute_actor_loss", None)
        return {"loss": losses["critic_loss"], "bc_warmup": float(warm), **losses}

    def _bc_actor_loss(self, batch: Any, action: Any) -> Any:
        """E[temp · log π(ã|s) − log π(a|s)], the official code's warm-up actor loss."""
        from d3rlpy.algos.qlearning.torch.sac_impl import SACActorLoss
        from d3rlpy.models.torch import build_squashed_gaussian_distribution, get_parameter

        impl = self.impl
        dist = build_squashed_gaussian_distribution(action)
        _, log_prob = dist.sample_with_log_prob()  # (B, 1)
        if impl.modules.temp_optim:
            temp_loss = impl.update_temp(log_prob)
        else:
            temp_loss = torch.zeros((), device=log_prob.device)
        temp = get_parameter(impl.modules.log_temp).exp()
        data_log_prob = dist.log_prob(batch.actions.clamp(-0.99, 0.99))
        return SACActorLoss(
            actor_loss=(temp * log_prob - data_log_prob).mean(),
            temp_loss=temp_loss,
            temp=temp[0][0],
        )
