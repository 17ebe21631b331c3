"""BC and LC-BC: a deterministic policy trained with L_BC (+ λ L_LC through a frozen critic).

L_BC = E_{(s, a^E) ~ D_E} ‖a^E − π_θ(s)‖²           (Eq. L_BC)
LC-BC: L_BC + λ [L_critic(π_θ) − sg(L_critic(π_E))]_+  (Eq. L_LC), the hinge per micro-batch
of ``lc_group`` samples on ``lc_microbatches`` of them (see :mod:`lcgym_algos.critique`)

Two policies (``BCConfig.policy``):

* ``"mlp"`` (default; the paper's BC family on every task but BlockPush): π_θ(s) (B, O) →
  (B, A).
* ``"unet"`` (the paper's BC family on BlockPush: "Unet [256, 512, 1024]", as its DP): DP's
  :class:`~lcgym_algos.dp.ConditionalUnet1D` as a regressor of the action chunk
  a_t … a_{t+T_p−1} (B, T_p, A) from the observation history s_{t−T_o+1} … s_t (B, T_o, O),
  :class:`ChunkRegressor`. L_BC is the mean over the chunk's steps of ‖a^E_{t+j} − π_θ(s)_j‖²
  (the MLP's loss when T_p = 1); the critique scores the chunk's first action, a_t, the one
  aligned with the state s_t (as LC-DP's). At evaluation the chunk is executed as DP's: the
  first ``action_horizon`` actions, then a new chunk (:class:`~lcgym_algos.evaluation.
  PlanningSession`).

Shapes: obs normalized, actions in [-1, 1].
"""

from __future__ import annotations

import dataclasses
from typing import Any

import torch
from torch import nn

from lcgym_algos.base import GradientLearner
from lcgym_algos.config import CritiqueConfig, LearnerConfig
from lcgym_algos.data import TransitionData
from lcgym_algos.dp import ConditionalUnet1D, SequenceRows
from lcgym_algos.evaluation import PlanningSession
from lcgym_algos.fields import one_of, positive
from lcgym_algos.init import init_weights
from lcgym_algos.nets import mlp

POLICIES = ("mlp", "unet")


@dataclasses.dataclass
class BCConfig(LearnerConfig):
    """BC policy (paper, Sweep/BoxClose: MLP [256, 256] ReLU, batch 128, 1001 epochs;
    BlockPush: UNet [256, 512, 1024], batch 256, 1001 epochs).

    The learning rate and the policy are per task (``lcgym_algos/configs/<task>.toml``).

    Attributes:
        policy: ``"mlp"`` or ``"unet"`` (the action-chunk regressor, see the module).
        hidden: hidden layer sizes of the MLP.
        activation: hidden activation of the MLP (``relu`` / ``tanh``).
        dims: UNet channel sizes per level (DP's).
        kernel: UNet convolution kernel size.
        obs_horizon: UNet: observations it conditions on (s_{t−T_o+1} … s_t).
        pred_horizon: UNet: actions it predicts (a_t … a_{t+T_p−1}); must divide by
            2^(levels−1).
        action_horizon: UNet: predicted actions executed before the next prediction at
            evaluation (at most ``pred_horizon``).
    """

    policy: str = one_of("mlp", POLICIES)
    hidden: tuple[int, ...] = (256, 256)
    activation: str = "relu"
    dims: tuple[int, ...] = (256, 512, 1024)
    kernel: int = positive(5)
    obs_horizon: int = positive(1)
    pred_horizon: int = positive(4)
    action_horizon: int = positive(1)

    def check(self, prefix: str = "") -> None:
        """Also, for the UNet: ``pred_horizon`` halves at each level below the first and
        holds the executed ``action_horizon``."""
        super().check(prefix)
        if self.policy != "unet":
            return
        levels = len(self.dims) - 1
        if self.pred_horizon % (2**levels):
            raise ValueError(
                f"{prefix}pred_horizon={self.pred_horizon}: must be divisible by 2^{levels} "
                f"for a UNet with {len(self.dims)} levels"
            )
        if self.action_horizon > self.pred_horizon:
            raise ValueError(
                f"{prefix}action_horizon={self.action_horizon}: must not exceed "
                f"pred_horizon={self.pred_horizon} (the actions executed are predicted ones)"
            )


@dataclasses.dataclass
class LCBCConfig(CritiqueConfig, BCConfig):
    """LC-BC (and -reward / -classifier): BC's policy with the critique of its critic."""


