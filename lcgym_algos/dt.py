"""Decision Transformer (Chen et al. 2021) on label rewards, a baseline of the paper's Table 3.

d3rlpy's continuous DT (a causal GPT over (R̂, s, a) tokens, MSE on the actions) trained on
windows of D_G episodes: a window ends at a uniformly drawn transition and holds up to
``context_size`` steps of its episode, left-padded with zeros (d3rlpy's trajectory slicer
convention: timesteps t + 1, 0 on padding). R̂_t = Σ_{k≥t} r_k, the undiscounted label return
still to come, divided by ``return_scale``.

Rollouts condition on a target return R̂_0 and subtract each step's label reward (the env's
``critique_reward``), as d3rlpy's stateful wrapper does. The paper's table gives its targets on
its own reward scale (BoxClose 5.72, Sweep 6.21) and not how the reward is defined, so lcgym's
default target is the mean label return of the D_E episodes (``target_return = "expert-mean"``).

Shapes: windows (B, L, O) normalised obs, (B, L, A) actions in [−1, 1], (B, L, 1) R̂, (B, L)
timesteps.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from lcgym_algos.d3rlpy_adapter import (
    D3rlpyConfig,
    D3rlpyLearner,
    encoder_factory,
    episode_ends,
    make_d3rlpy_config,
)
from lcgym_algos.data import TransitionData
from lcgym_algos.evaluation import StatelessSession
from lcgym_algos.fields import fraction, positive

if TYPE_CHECKING:
    from lcgym_algos.loop import Batches

TARGETS = ("expert-mean", "expert-max")


@dataclasses.dataclass
class DTConfig(D3rlpyConfig):
    """DT (paper's table "Hyperparameters", DT rows; d3rlpy's defaults elsewhere).

    Attributes:
        lr: learning rate ("Policy Learning Rate").
        target_return: R̂_0 of rollouts: ``"expert-mean"`` / ``"expert-max"`` of the D_E
            episodes' label returns, or a number ("Target Return", on lcgym's reward scale).
        return_scale: R̂ is divided by this; 0 = the largest absolute label return of a D_G episode.
        context_size: steps per window (K).
        max_timestep: size of the timestep embedding (longer episodes reuse the last).
        num_layers: transformer blocks.
        num_heads: attention heads.
        dropout: attention, residual and embedding dropout.
        hidden: the observation encoder's hidden sizes (d3rlpy's default).

    The run setting ``epochs`` counts passes over D_G's transitions, one window per transition
    ("Policy Epochs").
    """

    algo: str = "DecisionTransformerConfig"
    batch_size: int = positive(256)
    lr: float = positive(1e-4)
    target_return: str = "expert-mean"
    return_scale: float = 0.0
    context_size: int = positive(20)
    max_timestep: int = positive(1000)
    num_layers: int = positive(3)
    num_heads: int = positive(1)
    dropout: float = fraction(0.1)
    hidden: tuple[int, ...] = (256, 256)


class DTLearner(D3rlpyLearner):
    """d3rlpy's Decision Transformer; rollouts keep each env's context and return to go."""

    config: DTConfig

    def d3rlpy_config(self) -> Any:
        c = self.config
        return make_d3rlpy_config(
            "DecisionTransformerConfig",
            c.batch_size,
            c.options,
            learning_rate=c.lr,
            context_size=c.context_size,
            max_timestep=c.max_timestep,
            num_layers=c.num_layers,
            num_heads=c.num_heads,
            attn_dropout=c.dropout,
            resid_dropout=c.dropout,
            embed_dropout=c.dropout,
            encoder_factory=encoder_factory(c.hidden),
        )

    def build(self, obs_dim: int, act_dim: int) -> None:
        super().build(obs_dim, act_dim)
        self.target, self.scale = 0.0, 1.0

    def use_data(self, expert: TransitionData, general: TransitionData) -> None:
        """Each D_G row's episode start and return to go; the target and the scale."""
        first, returns = _episode_returns(general)
        self.start = torch.as_tensor(
            np.maximum.accumulate(np.where(first, np.arange(len(first)), 0))
        )
        self.rtg = torch.as_tensor(returns, dtype=torch.float32)
        self.scale = self.config.return_scale or float(np.abs(returns[first]).max()) or 1.0
        expert_first, expert_returns = _episode_returns(expert)
        self.target = _target(self.config.target_return, expert_returns[expert_first])

    def batch_tensors(
        self, data: TransitionData, index: torch.Tensor, kind: str = "dataset"
    ) -> dict[str, torch.Tensor]:
        """Windows ending at rows ``index`` (B,): (B, L) rows, left-padded within the episode."""
        assert self.normalizer is not None
        length = self.config.context_size
        rows = index[:, None] - torch.arange(length - 1, -1, -1)  # (B, L)
        start = self.start[index][:, None]
        mask = rows >= start
        rows = torch.where(mask, rows, start)
        keep = mask[..., None].float()
        steps = (rows - start + 1).clamp(max=self.config.max_timestep - 1)
        return {
            "obs": self.normalizer.obs(data.obs[rows].to(self.device)) * keep,
            "action": self.normalizer.action(data.action[rows].to(self.device)) * keep,
            "rtg": (self.rtg[rows][..., None] / self.scale).to(self.device) * keep,
            "timesteps": (steps * mask).to(self.device),
        }

    def d3rlpy_batch(self, batch: dict[str, torch.Tensor]) -> Any:
        from d3rlpy.torch_utility import TorchTrajectoryMiniBatch

        zeros = torch.zeros_like(batch["rtg"])
        return TorchTrajectoryMiniBatch(
            observations=batch["obs"],
            actions=batch["action"],
            rewards=zeros,  # DT reads returns to go only
            returns_to_go=batch["rtg"],
            terminals=zeros,
            timesteps=batch["timesteps"],
            masks=(batch["timesteps"] > 0).float(),
            device=self.d3rlpy_device,
        )

    def train_step(self, batches: Batches) -> dict[str, float]:
        return self.update(batches.dataset())

    def transformer_actions(
        self, obs: torch.Tensor, actions: torch.Tensor, rtg: torch.Tensor, steps: torch.Tensor
    ) -> torch.Tensor:
        """The action predicted at each window's last position (B, A)."""
        return self.impl.modules.transformer(obs, actions, rtg, steps)[:, -1]

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """As at an episode's first step (rollouts use :class:`DTSession`'s context)."""
        batch = obs.shape[0]
        rtg = torch.full((batch, 1, 1), self.target / self.scale, device=obs.device)
        zeros = torch.zeros(batch, 1, self.task.act_dim, device=obs.device)
        steps = torch.ones(batch, 1, dtype=torch.long, device=obs.device)
        return self.transformer_actions(obs[:, None], zeros, rtg, steps)

    def session(self, n_envs: int) -> DTSession:
        return DTSession(self, n_envs)

    def state(self) -> dict[str, Any]:
        return {**super().state(), "returns": {"target": self.target, "scale": self.scale}}

    def load_state(self, state: dict[str, Any]) -> None:
        super().load_state(state)
        self.target, self.scale = state["returns"]["target"], state["returns"]["scale"]


