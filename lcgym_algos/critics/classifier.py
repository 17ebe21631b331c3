"""Multi-head classifier C_φ (the LC-*-classifier baselines): shared MLP + one head per slot."""

from __future__ import annotations

import dataclasses

import torch
import torch.nn.functional as F
from torch import nn

from lcgym_algos.critics.base import Critic, CriticConfig, FeatureFn, Targets
from lcgym_algos.data import TransitionData
from lcgym_algos.nets import mlp


@dataclasses.dataclass
class ClassifierConfig(CriticConfig):
    """C_φ hyperparameters (paper: [256, 256] ReLU encoder, batch 256, lr 1e-4).

    Attributes:
        hidden: shared encoder sizes (the last one feeds every head).
        activation: hidden activation.
        classes: classes per head (empty: those of the task's label schema).

    The training recipe (``holdout``, ``schedule``, ``warmup_steps``, ``eval_every``,
    ``patience``, ``features``) is :class:`~lcgym_algos.critics.base.CriticConfig`'s; the
    defaults are the paper's (all of D_G, constant lr, fixed epochs, no task features).
    """

    kind: str = "classifier"
    hidden: tuple[int, ...] = (256, 256)
    activation: str = "relu"
    classes: tuple[int, ...] = ()


class ClassifierCritic(Critic):
    """Per-sample loss (1/H) Σ_h CE(C_φ^h(s, a), c^h) over the H heads <T>, <A>, <M>_k
    (the classifier objective of the paper's LC-*-classifier appendix)."""

    config: ClassifierConfig

    def __init__(
        self,
        config: ClassifierConfig,
        obs_dim: int,
        act_dim: int,
        classes: tuple[int, ...],
        features: FeatureFn | None = None,
    ) -> None:
        super().__init__(config, obs_dim, act_dim, features)
        if not classes:
            raise ValueError("a classifier needs the classes of every head")
        *encoder, width = config.hidden
        self.encoder = nn.Sequential(
            mlp(self.input_dim, encoder, width, config.activation), nn.ReLU()
        )
        self.heads = nn.ModuleList(nn.Linear(width, c) for c in classes)

    def targets(self, data: TransitionData) -> Targets:
        return {"codes": data.codes}

    def logits(self, obs: torch.Tensor, action: torch.Tensor) -> list[torch.Tensor]:
        """One (B, C_h) logit tensor per head of normalised ``obs`` (B, O), ``action`` (B, A)."""
        features = self.encoder(self.inputs(obs, action))
        return [head(features) for head in self.heads]

    def loss(self, obs: torch.Tensor, action: torch.Tensor, targets: Targets) -> torch.Tensor:
        codes = targets["codes"]
        per_head = [
            F.cross_entropy(logits, codes[:, h], reduction="none")
            for h, logits in enumerate(self.logits(obs, action))
        ]
        return torch.stack(per_head, dim=1).mean(dim=1)
