"""Behaviour policies for data collection: expert, noisy expert, ε-random mixtures, random.

Every behaviour acts from the expert action the labelled env reports in
``info["expert_action"]`` and a per-episode :class:`numpy.random.Generator`, so an episode is a
pure function of (env seed, behaviour, behaviour seed).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

BehaviourKind = Literal["expert", "noisy", "epsilon", "random"]
KINDS: tuple[str, ...] = ("expert", "noisy", "epsilon", "random")


@dataclass(frozen=True)
class Behaviour:
    """How a collection episode chooses its actions.

    Attributes:
        name: identifier stored in dataset metadata (e.g. ``"noisy-0.10"``).
        kind: ``expert`` (π_E), ``noisy`` (π_E + Gaussian noise), ``epsilon`` (a uniform random
            action with probability ε, else π_E) or ``random`` (uniform over the action box).
        noise: Gaussian std of the ``noisy`` kind, as a fraction of each action dimension's
            half-range (0.1 on a ±0.5 m axis is a 5 cm std).
        epsilon: per-step random-action probability of the ``epsilon`` kind.
    """

    name: str
    kind: BehaviourKind
    noise: float = 0.0
    epsilon: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown behaviour kind {self.kind!r}; known: {', '.join(KINDS)}")
        if self.noise < 0 or not 0 <= self.epsilon <= 1:
            raise ValueError(f"behaviour {self.name!r}: need noise >= 0 and 0 <= epsilon <= 1")

    @property
    def is_expert(self) -> bool:
        """Episodes of this behaviour form the expert dataset D_E."""
        return self.kind == "expert"

    def act(
        self,
        expert_action: np.ndarray,
        low: np.ndarray,
        high: np.ndarray,
        rng: np.random.Generator,
    ) -> np.ndarray:
        """The action at one step (float32, inside ``[low, high]``)."""
        expert_action = np.asarray(expert_action, dtype=np.float64)
        if self.kind == "expert":
            action = expert_action
        elif self.kind == "noisy":
            half_range = (high - low) / 2.0
            action = (
                expert_action + rng.normal(0.0, self.noise, size=expert_action.shape) * half_range
            )
        elif self.kind == "epsilon" and rng.random() >= self.epsilon:
            action = expert_action
        else:
            action = rng.uniform(low, high)
        return np.clip(action, low, high).astype(np.float32)