def _episode_returns(data: TransitionData) -> tuple[np.ndarray, np.ndarray]:
    """Bool (N,): each episode's first row; float64 (N,): Σ_{k≥t} r_k within the episode."""
    episode = data.episode.numpy()
    reward = data.label_reward.double().numpy()
    returns = np.empty_like(reward)
    running, previous = 0.0, None
    for i in range(len(reward) - 1, -1, -1):
        if episode[i] != previous:
            running, previous = 0.0, episode[i]
        running += reward[i]
        returns[i] = running
    return np.r_[True, episode_ends(episode)[:-1]], returns


def _target(spec: str, expert_returns: np.ndarray) -> float:
    if spec == "expert-mean":
        return float(expert_returns.mean())
    if spec == "expert-max":
        return float(expert_returns.max())
    try:
        return float(spec)
    except ValueError:
        raise ValueError(
            f"target_return={spec!r}: expected {' or '.join(TARGETS)} or a number"
        ) from None


class DTSession(StatelessSession):
    """Per env: the last K normalised observations and actions, returns to go and timesteps."""

    def __init__(self, learner: DTLearner, n_envs: int) -> None:
        super().__init__(learner, n_envs)
        self.context: list[dict[str, Any]] = [{} for _ in range(n_envs)]

    def reset(self, env_index: int, obs: np.ndarray) -> None:
        learner = self.learner
        self.context[env_index] = {
            "obs": [],
            "action": [],
            "rtg": [],
            "step": [],
            "t": 0,
            "rest": learner.target,
        }

    def act(self, obs: np.ndarray, active: list[int]) -> np.ndarray:
        learner, task = self.learner, self.learner.task
        length = learner.config.context_size
        for module in learner.modules().values():
            module.eval()
        with torch.no_grad():
            obs_n = learner.normalizer.obs(torch.as_tensor(obs[active], device=learner.device))
        # the last K steps of each env, right-aligned in zero-padded windows
        windows = {
            "obs": torch.zeros(len(active), length, task.obs_dim),
            "action": torch.zeros(len(active), length, task.act_dim),
            "rtg": torch.zeros(len(active), length, 1),
            "step": torch.zeros(len(active), length, dtype=torch.long),
        }
        for row, i in enumerate(active):
            ctx = self.context[i]
            ctx["t"] += 1
            ctx["obs"].append(obs_n[row])
            ctx["action"].append(torch.zeros(task.act_dim, device=learner.device))
            ctx["rtg"].append(ctx["rest"] / learner.scale)
            ctx["step"].append(min(ctx["t"], learner.config.max_timestep - 1))
            for key in windows:
                del ctx[key][:-length]
            n = len(ctx["obs"])
            windows["obs"][row, length - n :] = torch.stack(ctx["obs"])
            windows["action"][row, length - n :] = torch.stack(ctx["action"])
            windows["rtg"][row, length - n :, 0] = torch.tensor(ctx["rtg"])
            windows["step"][row, length - n :] = torch.tensor(ctx["step"])
        device = {key: value.to(learner.device) for key, value in windows.items()}
        with torch.no_grad():
            action_n = learner.transformer_actions(
                device["obs"], device["action"], device["rtg"], device["step"]
            ).clamp(-1.0, 1.0)
        for row, i in enumerate(active):
            self.context[i]["action"][-1] = action_n[row]
        return learner.normalizer.unaction(action_n).cpu().numpy()

    def observe(self, env_index: int, info: dict[str, Any]) -> None:
        """Subtract the step's label reward from the return still to come."""
        self.context[env_index]["rest"] -= float(info["critique_reward"])