class ChunkRegressor(nn.Module):
    """π_θ(s_{t−T_o+1..t}) = U(0, 0 | s): action chunks (B, T_p, A) from observation histories
    (B, T_o, O), flattened to the UNet's FiLM condition.

    The UNet is DP's noise predictor with its sequence input fixed to zeros and its diffusion
    step to 0, so it is a deterministic function of the observations: its output varies with
    the condition (FiLM in every residual block) and, along the chunk, with the position
    (through the convolutions' zero padding). The paper names the network
    ("Unet [256, 512, 1024]", its DP's) but not its regression setup; this is lcgym's reading,
    with the same channels, kernel, groups and step embedding as DP (so the parameter count is
    DP's at the same dims).
    """

    def __init__(
        self, act_dim: int, cond_dim: int, horizon: int, dims: tuple[int, ...], kernel: int
    ) -> None:
        super().__init__()
        self.unet = ConditionalUnet1D(act_dim, cond_dim, dims, kernel)
        self.horizon = horizon
        self.act_dim = act_dim

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        b = len(obs)
        x = obs.new_zeros(b, self.horizon, self.act_dim)
        k = torch.zeros(b, dtype=torch.long, device=obs.device)
        return self.unet(x, k, obs.flatten(1))


class BCLearner(GradientLearner):
    """Deterministic policy (MLP or UNet chunk regressor); with ``config.critic`` it is LC-BC
    (or -reward/-classifier)."""

    config: BCConfig

    def build(self, obs_dim: int, act_dim: int) -> None:
        config = self.config
        if config.policy == "unet":
            self.rows = SequenceRows(config.obs_horizon, config.pred_horizon)
            policy: nn.Module = ChunkRegressor(
                act_dim,
                obs_dim * config.obs_horizon,
                config.pred_horizon,
                config.dims,
                config.kernel,
            )
        else:
            policy = mlp(obs_dim, config.hidden, act_dim, config.activation)
        self.policy = init_weights(policy, self.generator)
        self.optimizer = torch.optim.Adam(self.policy.parameters(), lr=config.lr)

    def modules(self) -> dict[str, nn.Module]:
        return {"policy": self.policy}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"policy": self.optimizer}

    @property
    def chunked(self) -> bool:
        """Whether the policy predicts action chunks (the UNet)."""
        return self.config.policy == "unet"

    def batch_tensors(
        self, data: TransitionData, index: torch.Tensor, kind: str = "expert"
    ) -> dict[str, torch.Tensor]:
        """The MLP's (s, a) rows; the UNet's histories ``obs`` (B, T_o, O) and chunks
        ``action`` (B, T_p, A)."""
        if not self.chunked:
            return super().batch_tensors(data, index, kind)
        assert self.normalizer is not None
        return self.rows.batch(data, self.normalizer, self.device, index)

    @torch.no_grad()
    def plan(self, obs: torch.Tensor) -> torch.Tensor:
        """UNet: normalized action chunks (B, T_p, A) for normalized histories (B, T_o, O)."""
        return self.policy(obs)

    def session(self, n_envs: int) -> Any:
        """The UNet's chunks are executed as DP's (``action_horizon`` of each, then replan)."""
        return PlanningSession(self, n_envs) if self.chunked else super().session(n_envs)

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """π_θ(s) (B, A); the UNet's first action, a single observation as its own history."""
        if not self.chunked:
            return self.policy(obs)
        history = obs[:, None].expand(-1, self.config.obs_horizon, -1)
        return self.policy(history)[:, 0]

    def losses(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """L_BC (Eq. L_BC; the UNet's averaged over the chunk), plus λ L_LC (Eq. L_LC) at the
        policy's action for s_t (the UNet's a_t) with a critic."""
        obs = batch["obs"]
        predicted = self.policy(obs)
        bc = ((predicted - batch["action"]) ** 2).sum(dim=-1).mean()
        losses = {"loss": bc, "bc": bc}
        if self.critique is not None:
            state, action = (obs[:, -1], predicted[:, 0]) if self.chunked else (obs, predicted)
            lc = self.critique.loss(
                batch["index"],
                state,
                action,
                group=self.config.lc_group,
                microbatches=self.config.lc_microbatches,
            )
            losses.update(
                loss=bc + self.config.lc_weight * lc, lc=lc, lc_active=self.critique.active
            )
        return losses
