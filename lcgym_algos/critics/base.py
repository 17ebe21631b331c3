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

Task-declared critic features (``features``, a deviation from the paper, off by default):
:meth:`Critic.inputs` appends ``Task.critic_features(s, a)`` of the *unnormalised* (s, a),
z-scored with statistics of the training rows, to the normalised (s, a). They are computed in
torch from the action, so ∇ₐ of the critic loss flows through them.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm.auto import tqdm

from lcgym_algos.critics.registry import critic_kinds
from lcgym_algos.data import Normalizer, TransitionData, normalized_batch
from lcgym_algos.fields import Checked, fraction, one_of, positive
from lcgym_algos.sampling import BatchSampler, epochs_to_steps
from lcgym_algos.train_log import format_duration

Targets = dict[str, torch.Tensor]
FeatureFn = Callable[[Any, Any], Any]
"""``Task.critic_features``: (obs (B, O), action (B, A)) → (B, F), array-generic."""


@dataclasses.dataclass
class CriticRun:
    """Bookkeeping of one :meth:`Critic.fit`, all optional: a resumable checkpoint, a log, ETAs.

    Attributes:
        checkpoint: file rewritten every ``every`` updates and at the end of each stage; a
            fit that finds it continues from it (bit-identical to an uninterrupted fit).
        every: updates between checkpoints (0: only at the end of each stage).
        logger: gets ``{step, <stage>_loss, lr, time}`` every ``log_every`` updates and
            ``held_out_loss`` at each held-out evaluation (``step`` counts over all stages).
        log_every: updates per logged row.
        announce: prints one line per stage: its length, then the measured time per update
            and the stage's estimated duration after ``eta_after`` updates.
        eta_after: updates timed before the estimate.
    """

    checkpoint: Path | None = None
    every: int = 0
    logger: Any = None
    log_every: int = 50
    announce: Callable[[str], None] | None = None
    eta_after: int = 20

    def load(self) -> dict[str, Any] | None:
        """The saved state, or None."""
        if self.checkpoint is None or not self.checkpoint.exists():
            return None
        try:
            return torch.load(self.checkpoint, map_location="cpu", weights_only=False)
        except Exception as err:  # a truncated file: say which, do not start over silently
            raise ValueError(
                f"critic checkpoint {self.checkpoint} is unreadable ({err.__class__.__name__}); "
                "delete it to retrain the critic from the start"
            ) from err

    def save(self, state: dict[str, Any]) -> None:
        """Write ``state`` atomically."""
        if self.checkpoint is None:
            return
        self.checkpoint.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.checkpoint.with_suffix(".tmp")
        torch.save(state, tmp)
        tmp.replace(self.checkpoint)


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

    def training_rows(self, data: TransitionData) -> int:
        """Rows of ``data`` (D_G) the critic trains on: all but the held-out episodes."""
        if self.holdout <= 0.0:
            return len(data)
        return len(holdout_split(data, self.holdout, self.split_seed)[0])


@dataclasses.dataclass
class _StageState:
    """Progress of one training stage (losses so far, held-out evaluations, best weights)."""

    losses: list[float] = dataclasses.field(default_factory=list)
    evaluations: list[tuple[int, float]] = dataclasses.field(default_factory=list)
    best: float = math.inf
    best_state: dict[str, Any] | None = None
    best_step: int = 0
    stale: int = 0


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


