"""The one run loop: a run is a list of stages, executed in order (policies and critics alike).

A :class:`Stage` says what is trained (a :class:`Trainable`), by which update (one optimizer
update drawing from the stage's batch stream), for how many updates, with which learning-rate
:class:`~lcgym_algos.schedule.Schedule` (restarting at the stage), which :class:`Evaluation`
(a policy evaluator, a held-out loss; optionally early stopping with best-weights restore) and
where its rows go (:class:`Sink`). :func:`execute` runs the stages; control flows one way:
runner → stage → update. With a checkpoint file the run resumes bit-identically: the file
(rewritten atomically every ``checkpoint_every`` updates and at the end of each stage) holds
the last stage touched, its progress and the state of what it trains; the stages before it
are finished and skipped.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import torch
from tqdm.auto import tqdm

from lcgym_algos.schedule import Schedule, set_base_rates, set_learning_rates
from lcgym_algos.train_log import TrainLogger, format_duration

ETA_AFTER = 20
"""Updates of a stage timed before its time estimate is announced."""


class Trainable(Protocol):
    """What stages train: a policy learner or a critic.

    ``prepare`` runs once per process, before the trainable's first update (after a resumed
    run restored it); ``state``/``load_state`` hold all a checkpoint resumes it from besides
    the stage's optimizers, generator and stream (weights, counters, histories); ``finish``
    runs after its last stage (eval mode, frozen).
    """

    label: str

    def prepare(self) -> None: ...

    def state(self) -> dict[str, Any]: ...

    def load_state(self, state: dict[str, Any]) -> None: ...

    def finish(self) -> None: ...


class Stream(Protocol):
    """A stage's batch stream: its samplers' positions are checkpointed."""

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


@dataclasses.dataclass
class Evaluation:
    """What a stage evaluates every ``every`` updates (and at its closing update).

    Attributes:
        every: updates between evaluations (0: only at the closing update).
        score: the metrics, merged into the log row (restores train mode itself).
        monitor: a metric to minimise: with it the best weights of ``keep`` are restored at
            the stage's end, and ``patience`` evaluations without improvement stop it.
        keep: the module whose best weights are kept (a callable: it may be made late).
        patience: evaluations without improvement before stopping (0: never stops early).
    """

    every: int
    score: Callable[[], dict[str, float]]
    monitor: str | None = None
    keep: Callable[[], torch.nn.Module] | None = None
    patience: int = 0


@dataclasses.dataclass
class Sink:
    """Where a stage's log rows go: ``logger`` (CSV, TensorBoard) and ``history`` (a list).

    Attributes:
        every: updates per logged row.
        window: a row's values are means over the last ``window`` updates (1: the update's own).
        key: when set, the update's ``"loss"`` is logged as ``key`` with the learning rate
            (``lr``) of the next update (the critics' rows).
    """

    every: int
    logger: TrainLogger | None = None
    history: list[dict[str, float]] | None = None
    window: int = 1
    key: str | None = None


@dataclasses.dataclass
class Stage:
    """One stage of a run.

    Attributes:
        name: unique in the run (``"critic"``, ``"projector"``, ``"policy"``, ``"pretrain"``).
        trainable: what it trains.
        update: one optimizer update; returns its logged values.
        updates: updates the stage runs (to its end, or to the run's end for a policy).
        optimizers: the stage's optimizers (a callable: a restored learner builds new ones).
        generator: the random stream of its updates (checkpointed).
        stream: its batch stream (checkpointed).
        sink: its log rows.
        schedule: its learning-rate schedule (None: the optimizers' rates are left alone).
        base_lr: the stage's base learning rate and the optimizers it is for (None: theirs).
        evaluation: what it evaluates (None: nothing).
        checkpoint_every: updates between checkpoints (0: at the stage's end only).
        shared_count: the trainable's update count runs on from its earlier stages (a policy's
            ``step``; logging, evaluation and checkpoints on it), else the stage counts its own
            (a critic's stages; its rows still number over all of them).
        closes: its last update always logs and evaluates (not a policy's inner stage).
        enter: before its first update in this process (e.g. which parameters train).
        end: after its last update, with its progress (e.g. the critic's held-out history).
        opening: announced when it starts fresh.
        eta: the time-estimate line, given the ms per update and the remaining time.
    """

    name: str
    trainable: Trainable
    update: Callable[[], dict[str, float]]
    updates: int
    optimizers: Callable[[], list[torch.optim.Optimizer]]
    generator: torch.Generator
    stream: Stream
    sink: Sink
    schedule: Schedule | None = None
    base_lr: tuple[float, Callable[[], list[torch.optim.Optimizer]]] | None = None
    evaluation: Evaluation | None = None
    checkpoint_every: int = 0
    shared_count: bool = False
    closes: bool = True
    enter: Callable[[], None] | None = None
    end: Callable[[Progress], None] | None = None
    opening: str | None = None
    eta: Callable[[float, str], str] | None = None


@dataclasses.dataclass
class Progress:
    """A stage's progress: updates done, recent values, evaluations, the best so far."""

    done: int = 0
    recent: list[dict[str, float]] = dataclasses.field(default_factory=list)
    evaluations: list[tuple[int, float]] = dataclasses.field(default_factory=list)
    best: float = math.inf
    best_step: int = 0
    best_state: dict[str, Any] | None = None
    stale: int = 0
    stopped: bool = False


@dataclasses.dataclass
class Run:
    """Bookkeeping of one :func:`execute`: its checkpoint file, bars, announcements.

    Attributes:
        checkpoint: the run's checkpoint file (None: not resumable).
        config: the config the checkpoint is written with.
        compare: what changed from a saved config to ``config`` (a change: ValueError).
        progress: show tqdm bars.
        announce: gets the stages' openings, ETAs and resume points as text.
    """

    checkpoint: Path | None = None
    config: dict[str, Any] | None = None
    compare: Callable[[dict[str, Any], dict[str, Any]], list[str]] | None = None
    progress: bool = True
    announce: Callable[[str], None] | None = None

    def load(self) -> dict[str, Any] | None:
        """The checkpoint's content (None: there is none); unreadable or another config's:
        ValueError."""
        if self.checkpoint is None or not self.checkpoint.exists():
            return None
        try:
            saved = torch.load(self.checkpoint, map_location="cpu", weights_only=False)
        except Exception as err:  # a truncated file: say which, do not start over silently
            raise ValueError(
                f"checkpoint {self.checkpoint} is unreadable ({err.__class__.__name__}); "
                "delete it to train from the start"
            ) from err
        if self.compare is not None and self.config is not None:
            changes = self.compare(saved["config"], self.config)
            if changes:  # a field added to the config since the checkpoint is not a change
                raise ValueError(
                    f"checkpoint {self.checkpoint} was written with a different config "
                    f"({'; '.join(changes)}); use another --out or delete the checkpoint"
                )
        return saved

    def save(self, stage: Stage, progress: Progress, counted: dict[str, int], clock: dict) -> None:
        """Write the stage's state and progress atomically."""
        if self.checkpoint is None:
            return
        state = {
            "config": self.config,
            "stage": stage.name,
            "progress": progress,
            "counted": dict(counted),
            "clock": dict(clock),
            "trainable": stage.trainable.state(),
            "optimizers": [o.state_dict() for o in stage.optimizers()],
            "generator": stage.generator.get_state(),
            "stream": stage.stream.state_dict(),
        }
        self.checkpoint.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.checkpoint.with_suffix(".tmp")
        torch.save(state, tmp)
        tmp.replace(self.checkpoint)


def execute(stages: list[Stage], run: Run) -> None:
    """Run ``stages`` in order, from where ``run.checkpoint`` left off."""
    saved = run.load()
    names = [stage.name for stage in stages]
    if saved is not None and saved["stage"] not in names:
        raise ValueError(
            f"checkpoint {run.checkpoint} is of stage {saved['stage']!r}, not one of {names}"
        )
    first = names.index(saved["stage"]) if saved is not None else 0
    counted: dict[str, int] = dict(saved["counted"]) if saved is not None else {}
    clock: dict[str, float] = dict(saved["clock"]) if saved is not None else {}
    prepared: set[str] = set()
    for index, stage in enumerate(stages):
        if index < first:
            continue
        label = stage.trainable.label
        progress = Progress()
        if saved is not None and index == first:
            progress = saved["progress"]
            stage.trainable.load_state(saved["trainable"])
            for optimizer, state in zip(stage.optimizers(), saved["optimizers"], strict=True):
                optimizer.load_state_dict(state)
            stage.generator.set_state(saved["generator"])
            stage.stream.load_state_dict(saved["stream"])
        if label not in prepared:
            stage.trainable.prepare()
            prepared.add(label)
            if stage.sink.logger is not None:  # a killed run's rows after this point go
                stage.sink.logger.resume_at(counted.get(label, 0) + progress.done)
        if progress.done < stage.updates and not progress.stopped:
            _run_stage(stage, progress, run, counted, clock)
        counted[label] = counted.get(label, 0) + progress.done
        last = index + 1 == len(stages) or stages[index + 1].trainable is not stage.trainable
        if last:
            stage.trainable.finish()


def _run_stage(
    stage: Stage, progress: Progress, run: Run, counted: dict[str, int], clock: dict[str, float]
) -> None:
    """The stage's updates from ``progress.done`` on (logging, evaluation, checkpoints)."""
    label = stage.trainable.label
    before = counted.get(label, 0)
    base = before if stage.shared_count else 0  # the count logging and checkpoints go by
    if run.announce is not None:
        if progress.done:
            run.announce(
                f"{label} {stage.name}: resumed at update {base + progress.done} "
                f"(resumed from {run.checkpoint})"
            )
        elif stage.opening is not None:
            run.announce(stage.opening)
    if stage.enter is not None:
        stage.enter()
    bar = tqdm(
        total=base + stage.updates,
        initial=base + progress.done,
        desc=label if stage.shared_count else f"{label} {stage.name}",
        disable=None if run.progress else True,
    )
    started, start, since = time.perf_counter(), progress.done, clock.get(label, 0.0)
    sink, evaluation = stage.sink, stage.evaluation
    while progress.done < stage.updates:
        _set_rates(stage, progress.done)
        values = stage.update()
        progress.done += 1
        bar.update(1)
        count, closing = base + progress.done, stage.closes and progress.done == stage.updates
        clock[label] = elapsed = since + time.perf_counter() - started
        timed = progress.done - start == ETA_AFTER
        if stage.eta is not None and run.announce is not None and timed:
            per = (time.perf_counter() - started) / ETA_AFTER
            left = format_duration(per * (stage.updates - progress.done))
            run.announce(stage.eta(per * 1000, left))
        step = before + progress.done
        row = _row(stage, progress, values, step, count, closing, elapsed)
        if evaluation is not None and (
            closing or (evaluation.every and count % evaluation.every == 0)
        ):
            row = row or ({"step": step} if sink.key else {"step": step, **values, "time": elapsed})
            scores = evaluation.score()
            row.update(scores)
            if evaluation.monitor is not None:
                _track_best(evaluation, progress, scores[evaluation.monitor])
        if row:
            if sink.history is not None:
                sink.history.append(row)
            if sink.logger is not None:
                sink.logger.log(row)
            if "loss" in values and sink.key is None:
                bar.set_postfix(loss=f"{values['loss']:.4f}")
        if progress.stopped:
            break
        if progress.done < stage.updates and stage.checkpoint_every:
            if count % stage.checkpoint_every == 0:
                run.save(stage, progress, counted, clock)
    bar.close()
    if progress.best_state is not None and evaluation is not None and evaluation.keep is not None:
        evaluation.keep().load_state_dict(progress.best_state)
    progress.recent = []
    if stage.end is not None:
        stage.end(progress)
    run.save(stage, progress, counted, clock)


def _set_rates(stage: Stage, update: int) -> None:
    """The learning rates of the stage's update ``update`` (0-based)."""
    if stage.schedule is not None:
        set_learning_rates(stage.optimizers(), stage.schedule.factor(update))
    if stage.base_lr is not None:
        base, optimizers = stage.base_lr
        set_base_rates(optimizers(), base)


def _row(
    stage: Stage,
    progress: Progress,
    values: dict[str, float],
    step: int,
    count: int,
    closing: bool,
    elapsed: float,
) -> dict[str, float]:
    """The log row numbered ``step`` of this update, or {} (none due at ``count``)."""
    sink = stage.sink
    if sink.window > 1:
        progress.recent = [*progress.recent[-(sink.window - 1) :], values]
    if not (count % sink.every == 0 or closing):
        return {}
    recent = progress.recent if sink.window > 1 else [values]
    if sink.key is None:
        return {"step": step, **values, "time": elapsed}
    mean = sum(r["loss"] for r in recent) / len(recent)
    group = stage.optimizers()[0].param_groups[0]
    lr = group["lr"]  # the next update's:
    if stage.schedule is not None:
        lr = group["initial_lr"] * stage.schedule.factor(progress.done)
    return {"step": step, sink.key: mean, "lr": lr, "time": elapsed}


def _track_best(evaluation: Evaluation, progress: Progress, value: float) -> None:
    """Keep the best weights; count evaluations without improvement (early stopping)."""
    progress.evaluations.append((progress.done, value))
    if value < progress.best:
        progress.best, progress.best_step, progress.stale = value, progress.done, 0
        if evaluation.keep is not None:
            progress.best_state = copy.deepcopy(evaluation.keep().state_dict())
    else:
        progress.stale += 1
        progress.stopped = bool(evaluation.patience and progress.stale >= evaluation.patience)
