"""TD3+BC (Fujimoto & Gu 2021) on label rewards, a baseline of the paper's Table 3 (via d3rlpy).

The actor minimises λ · (−Q(s, π(s))) + (π(s) − a)², λ = α / mean|Q| (d3rlpy's TD3+BC: twin
critics, target policy smoothing, delayed actor updates). The paper's table gives two stages,
"Pretrain" and "FT", each with its own batch, α, learning rate and epochs: pretraining on D_G,
fine-tuning on D_E (:func:`lcgym_algos.loop.two_stage_plan`; the stage sets α and the rates).

Shapes: obs (B, O) normalised, actions (B, A) in [−1, 1], rewards and terminals (B, 1).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import torch

from lcgym_algos.d3rlpy_adapter import (
    D3rlpyConfig,
    D3rlpyLearner,
    actor_critic_fields,
    make_d3rlpy_config,
)
from lcgym_algos.data import TransitionData
from lcgym_algos.fields import positive
from lcgym_algos.loop import PolicyStage, two_stage_plan

if TYPE_CHECKING:
    from lcgym_algos.loop import Batches


@dataclasses.dataclass
class TD3PlusBCConfig(D3rlpyConfig):
    """TD3+BC (paper's table "Hyperparameters", TD3+BC rows; d3rlpy's defaults elsewhere).

    Attributes:
        lr: actor and critic learning rate while pretraining ("Pretrain Learning Rate").
        alpha: α while pretraining ("Pretrain Alpha").
        finetune_lr: learning rate while fine-tuning on D_E ("FT Learning Rate").
        finetune_alpha: α while fine-tuning ("FT Alpha").
        finetune_epochs: fine-tuning passes over D_E ("FT Epochs").
        finetune_steps: fine-tuning updates when > 0 (overrides ``finetune_epochs``).
        hidden: hidden sizes of actor and critic MLPs (d3rlpy's default).
        gamma: discount.
        tau: target-network soft update rate.

    The run settings: ``epochs`` counts the pretraining passes over D_G ("Pretrain Epochs");
    ``steps`` > 0 counts all updates instead (the last ``finetune_steps`` of them fine-tune).
    """

    algo: str = "TD3PlusBCConfig"
    batch_size: int = positive(128)
    lr: float = positive(1e-3)
    alpha: float = 1e-3
    finetune_lr: float = positive(1e-3)
    finetune_alpha: float = 1e-3
    finetune_epochs: float = 1001
    finetune_steps: int = 0
    hidden: tuple[int, ...] = (256, 256)
    gamma: float = 0.99
    tau: float = 0.005


class TD3PlusBCLearner(D3rlpyLearner):
    """d3rlpy TD3+BC, pretrained on D_G, then fine-tuned on D_E."""

    config: TD3PlusBCConfig
    data_needs = ("expert", "dataset")

    def d3rlpy_config(self) -> Any:
        c = self.config
        return make_d3rlpy_config(
            "TD3PlusBCConfig",
            c.batch_size,
            c.options,
            actor_learning_rate=c.lr,
            critic_learning_rate=c.lr,
            alpha=c.alpha,
            **actor_critic_fields(c),
        )

    def batch_tensors(
        self, data: TransitionData, index: torch.Tensor, kind: str = "expert"
    ) -> dict[str, torch.Tensor]:
        """D_E batches carry the RL fields too (fine-tuning is TD learning on D_E)."""
        return super().batch_tensors(data, index, "dataset")

    def policy_plan(self, expert_rows: int, general_rows: int) -> list[PolicyStage]:
        rows = expert_rows if self.epoch_data == "expert" else general_rows
        return two_stage_plan(self, rows, expert_rows, self.stage_step)

    def train_step(self, batches: Batches) -> dict[str, float]:
        """A pretraining update (see :meth:`stage_step`)."""
        return self.stage_step(batches, False)

    def stage_step(self, batches: Batches, finetune: bool) -> dict[str, float]:
        """One update at the stage's α: on D_G batches, or on D_E batches when fine-tuning."""
        self.impl._alpha = self.config.finetune_alpha if finetune else self.config.alpha
        losses = self.update(batches.expert() if finetune else batches.dataset())
        return {"loss": losses["critic_loss"], "finetune": float(finetune), **losses}
