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

from lcgym_algos.data import Normalizer, TransitionData
from lcgym_algos.sampling import BatchSampler, epochs_to_steps
from lcgym_algos.schedule import lr_factor, set_learning_rates

if TYPE_CHECKING:
    from lcgym_algos.base import Learner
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
) -> list[dict[str, float]]:
    """Train ``learner`` on D_E (and D_G); resumes from ``checkpoint_dir`` if it holds one.

    The length is ``steps`` updates, else ``epochs`` over the learner's ``epoch_data``, else
    the config's. The normalizer is fit on D_G. Returns the log rows (step, losses, metrics).
    """
    general = general if general is not None else expert
    _check_data(learner, expert, general)
    data = {"expert": expert, "general": general, "dataset": general}
    config = learner.config
    n = len(data[learner.epoch_data])
    if steps is None and epochs is not None:
        steps = epochs_to_steps(epochs, n, config.batch_size * config.grad_accum)
    total = steps if steps is not None else learner.total_steps(n)
    checkpoint = Path(checkpoint_dir) / "checkpoint.pt" if checkpoint_dir else None
    if learner.normalizer is None:
        learner.normalizer = Normalizer.fit(general).to(learner.device)
        learner.create()
    samplers: dict[str, Any] = {}
    if checkpoint is not None and checkpoint.exists():
        samplers = restore(learner, checkpoint)
    scheduled = config.lr_schedule != "constant" or config.warmup_steps > 0
    # the schedule spans the configured run, so a run stopped early (``steps``) resumes exactly
    horizon = learner.total_steps(n)
    lr_factor(0, horizon, config.lr_schedule, config.warmup_steps)  # bad names fail before training
    trains_critic = config.critic is not None and learner.critic is None
    learner.prepare(expert, general, progress)
    if trains_critic and checkpoint is not None:
        save_checkpoint(learner, checkpoint)
    batches = Batches(learner, data)
    batches.load_state_dict(samplers)
    for module in learner.modules().values():
        module.train()
    bar = tqdm(
        total=total, initial=learner.step, desc=learner.name, disable=None if progress else True
    )
    started = time.perf_counter()
    optimizers = list(learner.optimizers().values())
    while learner.step < total:
        if scheduled:
            set_learning_rates(
                optimizers,
                lr_factor(learner.step, horizon, config.lr_schedule, config.warmup_steps),
            )
        sums = learner.train_step(batches)
        learner.step += 1
        bar.update(1)
        step = learner.step
        row: dict[str, float] | None = None
        if step % config.log_every == 0 or step == total:
            row = {"step": step, **sums, "time": time.perf_counter() - started}
        evaluate = evaluator is not None and (
            step == total or (config.eval_every and step % config.eval_every == 0)
        )
        if evaluate:
            assert evaluator is not None
            row = row or {"step": step, **sums}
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
            step == total or (config.checkpoint_every and step % config.checkpoint_every == 0)
        ):
            save_checkpoint(learner, checkpoint, batches)
    bar.close()
    for module in learner.modules().values():
        module.eval()
    return learner.history


def save_checkpoint(learner: Learner, path: Path, batches: Batches | None = None) -> None:
    """Write a resumable checkpoint: weights, optimizers, step, history, random state."""
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {
        **learner.state(),
        "optimizers": {k: o.state_dict() for k, o in learner.optimizers().items()},
        "step": learner.step,
        "history": learner.history,
        "generator": learner.generator.get_state(),
        "samplers": batches.state_dict() if batches is not None else {},
        "config": learner.config.to_dict(),
    }
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    tmp.replace(path)


def restore(learner: Learner, path: Path) -> dict[str, Any]:
    """Load a checkpoint of the same config into ``learner``; returns the samplers' state."""
    state = torch.load(path, map_location=learner.device, weights_only=False)
    if state["config"] != learner.config.to_dict():
        raise ValueError(f"checkpoint {path} was written with a different config")
    learner.load_state(state)
    for key, optimizer in learner.optimizers().items():
        optimizer.load_state_dict(state["optimizers"][key])
    learner.step = int(state["step"])
    learner.history = list(state["history"])
    learner.generator.set_state(state["generator"])
    return dict(state.get("samplers", {}))