def lr_lambda(schedule: str, warmup: int, total: int) -> Callable[[int], float]:
    """Multiplier of the base learning rate after ``step`` updates (``LambdaLR``)."""
    if schedule == "constant":
        return lambda step: 1.0
    if schedule != "cosine":
        raise ValueError(f"unknown critic lr schedule {schedule!r}; use constant or cosine")

    def factor(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        progress = (step - warmup) / max(1, total - warmup)
        return 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))

    return factor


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
        self.fit_run: CriticRun | None = None
        """Checkpoint, log and ETAs of :meth:`fit` (set by the learner; None: none)."""
        self._done: dict[str, list[float]] = {}  # finished stages of this fit: their losses
        self._elapsed = 0.0  # training seconds of this fit so far, across resumes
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
        if self.config.holdout <= 0.0:
            return data, None
        train, held = holdout_split(data, self.config.holdout, self.config.split_seed)
        return data.subset(train), data.subset(held)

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
        """Minimise the mean loss on ``data`` (D_G) less its held-out episodes; returns the
        loss per update (up to the update training stopped at)."""
        device = next(self.parameters()).device
        self.start_fit()
        train, held = self.split(data)
        self.bind_features(train, normalizer)
        targets = self.targets(train)
        optimizer = torch.optim.Adam(
            [p for p in self.parameters() if p.requires_grad], self.config.lr
        )
        steps = self.config.total_steps(len(train))
        scheduler = None
        if self.config.schedule != "constant":
            scheduler = torch.optim.lr_scheduler.LambdaLR(
                optimizer, lr_lambda(self.config.schedule, self.config.warmup_steps, steps)
            )
        return self._train(
            train,
            normalizer,
            targets,
            optimizer,
            steps,
            self.config.batch_size,
            generator,
            device,
            progress,
            "critic",
            scheduler=scheduler,
            held=held,
        )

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
        scheduler: torch.optim.lr_scheduler.LRScheduler | None = None,
        held: TransitionData | None = None,
    ) -> list[float]:
        """``steps`` updates on ``data``; with ``held`` and ``config.eval_every``, the held-out
        mean loss every ``eval_every`` updates, the best weights restored at the end, and an
        early stop after ``config.patience`` evaluations without improvement.

        With :attr:`fit_run` the stage (named ``desc``) checkpoints, logs and resumes: a
        finished stage is skipped, an interrupted one continues at its last checkpoint.
        """
        run = self.fit_run or CriticRun()
        saved = run.load()
        if saved is not None:
            self._done, self._elapsed = dict(saved["done"]), float(saved["elapsed"])
        if desc in self._done:  # finished before an interruption
            if saved is not None and saved["stage"] == desc:
                self._restore(saved, generator)
            self.freeze()
            return list(self._done[desc])
        self.train()
        offset = sum(len(v) for v in self._done.values())
        sampler = BatchSampler(len(data), batch_size, generator)
        every = self.config.eval_every if held is not None and len(held) else 0
        loop = _StageState()
        if saved is not None and saved["stage"] == desc:
            self._restore(saved, generator)
            optimizer.load_state_dict(saved["optimizer"])
            if scheduler is not None:
                scheduler.load_state_dict(saved["scheduler"])
            sampler.load_state_dict(saved["sampler"])
            loop = saved["loop"]
            if run.announce is not None:
                run.announce(f"{self.config.kind} {desc}: resumed at update {len(loop.losses)}")
        elif run.announce is not None:
            run.announce(f"{self.config.kind} {desc}: {steps} updates (batch {batch_size})")
        if run.logger is not None:  # a killed run's rows after this point are dropped
            run.logger.resume_at(offset + len(loop.losses))
        bar = tqdm(
            total=steps,
            initial=len(loop.losses),
            desc=f"{self.config.kind} {desc}",
            disable=None if progress else True,
        )
        started, start_step = time.perf_counter(), len(loop.losses)
        since = self._elapsed
        for step in range(len(loop.losses), steps):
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
            if scheduler is not None:
                scheduler.step()
            loop.losses.append(total)
            bar.update(1)
            self._elapsed = since + time.perf_counter() - started
            done = step + 1
            if run.announce is not None and done - start_step == run.eta_after:
                per = (time.perf_counter() - started) / run.eta_after
                run.announce(
                    f"{self.config.kind} {desc}: {per * 1000:.0f} ms/update, about "
                    f"{format_duration(per * (steps - done))} left for this stage"
                )
            row: dict[str, float] = {}  # one log row per step (loss, held-out loss)
            if done % run.log_every == 0 or done == steps:
                recent = loop.losses[-run.log_every :]
                row.update(
                    {
                        f"{desc}_loss": sum(recent) / len(recent),
                        "lr": optimizer.param_groups[0]["lr"],
                        "time": self._elapsed,
                    }
                )
            stop = False
            if every and (done % every == 0 or done == steps):
                assert held is not None
                self.eval()
                value = self.mean_loss(held, normalizer)
                self.train()
                loop.evaluations.append((done, value))
                row["held_out_loss"] = value
                if value < loop.best:
                    loop.best, loop.best_step, loop.stale = value, done, 0
                    loop.best_state = copy.deepcopy(self.state_dict())
                else:
                    loop.stale += 1
                    stop = bool(self.config.patience and loop.stale >= self.config.patience)
            if run.logger is not None and row:
                run.logger.log({"step": offset + done, **row})
            if stop:
                break
            if run.every and done % run.every == 0 and done < steps:
                run.save(self._state(desc, False, generator, optimizer, scheduler, sampler, loop))
        bar.close()
        if loop.best_state is not None:
            self.load_state_dict(loop.best_state)
        if every:
            self.history = {
                "evaluations": loop.evaluations,
                "best_step": loop.best_step,
                "best_held_out_loss": loop.best,
                "stopped_at": len(loop.losses),
                "planned_steps": steps,
            }
        self.freeze()
        self._done[desc] = loop.losses
        run.save(self._state(desc, True, generator))
        return list(loop.losses)

    def start_fit(self) -> None:
        """Forget the stages of an earlier :meth:`fit` (a resumed one reloads its own)."""
        self._done, self._elapsed = {}, 0.0

    def _state(
        self,
        stage: str,
        finished: bool,
        generator: torch.Generator,
        optimizer: torch.optim.Optimizer | None = None,
        scheduler: torch.optim.lr_scheduler.LRScheduler | None = None,
        sampler: BatchSampler | None = None,
        loop: _StageState | None = None,
    ) -> dict[str, Any]:
        """What :class:`CriticRun` saves: weights, random state, stage progress."""
        state: dict[str, Any] = {
            "stage": stage,
            "finished": finished,
            "weights": self.state_dict(),
            "generator": generator.get_state(),
            "history": self.history,
            "done": self._done,
            "elapsed": self._elapsed,
        }
        if not finished:
            assert optimizer is not None and sampler is not None and loop is not None
            state.update(
                optimizer=optimizer.state_dict(),
                scheduler=scheduler.state_dict() if scheduler is not None else None,
                sampler=sampler.state_dict(),
                loop=loop,
            )
        return state

    def _restore(self, saved: dict[str, Any], generator: torch.Generator) -> None:
        self.load_state_dict(saved["weights"])
        generator.set_state(saved["generator"])
        self.history = saved["history"]

    def freeze(self) -> None:
        """Eval mode and no gradients into the critic's parameters."""
        self.eval()
        for parameter in self.parameters():
            parameter.requires_grad_(False)
            parameter.grad = None

    def extra_state(self) -> dict[str, Any]:
        """Non-tensor state to save beside the weights (e.g. a tokenizer)."""
        return {}
