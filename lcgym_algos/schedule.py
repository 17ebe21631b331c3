"""Learning-rate schedules and the EMA of weights (diffusion_policy's training recipe).

* ``lr_factor``: constant, or a linear warm-up followed by a cosine decay to 0 at the last
  update (diffusers' ``get_cosine_schedule_with_warmup``, which Chi et al. use). The factor is
  a pure function of (update, total), so a resumed run needs no scheduler state. Policies and
  critics share it (:class:`Schedule`, one per run stage); a critic's ``"constant"`` schedule
  has no warm-up (its ``warmup_steps`` belong to ``"cosine"``).
* :class:`EMA`: θ̄ ← d θ̄ + (1 − d) θ with the warm-up decay d_k = 1 − (1 + k)^(−power), clipped
  to ``max_decay`` (Chi et al.'s ``EMAModel``: power 0.75, max 0.9999); buffers are copied.
"""

from __future__ import annotations

import dataclasses
import math

import torch
from torch import nn

SCHEDULES = ("constant", "cosine")


def lr_factor(update: int, total: int, schedule: str, warmup: int = 0) -> float:
    """Multiplier of the base learning rate for optimizer update ``update`` (0-based) of
    ``total``."""
    if schedule not in SCHEDULES:
        raise ValueError(f"lr_schedule must be one of {', '.join(SCHEDULES)}, got {schedule!r}")
    if update < warmup:
        return (update + 1) / warmup
    if schedule == "constant":
        return 1.0
    progress = (update - warmup) / max(1, total - warmup)
    return 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


@dataclasses.dataclass(frozen=True)
class Schedule:
    """The learning-rate schedule of one run stage: it restarts at the stage.

    Attributes:
        kind: ``"constant"`` or ``"cosine"`` (see :func:`lr_factor`).
        warmup: linear warm-up updates.
        horizon: the stage's planned updates (the cosine reaches 0 at the last).
    """

    kind: str
    warmup: int
    horizon: int

    def __post_init__(self) -> None:
        lr_factor(0, self.horizon, self.kind, self.warmup)  # a bad name fails before training

    def factor(self, update: int) -> float:
        """Multiplier of the base rate for the stage's update ``update`` (0-based)."""
        return lr_factor(update, self.horizon, self.kind, self.warmup)


def set_learning_rates(optimizers: list[torch.optim.Optimizer], factor: float) -> None:
    """Scale every param group's base learning rate (remembered as ``initial_lr``)."""
    for optimizer in optimizers:
        for group in optimizer.param_groups:
            group.setdefault("initial_lr", group["lr"])
            group["lr"] = group["initial_lr"] * factor


def set_base_rates(optimizers: list[torch.optim.Optimizer], base: float) -> None:
    """A stage's base learning rate for every param group, keeping the schedule's factor."""
    for optimizer in optimizers:
        for group in optimizer.param_groups:
            factor = group["lr"] / group.get("initial_lr", group["lr"])
            group["initial_lr"] = base
            group["lr"] = base * factor


class EMA:
    """Exponential moving average of a module's weights into a frozen copy (``average``)."""

    def __init__(self, average: nn.Module, power: float = 0.75, max_decay: float = 0.9999) -> None:
        self.average = average
        self.power, self.max_decay = power, max_decay
        for parameter in average.parameters():
            parameter.requires_grad_(False)

    def decay(self, update: int) -> float:
        """d after ``update`` optimizer updates (0 at the first: the copy starts at θ)."""
        return min(self.max_decay, max(0.0, 1.0 - (1.0 + update) ** -self.power))

    @torch.no_grad()
    def step(self, model: nn.Module, update: int) -> None:
        """Fold ``model``'s weights after its ``update``-th update (0-based) into the average."""
        d = self.decay(update)
        for average, current in zip(self.average.parameters(), model.parameters(), strict=True):
            average.mul_(d).add_(current.detach(), alpha=1.0 - d)
        for average, current in zip(self.average.buffers(), model.buffers(), strict=True):
            average.copy_(current)
