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

    Shapes: obs (B, O) → μ, log σ (B, A); actions (B, A) in [−1, 1]. ``log_prob`` is per
    action dimension (B, A) with the tanh change of variables; ``mode`` is tanh(μ)/``SPAN``.
    The distribution lives on (−SPAN, SPAN) and actions are scaled by SPAN before atanh:
    demonstrations at the bounds (BoxClose's lowest targets, a closed gripper: ±1 after
    normalisation) then sit at atanh(0.99) ≈ 2.6 instead of atanh(1 − 1e-6) ≈ 7.3, where the
    mean cannot follow them (measured: 0.15 normalised z error and 0% success without).
    """

    LOG_STD = (-5.0, 2.0)
    MEAN = (-9.0, 9.0)
    SPAN = 0.99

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
        a = self.SPAN * action.clamp(-1.0, 1.0)
        u = torch.atanh(a)
        gaussian = -0.5 * ((u - mean) / log_std.exp()) ** 2 - log_std - 0.5 * math.log(2 * math.pi)
        return gaussian - torch.log1p(-(a**2)) - math.log(self.SPAN)

    def mode(self, obs: torch.Tensor) -> torch.Tensor:
        """tanh(μ(s))/SPAN (B, A), clamped to [−1, 1]: the action at evaluation."""
        return (torch.tanh(self._params(obs)[0]) / self.SPAN).clamp(-1.0, 1.0)
