"""The critic interface: one per-sample loss L_critic(s, a, target), differentiable in a.

The six LC variants are {BC, DP} × {captioner, reward, classifier}: a learner only calls
:meth:`Critic.loss`. Critics are trained on D_G (:meth:`Critic.fit`), then frozen.

Training recipe of the MLP critics (reward model R_φ, Eq. reward_model_objective; classifier
C_φ), all fields of :class:`CriticConfig`:

* ``holdout``: a seeded fraction of D_G *episodes* (:func:`holdout_split`) is kept out of
  training; it is what early stopping and the critic report (:mod:`.report`) score on;
* ``schedule``: ``"constant"`` (the paper's) or ``"cosine"`` decay to 0 after a linear
  warm-up of ``warmup_steps`` updates;
* ``eval_every`` / ``patience``: the held-out mean loss every ``eval_every`` updates; the best
  weights are kept and restored, and training stops after ``patience`` evaluations without
  improvement (0: never stops early).

Defaults keep the paper's recipe (all of D_G, constant lr, fixed epochs): the same seed gives
bit-identical critics to the recipe without these fields.

The paper's ablations (issue 34 §3; defaults are the main recipe, so no number moves):

* ``components``: the label parts the critic learns and scores, a subset of ``"TAM"`` in that
  order. Label texts are cut to those parts (:meth:`LabelSchema.restrict
  <lcgym.core.critique.LabelSchema.restrict>`, the text form of ``lcgym relabel
  --components``) for training *and* for the L_LC targets on D_E (:func:`label_texts`); each
  kind says what a subset means for it (captioner: the texts; classifier: its heads; reward
  model: the ±1 of <A> and the progress of <T>);
* ``shuffle_labels``: the paper's μ_g-shuffled control, "randomly permutes labels within
  D_G": one permutation of all rows of the training data (before the held-out split, so the
  held-out episodes score the same shuffled task) moves every label field together (text,
  codes, label reward), from a generator of its own (:data:`SHUFFLE_STREAM` of
  ``split_seed``). D_E's labels (the L_LC targets) are not shuffled;
* ``train_on``: ``"general"`` (D_G, the paper's) or ``"expert"`` (the D_E the policy learns
  from: the paper's expert-only captioner μ_φ^E); ``holdout`` then holds out D_E episodes.

Task-declared critic features (``features``, a deviation from the paper, off by default):
:meth:`Critic.inputs` appends ``Task.critic_features(s, a)`` of the *unnormalised* (s, a),
z-scored with statistics of the training rows, to the normalised (s, a). They are computed in
torch from the action, so ∇ₐ of the critic loss flows through them.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from lcgym.core.task import get_task
from lcgym_algos.critics.registry import critic_kinds
from lcgym_algos.data import Normalizer, TransitionData, normalized_batch
from lcgym_algos.fields import Checked, fraction, one_of, positive
from lcgym_algos.run import Evaluation, Progress, Run, Sink, Stage, execute
from lcgym_algos.sampling import BatchSampler, epochs_to_steps, stream_seed
from lcgym_algos.schedule import Schedule
from lcgym_algos.train_log import TrainLogger

Targets = dict[str, torch.Tensor]
FeatureFn = Callable[[Any, Any], Any]
"""``Task.critic_features``: (obs (B, O), action (B, A)) → (B, F), array-generic."""


@dataclasses.dataclass
class CriticConfig(Checked):
    """Fields every critic has.

    Attributes:
        kind: the registered critic kind (:func:`~.registry.critic_kinds`): ``"captioner"``,
            ``"reward"``, ``"classifier"`` or a third party's.
        epochs: training epochs over D_G (used when ``steps`` is 0).
        steps: optimizer updates; 0 derives them from ``epochs``.
        batch_size: samples per update.
        lr: learning rate.
        holdout: fraction of D_G episodes held out of training (0: train on all of D_G, the
            paper's); early stopping and the critic report score on them.
        split_seed: seed of the held-out episode split (independent of the policy seed).
        schedule: learning-rate schedule of :meth:`Critic.fit`, ``"constant"`` (the paper's)
            or ``"cosine"`` (linear warm-up, then cosine decay to 0 at the last update).
        warmup_steps: linear warm-up updates of the ``"cosine"`` schedule.
        eval_every: updates between held-out evaluations (0: none; needs ``holdout`` > 0).
        patience: evaluations without improvement before stopping (0: train to the end);
            with ``eval_every`` the best held-out weights are restored either way.
        features: append the task's critic features (``Task.critic_features``) to the
            normalised (s, a) (a deviation from the paper; see docs/algorithms.md).
        components: label parts learnt and scored, ``"TAM"`` (all, the paper's) or a
            non-empty subset in that order (``"A"``, ``"TM"``, …); ablation, see above.
        shuffle_labels: train on D_G's labels permuted across its rows (the paper's
            μ_g-shuffled control); ablation, see above.
        train_on: ``"general"`` (D_G, the paper's) or ``"expert"`` (D_E alone, the paper's
            expert-only captioner); ablation, see above.

    Every critic reads all of them (:meth:`Critic.split`, :meth:`Critic.fit`,
    :meth:`Critic.inputs`); the captioner's two-stage fit applies ``schedule``,
    ``eval_every`` and ``patience`` to its second stage (the whole model).
    """

    kind: str = ""
    epochs: float = 100
    steps: int = 0
    batch_size: int = positive(256)
    lr: float = positive(1e-4)
    holdout: float = fraction(0.0)
    split_seed: int = 0
    schedule: str = one_of("constant", ("constant", "cosine"))
    warmup_steps: int = 0
    eval_every: int = 0
    patience: int = 0
    features: bool = False
    components: str = "TAM"
    shuffle_labels: bool = False
    train_on: str = one_of("general", ("general", "expert"))

    def check(self, prefix: str = "critic.") -> None:
        """Also: ``kind`` is this config class's (the learner name picks the critic, not
        ``critic.kind``), and early stopping has held-out episodes to score."""
        if self.kind != type(self).kind:
            raise ValueError(
                f"{prefix}kind={self.kind!r}: this learner's critic is a {type(self).kind!r}; "
                f"kinds: {', '.join(critic_kinds())} (the learner name picks the critic, "
                "e.g. lc-bc-reward)"
            )
        super().check(prefix)
        if not self.components or "".join(c for c in "TAM" if c in self.components) != (
            self.components
        ):
            raise ValueError(
                f"{prefix}components={self.components!r}: must be a non-empty subset of 'TAM' "
                "written in that order (e.g. 'A', 'TM')"
            )
        if self.patience and not self.eval_every:
            raise ValueError(
                f"{prefix}patience={self.patience}: needs {prefix}eval_every > 0 (evaluations "
                "to count)"
            )
        if self.eval_every and self.holdout == 0:
            raise ValueError(
                f"{prefix}eval_every={self.eval_every}: needs {prefix}holdout > 0 (held-out "
                "episodes to score)"
            )

    def total_steps(self, n: int) -> int:
        """``steps``, or the updates of ``epochs`` over ``n`` rows of D_G."""
        if self.steps > 0:
            return self.steps
        return epochs_to_steps(self.epochs, n, self.batch_size)

    def stages(self, n: int) -> list[tuple[str, int]]:
        """Planned (stage, updates) of :meth:`Critic.fit` on ``n`` training rows (D_G less its
        held-out episodes); early stopping may end a stage sooner."""
        return [("critic", self.total_steps(n))]

    def stage_recipe(self, name: str) -> StageRecipe:
        """The batch of stage ``name``, and whether it is the final one (scheduled, scored on
        the held-out episodes, early-stopped)."""
        return StageRecipe(self.batch_size, 1, True)

    def training_rows(self, data: TransitionData) -> int:
        """Rows of ``data`` (:func:`critic_data`) the critic trains on: all but the held-out
        episodes."""
        if self.holdout <= 0.0:
            return len(data)
        return len(holdout_split(data, self.holdout, self.split_seed)[0])


ABLATION_FIELDS = ("components", "shuffle_labels", "train_on", "finetune")
"""Config fields of the paper's ablations; at their defaults they are left out of
:func:`cache_fields`, so a default config keeps the cache key it had before they existed."""

SHUFFLE_STREAM = 0x5A0FF
"""Spawn key (of ``split_seed``) of the ``shuffle_labels`` permutation's random stream."""


def cache_fields(config: CriticConfig) -> dict[str, Any]:
    """The config's fields as a dict for cache keys: :data:`ABLATION_FIELDS` at their
    default value are dropped (the key of a default config is the one before they existed)."""
    fields = dataclasses.asdict(config)
    for field in dataclasses.fields(config):
        if field.name in ABLATION_FIELDS and fields[field.name] == field.default:
            del fields[field.name]
    return fields


def critic_data(
    config: CriticConfig, expert: TransitionData, general: TransitionData
) -> TransitionData:
    """The data a critic of ``config`` trains on (and holds episodes out of): D_G, or D_E with
    ``train_on="expert"``; with ``shuffle_labels`` its label fields (text, codes, label reward)
    permuted together across all rows by a generator of :data:`SHUFFLE_STREAM`."""
    data = expert if config.train_on == "expert" else general
    if not config.shuffle_labels:
        return data
    seed = stream_seed(config.split_seed, SHUFFLE_STREAM)
    order = torch.randperm(len(data), generator=torch.Generator().manual_seed(seed))
    return dataclasses.replace(
        data,
        labels=[data.labels[i] for i in order.tolist()],
        codes=data.codes[order],
        label_reward=data.label_reward[order],
    )


def label_texts(config: CriticConfig, data: TransitionData) -> list[str]:
    """``data``'s label texts cut to ``config.components`` (:meth:`LabelSchema.restrict`);
    the texts themselves with all of ``"TAM"``."""
    if config.components == "TAM":
        return data.labels
    schema = get_task(data.task).schema
    return [schema.restrict(text, config.components) for text in data.labels]


@dataclasses.dataclass(frozen=True)
class StageRecipe:
    """How a critic's training stage draws (:meth:`CriticConfig.stage_recipe`).

    Attributes:
        batch_size / grad_accum: samples per batch, batches per update.
        final: the stage follows ``schedule`` and, with ``holdout``, ``eval_every`` and
            ``patience`` (the whole model's stage; the captioner's projector stage is not).
    """

    batch_size: int
    grad_accum: int
    final: bool


def take(targets: Targets, index: torch.Tensor, device: torch.device) -> Targets:
    """The rows ``index`` of every target tensor, on ``device``."""
    return {key: value[index].to(device) for key, value in targets.items()}


def holdout_split(
    data: TransitionData, fraction: float, seed: int = 0
) -> tuple[torch.Tensor, torch.Tensor]:
    """Boolean masks (N,) of (training, held-out) transitions: ``fraction`` of the episodes.

    The held-out episodes are the first ``round(fraction · E)`` of a ``torch.randperm`` of
    the E episode ids from a generator seeded with ``seed`` (at least one, and at least one
    left for training, when ``fraction`` > 0); whole episodes, never single transitions.
    """
    if not 0.0 <= fraction < 1.0:
        raise ValueError(f"holdout must be in [0, 1), got {fraction}")
    episodes = data.episode.unique()
    if fraction == 0.0 or len(episodes) < 2:
        return torch.ones(len(data), dtype=torch.bool), torch.zeros(len(data), dtype=torch.bool)
    count = min(len(episodes) - 1, max(1, round(fraction * len(episodes))))
    order = torch.randperm(len(episodes), generator=torch.Generator().manual_seed(seed))
    held = torch.isin(data.episode, episodes[order[:count]])
    return ~held, held


class Critic(nn.Module, ABC):
    """A frozen scorer of (s, a) against the label of the expert transition.

    ``features``: the task's critic-feature function (``Task.critic_features``) when
    ``config.features`` is on; :meth:`inputs` then appends its z-scored values.
    """

    def __init__(
        self,
        config: CriticConfig,
        obs_dim: int,
        act_dim: int,
        features: FeatureFn | None = None,
    ) -> None:
        super().__init__()
        self.config = config
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.feature_fn = features
        self.feature_dim = 0
        self.history: dict[str, Any] = {}
        """What the last :meth:`fit` did: held-out evaluations, best step, stop step."""
        if features is not None:
            sample = np.asarray(features(np.zeros((1, obs_dim)), np.zeros((1, act_dim))))
            self.feature_dim = int(sample.shape[-1])
            # (un)normalisation and feature statistics, saved with the weights
            self.feature_normalizer = Normalizer(obs_dim, act_dim)
            self.register_buffer("feature_mean", torch.zeros(self.feature_dim))
            self.register_buffer("feature_std", torch.ones(self.feature_dim))

    @property
    def input_dim(self) -> int:
        """Width of :meth:`inputs`: O + A (+ F task features)."""
        return self.obs_dim + self.act_dim + self.feature_dim

    def raw_features(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Task features (B, F) of normalised ``obs`` (B, O), ``action`` (B, A), unscaled."""
        assert self.feature_fn is not None
        n = self.feature_normalizer
        obs_u = obs * n.obs_std + n.obs_mean
        action_u = n.unaction(action)
        return self.feature_fn(obs_u, action_u).to(obs.dtype)

    def inputs(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Critic input (B, O + A [+ F]): normalised (s, a) [+ z-scored task features].

        Without features it is exactly ``cat([obs, action], -1)``; with them, the features are
        differentiable in ``action`` (computed in torch from the unnormalised action).
        """
        base = torch.cat([obs, action], dim=-1)
        if self.feature_fn is None:
            return base
        extra = (self.raw_features(obs, action) - self.feature_mean) / self.feature_std
        return torch.cat([base, extra], dim=-1)

    def bind_features(self, data: TransitionData, normalizer: Normalizer) -> None:
        """Copy the normaliser and fit the feature statistics on ``data`` (no-op without)."""
        if self.feature_fn is None:
            return
        device = self.feature_mean.device
        self.feature_normalizer.load_state_dict(normalizer.state_dict())
        self.feature_normalizer.to(device)
        with torch.no_grad():
            values = self.raw_features(
                normalizer.obs(data.obs.to(device)), normalizer.action(data.action.to(device))
            )
        self.feature_mean.copy_(values.mean(dim=0))
        self.feature_std.copy_(values.std(dim=0).clamp_min(1e-6))

    def split(self, data: TransitionData) -> tuple[TransitionData, TransitionData | None]:
        """(training rows, held-out rows or None) of D_G under ``config.holdout``."""
        return split_data(data, self.config)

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
        checkpoint: Path | None = None,
        checkpoint_every: int = 0,
        logger: TrainLogger | None = None,
        announce: Callable[[str], None] | None = None,
    ) -> list[float]:
        """Minimise the mean loss on ``data`` (D_G) less its held-out episodes, stage by stage
        (:meth:`stage_setup`); returns the loss per update (up to where training stopped).

        With ``checkpoint`` the fit resumes bit-identically from it (rewritten every
        ``checkpoint_every`` updates and at the end of each stage)."""
        fitting = CriticFit(lambda: self, data, normalizer, generator)
        stages = fitting.stages(checkpoint_every, logger)
        execute(stages, Run(checkpoint=checkpoint, progress=progress, announce=announce))
        return fitting.all_losses()

    def stage_optimizer(self, name: str) -> torch.optim.Optimizer:
        """The optimizer of training stage ``name`` (the MLP critics' one: all trainable
        parameters at ``lr``)."""
        return torch.optim.Adam([p for p in self.parameters() if p.requires_grad], self.config.lr)

    def enter_stage(self, name: str) -> None:
        """Before stage ``name``'s first update: which parameters train (all by default)."""
        self.train()

    @torch.no_grad()
    def mean_loss(self, data: TransitionData, normalizer: Normalizer, chunk: int = 1024) -> float:
        """Mean per-sample loss over all of ``data`` (eval mode restored by the caller)."""
        device = next(self.parameters()).device
        targets = self.targets(data)
        total = 0.0
        for index in torch.arange(len(data)).split(chunk):
            batch = normalized_batch(data, normalizer, device, index)
            loss = self.loss(batch["obs"], batch["action"], take(targets, index, device))
            total += float(loss.sum())
        return total / max(1, len(data))

    def freeze(self) -> None:
        """Eval mode and no gradients into the critic's parameters."""
        self.eval()
        for parameter in self.parameters():
            parameter.requires_grad_(False)
            parameter.grad = None

    def extra_state(self) -> dict[str, Any]:
        """Non-tensor state to save beside the weights (e.g. a tokenizer)."""
        return {}


CRITIC_LOG_EVERY = 50
"""Critic updates per logged row (each the mean loss of those updates)."""


def critic_schedule(config: CriticConfig, updates: int) -> Schedule | None:
    """``config.schedule`` over a stage of ``updates`` (None when ``"constant"``: a critic's
    ``warmup_steps`` belong to its cosine schedule)."""
    if config.schedule == "constant":
        return None
    return Schedule(config.schedule, config.warmup_steps, updates)


class CriticFit:
    """A critic's training as a run :class:`~lcgym_algos.run.Trainable`: the stages of
    ``config.stages`` on D_G less its held-out episodes, scored on those episodes.

    The critic is made on first use (``make``), so a run resumed past its training makes none.
    """

    def __init__(
        self,
        make: Callable[[], Critic],
        data: TransitionData,
        normalizer: Normalizer,
        generator: torch.Generator,
        config: CriticConfig | None = None,
    ) -> None:
        self.make, self.normalizer, self.generator = make, normalizer, generator
        self.config = config if config is not None else make().config
        self.label = self.config.kind
        self.data, self.held = split_data(data, self.config)
        self.losses: dict[str, list[float]] = {}
        self._critic: Critic | None = None
        self._targets: Targets = {}
        self._optimizers: dict[str, torch.optim.Optimizer] = {}

    @property
    def critic(self) -> Critic:
        """The critic, made, its features bound and its targets computed on first use."""
        if self._critic is None:
            self._critic = self.make()
            self._critic.bind_features(self.data, self.normalizer)
            self._targets = self._critic.targets(self.data)
            if not any(updates for _, updates in self.config.stages(len(self.data))):
                self._critic.freeze()  # no stage trains it (a captioner's finetune="none")
        return self._critic

    def optimizer(self, name: str) -> torch.optim.Optimizer:
        """Stage ``name``'s optimizer (made once, when first needed: fresh moments)."""
        if name not in self._optimizers:
            self._optimizers[name] = self.critic.stage_optimizer(name)
        return self._optimizers[name]

    def stages(
        self,
        checkpoint_every: int = 0,
        logger: TrainLogger | None = None,
    ) -> list[Stage]:
        """The run stages of this fit (``config.stages`` over the training rows)."""
        return [
            self.stage(name, updates, checkpoint_every, logger)
            for name, updates in self.config.stages(len(self.data))
            if updates > 0
        ]

    def stage(
        self,
        name: str,
        updates: int,
        checkpoint_every: int,
        logger: TrainLogger | None,
    ) -> Stage:
        """Run stage ``name`` of ``updates``: a sampler of its own on the critic generator."""
        kind, config = self.label, self.config
        recipe = config.stage_recipe(name)
        sampler = BatchSampler(len(self.data), recipe.batch_size, self.generator)
        evaluates = recipe.final and self.held is not None and len(self.held) > 0
        evaluation = None
        if evaluates and config.eval_every:
            evaluation = Evaluation(
                config.eval_every,
                self.held_out_loss,
                monitor="held_out_loss",
                keep=lambda: self.critic,
                patience=config.patience,
            )
        self.losses.setdefault(name, [])

        def update() -> dict[str, float]:
            return {"loss": self.update(name, recipe.grad_accum, sampler)}

        return Stage(
            name=name,
            trainable=self,
            update=update,
            updates=updates,
            optimizers=lambda: [self.optimizer(name)],
            generator=self.generator,
            stream=sampler,
            sink=Sink(CRITIC_LOG_EVERY, logger, window=CRITIC_LOG_EVERY, key=f"{name}_loss"),
            schedule=critic_schedule(config, updates) if recipe.final else None,
            evaluation=evaluation,
            checkpoint_every=checkpoint_every,
            enter=lambda: self.critic.enter_stage(name),
            end=lambda progress: self.end(name, updates, progress, evaluation is not None),
            opening=f"{kind} {name}: {updates} updates (batch {recipe.batch_size})",
            eta=lambda ms, left: (
                f"{kind} {name}: {ms:.0f} ms/update, about {left} left for this stage"
            ),
        )

    def update(self, name: str, accum: int, sampler: BatchSampler) -> float:
        """One update of stage ``name``: the mean loss of ``accum`` batches."""
        critic, optimizer = self.critic, self.optimizer(name)
        device = next(critic.parameters()).device
        optimizer.zero_grad(set_to_none=True)
        total = 0.0
        for _ in range(accum):
            index = sampler.next()
            batch = normalized_batch(self.data, self.normalizer, device, index)
            targets = take(self._targets, index, device)
            loss = critic.loss(batch["obs"], batch["action"], targets).mean() / accum
            loss.backward()
            total += float(loss.detach())
        optimizer.step()
        self.losses[name].append(total)
        return total

    @torch.no_grad()
    def held_out_loss(self) -> dict[str, float]:
        """The mean loss on the held-out episodes (train mode restored)."""
        assert self.held is not None
        self.critic.eval()
        value = self.critic.mean_loss(self.held, self.normalizer)
        self.critic.train()
        return {"held_out_loss": value}

    def end(self, name: str, updates: int, progress: Progress, evaluated: bool) -> None:
        """After stage ``name``: its held-out history (when scored); frozen."""
        if evaluated:
            self.critic.history = {
                "evaluations": progress.evaluations,
                "best_step": progress.best_step,
                "best_held_out_loss": progress.best,
                "stopped_at": progress.done,
                "planned_steps": updates,
            }
        self.critic.freeze()

    def all_losses(self) -> list[float]:
        """The loss of every update of every stage, in order."""
        return [loss for losses in self.losses.values() for loss in losses]

    def prepare(self) -> None:
        self.critic.train()

    def state(self) -> dict[str, Any]:
        return {
            "weights": self.critic.state_dict(),
            "history": self.critic.history,
            "losses": self.losses,
        }

    def load_state(self, state: dict[str, Any]) -> None:
        self.critic.load_state_dict(state["weights"])
        self.critic.history = state["history"]
        self.losses.update({k: list(v) for k, v in state["losses"].items()})

    def finish(self) -> None:
        self.critic.freeze()


def split_data(
    data: TransitionData, config: CriticConfig
) -> tuple[TransitionData, TransitionData | None]:
    """(training rows, held-out rows or None) of D_G under ``config.holdout``."""
    if config.holdout <= 0.0:
        return data, None
    train, held = holdout_split(data, config.holdout, config.split_seed)
    return data.subset(train), data.subset(held)
