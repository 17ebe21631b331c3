"""The shared training loop: batches a learner asks for, logging, evaluation, checkpoints, resume.

The loop calls :meth:`Learner.train_step` once per update with a :class:`Batches` that serves
the streams the learner declared (``data_needs``); everything around the update (the step
counter, log rows, evaluation, resumable checkpoints) is the same for every learner.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from tqdm.auto import tqdm

from lcgym_algos.config import config_changes, config_record, critic_of
from lcgym_algos.data import Normalizer, TransitionData
from lcgym_algos.sampling import BatchSampler, epochs_to_steps
from lcgym_algos.schedule import set_learning_rates
from lcgym_algos.train_log import format_duration

if TYPE_CHECKING:
    from lcgym_algos.base import Learner
    from lcgym_algos.critics.base import CriticRun
    from lcgym_algos.train_log import TrainLogger

Evaluator = Callable[["Learner"], dict[str, float]]


class Batches:
    """The batch streams of one run: ``expert()`` (D_E), ``general()`` (D_G), ``dataset()``
    (D_G with next_obs, terminals, timeouts and label rewards). Each stream has its own
    :class:`BatchSampler` on the learner's generator; only declared streams can be drawn."""

    def __init__(self, learner: Learner, data: Mapping[str, TransitionData]) -> None:
        self.learner = learner
        self.data = dict(data)
        self.samplers = {
            kind: BatchSampler(len(self.data[kind]), learner.config.batch_size, learner.generator)
            for kind in learner.data_needs
        }

    def draw(self, kind: str) -> dict[str, torch.Tensor]:
        """The next batch of stream ``kind``: ``index`` (rows) and the learner's tensors."""
        if kind not in self.samplers:
            raise KeyError(
                f"{self.learner.name} draws {kind!r} batches but declares data_needs "
                f"{self.learner.data_needs}"
            )
        index = self.samplers[kind].next()
        return {"index": index, **self.learner.batch_tensors(self.data[kind], index, kind)}

    def expert(self) -> dict[str, torch.Tensor]:
        return self.draw("expert")

    def general(self) -> dict[str, torch.Tensor]:
        return self.draw("general")

    def dataset(self) -> dict[str, torch.Tensor]:
        return self.draw("dataset")

    def state_dict(self) -> dict[str, Any]:
        return {kind: sampler.state_dict() for kind, sampler in self.samplers.items()}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        for kind, sampler_state in state.items():
            self.samplers[kind].load_state_dict(sampler_state)


def expert_batches(learner: Learner, expert: TransitionData) -> Iterator[dict[str, torch.Tensor]]:
    """D_E batches in the order :func:`fit` would draw them (for diagnostics outside the loop)."""
    batches = Batches(learner, {"expert": expert})
    while True:
        yield batches.expert()


def _check_data(learner: Learner, expert: TransitionData, general: TransitionData) -> None:
    task = learner.task
    if expert.task != task.name or general.task != task.name:
        raise ValueError(
            f"{learner.name} is configured for task {task.name!r} but got data of "
            f"{expert.task!r}/{general.task!r}"
        )
    for data in (expert, general):
        if (data.obs_dim, data.act_dim) != (task.obs_dim, task.act_dim):
            raise ValueError(
                f"data dims (obs {data.obs_dim}, act {data.act_dim}) do not match task "
                f"{task.name!r} (obs {task.obs_dim}, act {task.act_dim})"
            )


