"""Two-stage offline-RL recipes of the paper's table (TD3+BC, EDP): pretrain, then fine-tune.

The paper gives each stage its own α, learning rate and epochs and says no more; lcgym reads
the stages as the IL setting's two datasets: **pretrain on D_G** (all the data, label rewards),
then **fine-tune on D_E** (the expert episodes, their label rewards), the same networks and
optimizer moments throughout. Length: ``steps`` > 0 counts all updates, the last
``finetune_steps`` of which fine-tune; otherwise ``epochs`` over D_G plus ``finetune_epochs``
over D_E (``finetune_steps`` > 0 overrides the latter). A learning-rate schedule (warm-up +
cosine) restarts at the second stage: each stage settles at its own rate, rather than the
fine-tuning running at the tail of one decay spanning both.
"""

from __future__ import annotations

from typing import Any

import torch

from lcgym_algos.data import TransitionData
from lcgym_algos.sampling import epochs_to_steps
from lcgym_algos.schedule import lr_factor


class PretrainThenFinetune:
    """Mixin of a :class:`~lcgym_algos.base.Learner` whose config has ``finetune_steps``,
    ``finetune_epochs``, ``lr`` and ``finetune_lr``; it draws ``"dataset"`` (D_G) batches,
    then ``"expert"`` (D_E) batches."""

    config: Any
    run: Any
    step: int
    epoch_data: str
    expert_rows = 0

    def fit(self, expert: TransitionData, *args: Any, **kwargs: Any) -> list[dict[str, float]]:
        """As :meth:`Learner.fit`; the fine-tuning length needs D_E's size first."""
        self.expert_rows = len(expert)
        return super().fit(expert, *args, **kwargs)  # type: ignore[misc]

    def finetune_steps(self) -> int:
        """Fine-tuning updates: ``finetune_steps``, else ``finetune_epochs`` over D_E."""
        c = self.config
        if c.finetune_steps > 0:
            return c.finetune_steps
        return epochs_to_steps(c.finetune_epochs, self.expert_rows, c.batch_size * c.grad_accum)

    def total_steps(self, n: int) -> int:
        """All updates, for ``n`` D_G rows."""
        c, run = self.config, self.run
        if run.steps > 0:
            return run.steps
        return epochs_to_steps(run.epochs, n, c.batch_size * c.grad_accum) + self.finetune_steps()

    def pretrain_steps(self, total: int) -> int:
        """Updates before fine-tuning begins, of ``total`` in all."""
        return max(0, total - self.finetune_steps())

    def last_stage_start(self, expert: TransitionData, general: TransitionData) -> int:
        """Updates before fine-tuning begins (the pretraining stage's length)."""
        self.expert_rows = len(expert)
        rows = len(expert if self.epoch_data == "expert" else general)  # as the loop counts
        return self.pretrain_steps(self.total_steps(rows))

    def finetuning(self, general_rows: int) -> bool:
        """Whether update ``step + 1`` is in the fine-tuning stage."""
        return self.step >= self.pretrain_steps(self.total_steps(general_rows))

    def lr_factor(self, update: int, horizon: int) -> float:
        """The schedule's multiplier within the stage of ``update`` (each stage its own run)."""
        c = self.config
        start = self.pretrain_steps(horizon)
        if update >= start:
            return lr_factor(update - start, horizon - start, c.lr_schedule, c.warmup_steps)
        return lr_factor(update, start, c.lr_schedule, c.warmup_steps)

    def set_stage_rates(self, optimizers: list[torch.optim.Optimizer], finetune: bool) -> None:
        """The stage's base learning rate, keeping the loop's schedule factor."""
        base = self.config.finetune_lr if finetune else self.config.lr
        for optimizer in optimizers:
            for group in optimizer.param_groups:
                factor = group["lr"] / group.get("initial_lr", group["lr"])
                group["initial_lr"] = base
                group["lr"] = base * factor
