"""The learner contract (d3rlpy style): what a learner implements and what it gets for free.

A learner is a config dataclass (documented fields, registered by name) plus a class::

    learner = make_learner("lc-bc", task="boxclose", steps=2000)
    learner.fit(expert_data, general_data, evaluator=..., checkpoint_dir="runs/x")
    actions = learner.predict(obs)          # (O,) -> (A,) or (B, O) -> (B, A)
    learner.save("model/"); same = load_learner("model/")

It declares the data it trains on (``data_needs``: D_E batches, D_G batches, whole-dataset
batches with terminals and label rewards), its stages (:meth:`Learner.policy_plan`) and owns
its update (:meth:`Learner.train_step`: its optimizers, its steps); the one run loop
(:mod:`lcgym_algos.run`, stages built by :mod:`lcgym_algos.loop`) owns logging, evaluation,
checkpoints and resume. :class:`GradientLearner` is the common case: one loss, backpropagated
with gradient accumulation into every optimizer.
"""

from __future__ import annotations

import json
from abc import ABC, abstractmethod
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import torch

from lcgym.core.task import get_task
from lcgym.utils import file_sha256
from lcgym_algos.config import (
    CONFIG_VERSION,
    LearnerConfig,
    RunSettings,
    config_changes,
    config_record,
    critic_of,
    resolve_device,
)
from lcgym_algos.critics import Critic, critic_from_state, critic_state
from lcgym_algos.critique import CritiqueTerm
from lcgym_algos.data import RL_FIELDS, Normalizer, TransitionData, normalized_batch
from lcgym_algos.loop import (
    Batches,
    Evaluator,
    PolicyStage,
    check_data,
    learner_stages,
    plan,
)
from lcgym_algos.run import Run, Stage, execute
from lcgym_algos.sampling import critic_seed, epochs_to_steps

MODEL_CHECKSUM_KEY = "model_sha256"
"""Key of ``config.json`` holding the sha256 of ``model.pt`` (saves before it had none)."""

CHECKPOINT = "checkpoint.pt"
"""A run folder's one checkpoint: the last stage touched, its progress and state."""

if TYPE_CHECKING:
    from lcgym_algos.train_log import TrainLogger


