"""The one place for batch order, epochs → updates, and the seeds of the random streams."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

CRITIC_STREAM = 0xC217
"""Spawn key of the critic's random stream (separate from the policy's)."""

EXPERT_SUBSET_STREAM = 0xE5B5
"""Spawn key of the choice of expert episodes kept by a data-scarcity run."""


def stream_seed(seed: int, stream: int) -> int:
    """Seed of random stream ``stream`` of a run seeded with ``seed`` (NumPy SeedSequence)."""
    return int(np.random.SeedSequence([int(seed), stream]).generate_state(1)[0])


def critic_seed(seed: int) -> int:
    """Seed of the critic generator of a learner seeded with ``seed``."""
    return stream_seed(seed, CRITIC_STREAM)


def epochs_to_steps(epochs: float, n: int, per_update: int) -> int:
    """Optimizer updates of ``epochs`` passes over ``n`` samples, ``per_update`` samples each.

    One rule everywhere: ceil (a fractional last pass still gets its update), at least 1.
    """
    return max(1, math.ceil(epochs * n / per_update))


class BatchSampler:
    """Row indices of batches: shuffled passes over ``n`` rows, the incomplete tail dropped.

    A pass is a ``torch.randperm`` from ``generator``, drawn when the previous one runs out (not
    before), so draws from the same generator in between (init, diffusion noise) keep their
    order. :meth:`state_dict` lets a resumed run continue mid-pass.
    """

    def __init__(self, n: int, batch_size: int, generator: torch.Generator) -> None:
        self.n, self.size = n, min(batch_size, n)
        self.generator = generator
        self.order: torch.Tensor | None = None
        self.cursor = 0

    def next(self) -> torch.Tensor:
        """The next batch of row indices (``batch_size`` of them, or ``n`` if fewer)."""
        if self.order is None or self.cursor + self.size > self.n:
            self.order, self.cursor = torch.randperm(self.n, generator=self.generator), 0
        index = self.order[self.cursor : self.cursor + self.size]
        self.cursor += self.size
        return index

    def state_dict(self) -> dict[str, Any]:
        return {"order": self.order, "cursor": self.cursor}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.order, self.cursor = state["order"], int(state["cursor"])


class Samplers(dict[str, BatchSampler]):
    """Named batch samplers checkpointed together (a run stage's stream)."""

    def state_dict(self) -> dict[str, Any]:
        return {name: sampler.state_dict() for name, sampler in self.items()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for name, sampler_state in state.items():
            self[name].load_state_dict(sampler_state)