def fit(
    learner: Learner,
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
    """Train ``learner`` on D_E (and D_G); resumes from ``checkpoint_dir`` if it holds one.

    The length is ``steps`` updates, else ``epochs`` over the learner's ``epoch_data``, else
    the run's. The normalizer is fit on D_G. With ``checkpoint_dir`` every stage is
    resumable: the critic's training (``critic_checkpoint.pt``, every ``checkpoint_every``
    critic updates) and the policy's (``checkpoint.pt``). With ``logger`` the critic's rows go
    to a second logger in ``<logger dir>/critic``. ``announce`` gets the plan, ETAs and resume
    points as lines of text. Returns the log rows (step, losses, metrics).
    """
    general = general if general is not None else expert
    _check_data(learner, expert, general)
    data = {"expert": expert, "general": general, "dataset": general}
    config, run = learner.config, learner.run
    n = len(data[learner.epoch_data])
    if steps is None and epochs is not None:
        steps = epochs_to_steps(epochs, n, config.batch_size * config.grad_accum)
    total = steps if steps is not None else learner.total_steps(n)
    checkpoint = Path(checkpoint_dir) / "checkpoint.pt" if checkpoint_dir else None
    if learner.normalizer is None:
        learner.normalizer = Normalizer.fit(general).to(learner.device)
        learner.create()
    resumed: dict[str, Any] = {}
    if checkpoint is not None and checkpoint.exists():
        resumed = restore(learner, checkpoint)
        if announce is not None:
            announce(f"{learner.name}: resumed from {checkpoint} at update {learner.step}")
    scheduled = config.lr_schedule != "constant" or config.warmup_steps > 0
    # the schedule spans the configured run, so a run stopped early (``steps``) resumes exactly
    horizon = learner.total_steps(n)
    learner.lr_factor(0, horizon)  # bad names fail before training
    trains_critic = critic_of(config) is not None and learner.critic is None
    if announce is not None and not resumed:
        announce(plan(learner, total, expert, general, evaluator is not None))
    if logger is not None:
        logger.resume_at(learner.step)
    critic_run = None
    if trains_critic:
        critic_run = _critic_run(learner, checkpoint, logger, announce)
    learner.prepare(expert, general, progress, critic_run)
    if critic_run is not None and checkpoint is not None:
        save_checkpoint(learner, checkpoint)
        checkpoint.with_name(CRITIC_CHECKPOINT).unlink(missing_ok=True)  # held by the above
    batches = Batches(learner, data)
    batches.load_state_dict(resumed.get("samplers", {}))
    for module in learner.modules().values():
        module.train()
    bar = tqdm(
        total=total, initial=learner.step, desc=learner.name, disable=None if progress else True
    )
    started, before = time.perf_counter(), float(resumed.get("elapsed", 0.0))
    first = learner.step
    optimizers = list(learner.optimizers().values())
    while learner.step < total:
        if scheduled:
            set_learning_rates(optimizers, learner.lr_factor(learner.step, horizon))
        sums = learner.train_step(batches)
        learner.step += 1
        bar.update(1)
        step = learner.step
        elapsed = before + time.perf_counter() - started
        if announce is not None and step - first == ETA_AFTER:
            per = (time.perf_counter() - started) / ETA_AFTER
            announce(
                f"{learner.name}: {per * 1000:.0f} ms/update, about "
                f"{format_duration(per * (total - step))} of updates left (+ evaluations)"
            )
        row: dict[str, float] | None = None
        if step % run.log_every == 0 or step == total:
            row = {"step": step, **sums, "time": elapsed}
        evaluate = evaluator is not None and (
            step == total or (run.eval_every and step % run.eval_every == 0)
        )
        if evaluate:
            assert evaluator is not None
            row = row or {"step": step, **sums, "time": elapsed}
            row.update(evaluator(learner))
            for module in learner.modules().values():
                module.train()
        if row is not None:
            learner.history.append(row)
            if logger is not None:
                logger.log(row)
            if "loss" in sums:
                bar.set_postfix(loss=f"{sums['loss']:.4f}")
        if checkpoint is not None and (
            step == total or (run.checkpoint_every and step % run.checkpoint_every == 0)
        ):
            save_checkpoint(learner, checkpoint, batches, elapsed)
    bar.close()
    for module in learner.modules().values():
        module.eval()
    return learner.history


ETA_AFTER = 20
"""Policy updates timed before :func:`fit` announces its estimate."""


def plan(
    learner: Learner,
    total: int,
    expert: TransitionData,
    general: TransitionData,
    evaluates: bool,
) -> str:
    """What :func:`fit` is about to train, as text: the critic's stages and the policy's run."""
    config = learner.config
    lines = [f"{learner.name} on {learner.task.name}: D_E {len(expert)} / D_G {len(general)} steps"]
    critic = critic_of(config)
    if critic is not None and learner.critic is None:
        stages = critic.stages(critic.training_rows(general))
        text = ", ".join(f"{name} {updates} updates" for name, updates in stages)
        lines.append(f"  critic {critic.kind}: {text} (early stopping may end it sooner)")
    elif critic is not None:
        lines.append(f"  critic {critic.kind}: given (not trained)")
    evaluation = (
        f", evaluation every {learner.run.eval_every} updates and at the end" if evaluates else ""
    )
    lines.append(
        f"  policy: {total} updates of batch {config.batch_size} x {config.grad_accum}{evaluation}"
    )
    return "\n".join(lines)


CRITIC_CHECKPOINT = "critic_checkpoint.pt"
"""The critic's checkpoint beside ``checkpoint.pt`` while the critic trains."""


def _critic_run(
    learner: Learner,
    checkpoint: Path | None,
    logger: TrainLogger | None,
    announce: Callable[[str], None] | None,
) -> CriticRun:
    from lcgym_algos.critics.base import CriticRun

    critic_logger = None
    if logger is not None:
        from lcgym_algos.train_log import TrainLogger

        critic_logger = TrainLogger(logger.directory / "critic", tensorboard=logger.tensorboard)
    return CriticRun(
        checkpoint=checkpoint.with_name(CRITIC_CHECKPOINT) if checkpoint else None,
        every=learner.run.checkpoint_every,
        logger=critic_logger,
        announce=announce,
    )


def save_checkpoint(
    learner: Learner, path: Path, batches: Batches | None = None, elapsed: float = 0.0
) -> None:
    """Write a resumable checkpoint: weights, optimizers, step, history, random state and the
    training seconds so far (the log's clock continues across resumes)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {
        **learner.state(),
        "optimizers": {k: o.state_dict() for k, o in learner.optimizers().items()},
        "step": learner.step,
        "history": learner.history,
        "generator": learner.generator.get_state(),
        "samplers": batches.state_dict() if batches is not None else {},
        "config": config_record(learner.config, learner.run),
        "elapsed": elapsed,
    }
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    tmp.replace(path)


def restore(learner: Learner, path: Path) -> dict[str, Any]:
    """Load a checkpoint of the same config into ``learner``; returns the samplers' state and
    the training seconds before it. A different config or an unreadable file: ValueError."""
    try:
        state = torch.load(path, map_location=learner.device, weights_only=False)
    except Exception as err:
        raise ValueError(
            f"checkpoint {path} is unreadable ({err.__class__.__name__}); "
            "delete it to train from the start"
        ) from err
    changes = config_changes(state["config"], config_record(learner.config, learner.run))
    if changes:  # a field added to the config since the checkpoint is not a change
        raise ValueError(
            f"checkpoint {path} was written with a different config ({'; '.join(changes)}); "
            "use another --out or delete the checkpoint"
        )
    learner.load_state(state)
    for key, optimizer in learner.optimizers().items():
        optimizer.load_state_dict(state["optimizers"][key])
    learner.step = int(state["step"])
    learner.history = list(state["history"])
    learner.generator.set_state(state["generator"])
    return {"samplers": dict(state.get("samplers", {})), "elapsed": state.get("elapsed", 0.0)}
