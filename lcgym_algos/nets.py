"""Small network builders shared by learners and critics."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh, "mish": nn.Mish, "gelu": nn.GELU}


def mlp(
    in_dim: int, hidden: Sequence[int], out_dim: int, activation: str = "relu"
) -> nn.Sequential:
    """Linear → activation for each hidden size, then a linear output layer."""
    if activation not in ACTIVATIONS:
        raise ValueError(f"unknown activation {activation!r}; known: {', '.join(ACTIVATIONS)}")
    layers: list[nn.Module] = []
    last = in_dim
    for width in hidden:
        layers += [nn.Linear(last, width), ACTIVATIONS[activation]()]
        last = width
    layers.append(nn.Linear(last, out_dim))
    return nn.Sequential(*layers)


class TanhGaussianPolicy(nn.Module):
    """π(a|s) = tanh(N(μ(s), σ(s))) with μ, log σ from one MLP trunk (DWBC, DemoDICE).

    Shapes: obs (B, O) → μ, log σ (B, A); actions live in (−1, 1). ``log_prob`` is per action
    dimension (B, A) with the tanh change of variables; ``mode`` is tanh(μ).
    """

    LOG_STD = (-5.0, 2.0)
    MEAN = (-9.0, 9.0)
    EDGE = 1e-6  # actions at ±1 are moved inside the open interval before atanh

    def __init__(self, obs_dim: int, hidden: Sequence[int], act_dim: int, activation: str) -> None:
        super().__init__()
        self.trunk = mlp(obs_dim, hidden, 2 * act_dim, activation)
        self.act_dim = act_dim

    def _params(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = self.trunk(obs).split(self.act_dim, dim=-1)
        return mean.clamp(*self.MEAN), log_std.clamp(*self.LOG_STD)

    def log_prob(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """log π(a|s) per dimension (B, A) of actions ``action`` (B, A) in [−1, 1]."""
        mean, log_std = self._params(obs)
        a = action.clamp(-1 + self.EDGE, 1 - self.EDGE)
        u = torch.atanh(a)
        gaussian = -0.5 * ((u - mean) / log_std.exp()) ** 2 - log_std - 0.5 * math.log(2 * math.pi)
        return gaussian - torch.log1p(-(a**2))

    def mode(self, obs: torch.Tensor) -> torch.Tensor:
        """tanh(μ(s)) (B, A): the action at evaluation."""
        return torch.tanh(self._params(obs)[0])