class Learner(ABC):
    """Base class: the contract a learner implements, plus predict and save/load."""

    data_needs: ClassVar[tuple[str, ...]] = ("expert",)
    """Batch streams :meth:`train_step` draws (``"expert"``, ``"general"``, ``"dataset"``)."""
    epoch_data: ClassVar[str] = "expert"
    """The data whose passes ``run.epochs`` counts."""

    def __init__(self, config: LearnerConfig, name: str, run: RunSettings | None = None) -> None:
        config.check()
        self.config = config
        self.run = run if run is not None else RunSettings()
        self.run.check()
        self.name = name
        self.task = get_task(config.task)
        self.device = resolve_device(config.device)
        self.generator = torch.Generator().manual_seed(config.seed)
        self.critic_generator = torch.Generator().manual_seed(critic_seed(config.seed))
        self.normalizer: Normalizer | None = None
        self.critic: Critic | None = None
        self.critique: CritiqueTerm | None = None
        self.step = 0
        self.history: list[dict[str, float]] = []

    # ------------------------------------------------------------------ to implement
    @abstractmethod
    def build(self, obs_dim: int, act_dim: int) -> None:
        """Create networks and optimizers (called once the data dims are known)."""

    @abstractmethod
    def modules(self) -> dict[str, torch.nn.Module]:
        """Modules whose state is saved (besides the normalizer)."""

    @abstractmethod
    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        """Optimizers whose state a checkpoint restores."""

    @abstractmethod
    def train_step(self, batches: Batches) -> dict[str, float]:
        """One update (step ``self.step + 1``) from ``batches``; returns its logged losses."""

    @abstractmethod
    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """Normalized actions (B, A) for normalized observations (B, O)."""

    # ------------------------------------------------------------------ hooks
    def use_data(self, expert: TransitionData, general: TransitionData) -> None:  # noqa: B027
        """Optional hook, before the first update with the normalizer fitted: what a learner
        derives from the data besides batches (initial states, a selection, expert states)."""

    def stages_before_policy(
        self, expert: TransitionData, general: TransitionData, logger: TrainLogger | None
    ) -> list[Stage]:
        """Optional hook: run stages of what the learner trains from the data before its
        policy (ILID's discriminator), with the normalizer fitted; ``logger`` is the run's
        (:func:`lcgym_algos.loop.stage_logger` makes a stage's own). None by default."""
        return []

    def batch_tensors(
        self, data: TransitionData, index: torch.Tensor, kind: str = "expert"
    ) -> dict[str, torch.Tensor]:
        """Normalized tensors of rows ``index`` on the device (``"dataset"``: + RL fields)."""
        assert self.normalizer is not None
        fields = RL_FIELDS if kind == "dataset" else ()
        return normalized_batch(data, self.normalizer, self.device, index, fields=fields)

    def session(self, n_envs: int) -> Any:
        """Per-env acting state for evaluation (stateless by default)."""
        from lcgym_algos.evaluation import StatelessSession

        return StatelessSession(self, n_envs)

    # ------------------------------------------------------------------ API
    def create(self, obs_dim: int | None = None, act_dim: int | None = None) -> Learner:
        """Build the networks for the task's dims on the configured device."""
        self.build(obs_dim or self.task.obs_dim, act_dim or self.task.act_dim)
        for module in self.modules().values():
            module.to(self.device)
        return self

    def policy_plan(self, expert_rows: int, general_rows: int) -> list[PolicyStage]:
        """The policy's planned stages for data of these sizes: one, ``policy``, of
        ``run.steps`` or ``run.epochs`` over the ``epoch_data`` rows, by
        :meth:`train_step`."""
        c = self.run
        n = expert_rows if self.epoch_data == "expert" else general_rows
        per_update = self.config.batch_size * self.config.grad_accum
        updates = c.steps if c.steps > 0 else epochs_to_steps(c.epochs, n, per_update)
        return [PolicyStage("policy", updates, self.train_step)]

    def fit(
        self,
        expert: TransitionData,
        general: TransitionData | None = None,
        steps: int | None = None,
        epochs: float | None = None,
        evaluator: Evaluator | None = None,
        logger: TrainLogger | None = None,
        checkpoint_dir: str | Path | None = None,
        progress: bool = True,
        announce: Callable[[str], None] | None = None,
    ) -> list[dict[str, float]]:
        """Train on D_E (and D_G); resumes from ``checkpoint_dir`` if it holds a checkpoint.

        The run (:func:`lcgym_algos.loop.learner_stages`): the critic's stages when the config
        has a critic not yet trained (on D_G less its held-out episodes), then the policy's
        (:meth:`stages_before_policy`, :meth:`policy_plan`). Its length is ``steps`` policy
        updates, else ``epochs`` over the ``epoch_data``, else the run settings'. The normalizer
        is fit on D_G. ``checkpoint_dir`` holds one resumable ``checkpoint.pt``; with ``logger``
        the critic's rows go to ``<logger dir>/critic`` (ILID's discriminator's to
        ``<logger dir>/discriminator``). ``announce`` gets the plan, ETAs and resume points as lines
        of text. Returns the log rows (step, losses, metrics).
        """
        general = general if general is not None else expert
        check_data(self, expert, general)
        total = steps
        if total is None and epochs is not None:
            n = len(expert if self.epoch_data == "expert" else general)
            total = epochs_to_steps(epochs, n, self.config.batch_size * self.config.grad_accum)
        if self.normalizer is None:
            self.normalizer = Normalizer.fit(general).to(self.device)
            self.create()
        stages = learner_stages(self, expert, general, total, evaluator, logger)
        checkpoint = Path(checkpoint_dir) / CHECKPOINT if checkpoint_dir else None
        if announce is not None and (checkpoint is None or not checkpoint.exists()):
            planned = sum(s.updates for s in stages if s.trainable.label == self.name)
            announce(plan(self, planned, expert, general, evaluator is not None))
        run = Run(
            checkpoint, config_record(self.config, self.run), config_changes, progress, announce
        )
        execute(stages, run)
        return self.history

    @torch.no_grad()
    def predict(self, obs: Any) -> np.ndarray:
        """Actions in env units for one observation (O,) or a batch (B, O)."""
        if self.normalizer is None:
            raise RuntimeError(f"{self.name}: fit() or load() before predict()")
        array = np.asarray(obs, dtype=np.float32)
        single = array.ndim == 1
        batch = array[None] if single else array
        if batch.ndim != 2 or batch.shape[1] != self.task.obs_dim:
            raise ValueError(
                f"{self.name} expects observations of shape ({self.task.obs_dim},) or "
                f"(B, {self.task.obs_dim}), got {array.shape}"
            )
        for module in self.modules().values():
            module.eval()
        obs_n = self.normalizer.obs(torch.as_tensor(batch, device=self.device))
        actions = self.normalizer.unaction(self.act(obs_n).clamp(-1.0, 1.0)).cpu().numpy()
        return actions[0] if single else actions

    # ------------------------------------------------------------------ persistence
    def state(self) -> dict[str, Any]:
        """Weights of every module, the normalizer and the critic, with the learner's name."""
        assert self.normalizer is not None
        state: dict[str, Any] = {
            "algorithm": self.name,
            "modules": {k: m.state_dict() for k, m in self.modules().items()},
            "normalizer": self.normalizer.state_dict(),
        }
        if self.critic is not None:
            state["critic"] = critic_state(self.critic)
        return state

    def load_state(self, state: dict[str, Any]) -> None:
        """Rebuild the networks and load :meth:`state`; another learner's: ValueError."""
        self.normalizer = Normalizer(self.task.obs_dim, self.task.act_dim)
        self.normalizer.load_state_dict(state["normalizer"])
        self.normalizer.to(self.device)
        self.create()
        self.check_state(state)
        for key, module in self.modules().items():
            module.load_state_dict(state["modules"][key])
        critic_config = critic_of(self.config)
        if "critic" in state and critic_config is not None:
            self.critic = critic_from_state(
                critic_config, self.task.name, state["critic"], self.device
            )

    def check_state(self, state: dict[str, Any]) -> None:
        """A :meth:`state` of this learner (its name, when recorded, and its modules), else
        ValueError naming both learners."""
        saved = state.get("algorithm")
        if saved is not None and saved != self.name:
            raise ValueError(f"weights of learner {saved!r} cannot load into {self.name!r}")
        modules = sorted(state.get("modules", {}))
        if modules != sorted(self.modules()):
            raise ValueError(
                f"weights of modules {modules} cannot load into {self.name!r} "
                f"(modules {sorted(self.modules())}): another learner's"
            )

    def save(self, directory: str | Path) -> Path:
        """Write ``model.pt`` (weights + normalizer), then ``config.json`` (config, version and
        the sha256 of ``model.pt``, checked on load), each atomically."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        tmp = directory / "model.pt.tmp"
        torch.save(self.state(), tmp)
        checksum = file_sha256(tmp)
        tmp.replace(directory / "model.pt")
        meta = {
            "config_version": CONFIG_VERSION,
            "algorithm": self.name,
            "config": config_record(self.config, self.run),
            "step": self.step,
            MODEL_CHECKSUM_KEY: checksum,
        }
        tmp = directory / "config.json.tmp"
        tmp.write_text(json.dumps(meta, indent=1))
        tmp.replace(directory / "config.json")
        return directory


class GradientLearner(Learner):
    """A learner with one loss per forward pass (BC, DP and their LC variants).

    :meth:`train_step` zeroes every optimizer, backpropagates ``loss / grad_accum`` of
    ``config.grad_accum`` D_E batches and steps every optimizer.
    """

    @abstractmethod
    def losses(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Losses of one forward pass (``"loss"`` is backpropagated)."""

    def train_step(self, batches: Batches) -> dict[str, float]:
        accum = self.config.grad_accum
        for optimizer in self.optimizers().values():
            optimizer.zero_grad(set_to_none=True)
        sums: dict[str, float] = {}
        for _ in range(accum):
            losses = self.losses(batches.expert())
            (losses["loss"] / accum).backward()
            for key, value in losses.items():
                sums[key] = sums.get(key, 0.0) + float(value.detach()) / accum
        for optimizer in self.optimizers().values():
            optimizer.step()
        self.after_update()
        return sums

    def after_update(self) -> None:
        """Called after every optimizer update, before ``step`` advances (e.g. EMA)."""
