"""The critic interface: one per-sample loss L_critic(s, a, target), differentiable in a.

The six LC variants are {BC, DP} × {captioner, reward, classifier}: a learner only calls
:meth:`Critic.loss`. Critics are trained on D_G (:meth:`Critic.fit`), then frozen.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from typing import Any

import torch
from torch import nn
from tqdm.auto import tqdm

from lcgym_algos.data import Normalizer, TransitionData, normalized_batch
from lcgym_algos.sampling import BatchSampler, epochs_to_steps

Targets = dict[str, torch.Tensor]


@dataclasses.dataclass
class CriticConfig:
    """Fields every critic has.

    Attributes:
        kind: ``"captioner"``, ``"reward"`` or ``"classifier"``.
        epochs: training epochs over D_G (used when ``steps`` is 0).
        steps: optimizer updates; 0 derives them from ``epochs``.
        batch_size: samples per update.
        lr: learning rate.
    """

    kind: str = ""
    epochs: float = 100
    steps: int = 0
    batch_size: int = 256
    lr: float = 1e-4

    def total_steps(self, n: int) -> int:
        """``steps``, or the updates of ``epochs`` over ``n`` rows of D_G."""
        if self.steps > 0:
            return self.steps
        return epochs_to_steps(self.epochs, n, self.batch_size)


def take(targets: Targets, index: torch.Tensor, device: torch.device) -> Targets:
    """The rows ``index`` of every target tensor, on ``device``."""
    return {key: value[index].to(device) for key, value in targets.items()}


class Critic(nn.Module, ABC):
    """A frozen scorer of (s, a) against the label of the expert transition."""

    def __init__(self, config: CriticConfig, obs_dim: int, act_dim: int) -> None:
        super().__init__()
        self.config = config
        self.obs_dim, self.act_dim = obs_dim, act_dim

    @abstractmethod
    def targets(self, data: TransitionData) -> Targets:
        """Per-sample targets of ``data`` (indexable by transition)."""

    @abstractmethod
    def loss(self, obs: torch.Tensor, action: torch.Tensor, targets: Targets) -> torch.Tensor:
        """Per-sample loss (B,) of normalized (s, a) against ``targets``; differentiable in a."""

    def fit(
        self,
        data: TransitionData,
        normalizer: Normalizer,
        generator: torch.Generator,
        progress: bool = True,
    ) -> list[float]:
        """Minimise the mean loss on ``data`` (D_G); returns the loss per update."""
        device = next(self.parameters()).device
        targets = self.targets(data)
        optimizer = torch.optim.Adam(
            [p for p in self.parameters() if p.requires_grad], self.config.lr
        )
        return self._train(
            data,
            normalizer,
            targets,
            optimizer,
            self.config.total_steps(len(data)),
            self.config.batch_size,
            generator,
            device,
            progress,
            "critic",
        )

    def _train(
        self,
        data: TransitionData,
        normalizer: Normalizer,
        targets: Targets,
        optimizer: torch.optim.Optimizer,
        steps: int,
        batch_size: int,
        generator: torch.Generator,
        device: torch.device,
        progress: bool,
        desc: str,
        grad_accum: int = 1,
    ) -> list[float]:
        self.train()
        losses: list[float] = []
        sampler = BatchSampler(len(data), batch_size, generator)
        bar = tqdm(
            range(steps), desc=f"{self.config.kind} {desc}", disable=None if progress else True
        )
        for _ in bar:
            optimizer.zero_grad(set_to_none=True)
            total = 0.0
            for _ in range(grad_accum):
                index = sampler.next()
                batch = normalized_batch(data, normalizer, device, index)
                targets_b = take(targets, index, device)
                loss = self.loss(batch["obs"], batch["action"], targets_b).mean() / grad_accum
                loss.backward()
                total += float(loss.detach())
            optimizer.step()
            losses.append(total)
        self.freeze()
        return losses

    def freeze(self) -> None:
        """Eval mode and no gradients into the critic's parameters."""
        self.eval()
        for parameter in self.parameters():
            parameter.requires_grad_(False)
            parameter.grad = None

    def extra_state(self) -> dict[str, Any]:
        """Non-tensor state to save beside the weights (e.g. a tokenizer)."""
        return {}
