"""Multi-head classifier C_φ (the LC-*-classifier baselines): shared MLP + one head per slot."""

from __future__ import annotations

import dataclasses
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from lcgym.core.task import Task
from lcgym_algos.critics.base import Critic, CriticConfig, FeatureFn, Targets
from lcgym_algos.critics.registry import register_critic
from lcgym_algos.critics.report import chunks
from lcgym_algos.data import TransitionData
from lcgym_algos.init import init_weights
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
    ``components``: the loss (training and L_LC) averages only the heads of those parts
    (<T>: stage, <A>: optimal, <M>: one per guidance slot); the others stay untrained.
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
        scored: tuple[int, ...] | None = None,
    ) -> None:
        super().__init__(config, obs_dim, act_dim, features)
        if not classes:
            raise ValueError("a classifier needs the classes of every head")
        *encoder, width = config.hidden
        self.encoder = nn.Sequential(
            mlp(self.input_dim, encoder, width, config.activation), nn.ReLU()
        )
        self.heads = nn.ModuleList(nn.Linear(width, c) for c in classes)
        self.scored = None if scored is None else torch.tensor(scored, dtype=torch.long)
        """Heads the loss averages (``config.components``'s); None: all of them."""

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
        stacked = torch.stack(per_head, dim=1)
        if self.scored is not None:
            stacked = stacked[:, self.scored.to(stacked.device)]
        return stacked.mean(dim=1)


def _build(
    config: ClassifierConfig,
    task: Task,
    labels: list[str],
    generator: torch.Generator,
    extra: dict[str, Any],
    features: FeatureFn | None,
) -> ClassifierCritic:
    del labels, extra
    classes = config.classes or tuple(len(h.classes) for h in task.schema.heads)
    scored = None
    if config.components != "TAM":
        heads = task.schema.heads
        scored = tuple(i for i, h in enumerate(heads) if h.component in config.components)
        if not scored:
            raise ValueError(
                f"critic.components={config.components!r}: task {task.name!r} has no "
                "classifier head of those parts"
            )
    critic = ClassifierCritic(config, task.obs_dim, task.act_dim, classes, features, scored)
    return init_weights(critic, generator)


def _scores(
    critic: ClassifierCritic,
    obs: torch.Tensor,
    action: torch.Tensor,
    data: TransitionData,
    task: Task,
    chunk: int,
    max_generate: int,
) -> dict[str, Any]:
    """<A>: P(good) of the <A> head; <T>, <M>: the argmax of their heads."""
    del task, max_generate
    parts = [critic.logits(obs[i], action[i]) for i in chunks(len(data), chunk)]
    heads = [torch.cat([p[h] for p in parts]) for h in range(len(parts[0]))]
    return {
        "a_score": heads[1].softmax(-1)[:, 1].cpu().numpy(),
        "a_pred": heads[1].argmax(-1).cpu().numpy(),
        "t_pred": heads[0].argmax(-1).cpu().numpy(),
        "m_pred": torch.stack([h.argmax(-1) for h in heads[2:]], 1).cpu().numpy(),
    }


register_critic("classifier", ClassifierConfig, _build, scores=_scores)
