"""The run loop itself (lcgym_algos.run) on toy trainables: stage order, schedules, early
stopping, log rows, and checkpoints that resume bit-identically and refuse another config."""

from __future__ import annotations

import copy
import csv
from pathlib import Path
from typing import Any

import pytest
import torch
from torch import nn

from lcgym_algos.config import config_changes
from lcgym_algos.run import Evaluation, Progress, Run, Sink, Stage, execute
from lcgym_algos.sampling import BatchSampler
from lcgym_algos.schedule import Schedule
from lcgym_algos.train_log import TrainLogger


class Killed(Exception):
    """Raised by a toy update to interrupt a run."""


class Toy:
    """A linear regression the run trains; its weights and log rows are its state, and it
    records, in this process only, each update's stage and learning rate and its hooks."""

    def __init__(self, label: str = "toy", events: list[str] | None = None) -> None:
        self.label = label
        self.generator = torch.Generator().manual_seed(0)
        self.model = nn.Linear(3, 1)
        with torch.no_grad():
            for parameter in self.model.parameters():
                parameter.copy_(torch.randn(parameter.shape, generator=self.generator))
        self.x = torch.randn(32, 3, generator=self.generator)
        self.y = self.x.sum(-1, keepdim=True)
        self.history: list[dict[str, float]] = []
        self.calls: list[str] = []
        self.lrs: list[float] = []
        self.losses: list[float] = []
        self.events = events if events is not None else []

    def prepare(self) -> None:
        self.events.append(f"{self.label} prepare")

    def finish(self) -> None:
        self.events.append(f"{self.label} finish")

    def state(self) -> dict[str, Any]:
        return {"model": self.model.state_dict(), "history": list(self.history)}

    def load_state(self, state: dict[str, Any]) -> None:
        self.model.load_state_dict(state["model"])
        self.history[:] = state["history"]


def toy_stage(
    toy: Toy,
    name: str,
    updates: int,
    optimizer: torch.optim.Optimizer | None = None,
    killed_at: int | None = None,
    **fields: Any,
) -> Stage:
    """A stage of ``updates`` Adam updates on batches of 8 and a noise draw, both from the
    toy's generator; the toy's ``killed_at``-th update in this process raises :class:`Killed`."""
    optimizer = optimizer or torch.optim.Adam(toy.model.parameters(), lr=0.05)
    sampler = BatchSampler(len(toy.x), 8, toy.generator)

    def update() -> dict[str, float]:
        toy.calls.append(name)
        toy.lrs.append(optimizer.param_groups[0]["lr"])
        if len(toy.calls) == killed_at:
            raise Killed
        index = sampler.next()
        noise = 0.1 * torch.randn(len(index), 1, generator=toy.generator)
        loss = ((toy.model(toy.x[index]) - toy.y[index] - noise) ** 2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        toy.losses.append(float(loss.detach()))
        return {"loss": toy.losses[-1], f"{name}_loss": toy.losses[-1]}

    fields.setdefault("sink", Sink(1, history=toy.history))
    return Stage(
        name=name,
        trainable=toy,
        update=update,
        updates=updates,
        optimizers=lambda: [optimizer],
        generator=toy.generator,
        stream=sampler,
        **fields,
    )


def _untimed(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{k: v for k, v in row.items() if k != "time"} for row in rows]


def _assert_same_weights(a: nn.Module, b: nn.Module) -> None:
    for (key, value), other in zip(a.state_dict().items(), b.state_dict().values(), strict=True):
        assert torch.equal(value, other), key


def test_stages_run_in_order_each_with_exactly_its_updates():
    events: list[str] = []
    critic, policy = Toy("critic", events), Toy("policy", events)
    stages = [
        toy_stage(critic, "a", 3),
        toy_stage(critic, "b", 2),
        toy_stage(policy, "c", 4),
    ]
    execute(stages, Run(progress=False))
    assert critic.calls == ["a"] * 3 + ["b"] * 2
    assert policy.calls == ["c"] * 4
    # prepared once before its first stage, finished after its last, one trainable at a time
    assert events == ["critic prepare", "critic finish", "policy prepare", "policy finish"]


def test_each_stage_restarts_its_schedule_and_base_rate():
    toy = Toy()
    optimizer = torch.optim.Adam(toy.model.parameters(), lr=0.1)
    first, second = Schedule("cosine", 2, 5), Schedule("cosine", 1, 4)
    stages = [
        toy_stage(toy, "pretrain", 5, optimizer, schedule=first),
        toy_stage(
            toy, "finetune", 4, optimizer, schedule=second, base_lr=(0.02, lambda: [optimizer])
        ),
    ]
    execute(stages, Run(progress=False))
    expected = [0.1 * first.factor(i) for i in range(5)] + [
        0.02 * second.factor(i) for i in range(4)
    ]
    assert toy.lrs == pytest.approx(expected, rel=1e-12)
    assert toy.lrs[0] == pytest.approx(0.05) and toy.lrs[5] == pytest.approx(0.02)  # warm-ups


def test_a_stage_without_schedule_leaves_the_rates_alone():
    toy = Toy()
    execute([toy_stage(toy, "only", 3)], Run(progress=False))
    assert toy.lrs == [0.05] * 3


@pytest.mark.parametrize(("patience", "updates"), [(2, 4), (0, 5)])
def test_early_stopping_after_patience_evaluations_restores_the_best_weights(patience, updates):
    toy = Toy()
    scores = iter([3.0, 1.0, 2.0, 1.0, 1.5])  # best at the 2nd; a tie is no improvement
    snapshots: list[dict[str, torch.Tensor]] = []

    def score() -> dict[str, float]:
        snapshots.append(copy.deepcopy(toy.model.state_dict()))
        return {"held": next(scores)}

    ended: list[Progress] = []
    evaluation = Evaluation(1, score, monitor="held", keep=lambda: toy.model, patience=patience)
    stage = toy_stage(toy, "critic", 5, evaluation=evaluation, end=ended.append)
    execute([stage], Run(progress=False))
    assert toy.calls == ["critic"] * updates
    best = snapshots[1]
    assert not torch.equal(best["weight"], snapshots[-1]["weight"])  # the restore matters
    for key, value in toy.model.state_dict().items():
        assert torch.equal(value, best[key]), key
    progress = ended[0]
    assert (progress.stopped, progress.best_step, progress.best) == (bool(patience), 2, 1.0)
    assert progress.evaluations == [(1, 3.0), (2, 1.0), (3, 2.0), (4, 1.0), (5, 1.5)][:updates]
    assert [row["held"] for row in toy.history] == [3.0, 1.0, 2.0, 1.0, 1.5][:updates]


def test_log_rows_carry_their_stage_s_keys_and_number_over_the_stages():
    toy = Toy()
    stages = [
        toy_stage(toy, "first", 3, sink=Sink(2, history=toy.history)),
        toy_stage(toy, "second", 3, sink=Sink(2, history=toy.history)),
    ]
    execute(stages, Run(progress=False))
    # every 2nd update of each stage and its closing one, numbered over the trainable's stages
    assert [row["step"] for row in toy.history] == [2, 3, 5, 6]
    assert [set(row) for row in toy.history] == [
        {"step", "loss", "first_loss", "time"},
        {"step", "loss", "first_loss", "time"},
        {"step", "loss", "second_loss", "time"},
        {"step", "loss", "second_loss", "time"},
    ]
    assert [row["loss"] for row in toy.history] == [toy.losses[i] for i in (1, 2, 4, 5)]


def test_a_keyed_sink_logs_the_window_mean_and_the_next_update_s_rate():
    toy, rows = Toy(), []
    schedule = Schedule("cosine", 0, 6)
    sink = Sink(3, history=rows, window=3, key="critic_loss")
    execute([toy_stage(toy, "critic", 6, schedule=schedule, sink=sink)], Run(progress=False))
    assert _untimed(rows) == [
        {"step": 3, "critic_loss": pytest.approx(sum(toy.losses[:3]) / 3), "lr": 0.05 * 0.5},
        {"step": 6, "critic_loss": pytest.approx(sum(toy.losses[3:]) / 3), "lr": 0.0},
    ]


def test_a_policy_s_stages_share_one_count_for_rows_and_evaluations():
    toy = Toy()
    counts: list[int] = []
    evaluation = Evaluation(4, lambda: counts.append(len(toy.calls)) or {"probe": 0.0})
    sink = Sink(2, history=toy.history)
    common = {"sink": sink, "evaluation": evaluation, "shared_count": True}
    stages = [
        toy_stage(toy, "pretrain", 3, closes=False, **common),  # an inner stage: no closing row
        toy_stage(toy, "finetune", 4, **common),
    ]
    execute(stages, Run(progress=False))
    assert [row["step"] for row in toy.history] == [2, 4, 6, 7]
    assert counts == [4, 7]  # every 4 updates across the boundary, and at the run's end
    assert "probe" in toy.history[1] and "probe" not in toy.history[0]


def _two_stages(
    toy: Toy, killed_at: int | None, logger: TrainLogger | None, **fields: Any
) -> list[Stage]:
    sink = Sink(1, logger=logger, history=toy.history)
    return [
        toy_stage(toy, name, 6, killed_at=killed_at, sink=sink, checkpoint_every=2, **fields)
        for name in ("first", "second")
    ]


def _csv_rows(directory: Path) -> list[dict[str, str]]:
    with open(directory / "log.csv", newline="") as file:
        return _untimed(list(csv.DictReader(file)))


@pytest.mark.parametrize(
    ("killed_at", "checkpointed", "resumed_calls"),
    # killed in update 5: the checkpoint holds the first stage's 4th; in update 10 (the second
    # stage's 4th): the second stage's 2nd, and the finished first stage is never run again
    [(5, 4, ["first"] * 2 + ["second"] * 6), (10, 8, ["second"] * 4)],
)
def test_an_interrupted_run_resumes_bit_identically(
    tmp_path, killed_at, checkpointed, resumed_calls
):
    straight = Toy()
    logger = TrainLogger(tmp_path / "a", tensorboard=False)
    execute(_two_stages(straight, None, logger), Run(progress=False))

    checkpoint = tmp_path / "b" / "checkpoint.pt"
    with pytest.raises(Killed):
        killed = Toy()
        logger = TrainLogger(tmp_path / "b", tensorboard=False)
        execute(_two_stages(killed, killed_at, logger), Run(checkpoint, progress=False))
    assert int(float(logger.rows[-1]["step"])) == killed_at - 1  # rows after the checkpoint
    resumed, logged = Toy(), []
    logger = TrainLogger(tmp_path / "b", tensorboard=False)

    def enter() -> None:  # the log, as the resumed stage starts
        logged.append(int(float(logger.rows[-1]["step"])))

    execute(_two_stages(resumed, None, logger, enter=enter), Run(checkpoint, progress=False))

    assert resumed.calls == resumed_calls
    assert logged[0] == checkpointed  # the killed run's rows after its checkpoint are dropped
    _assert_same_weights(straight.model, resumed.model)
    assert torch.equal(straight.generator.get_state(), resumed.generator.get_state())
    assert _untimed(resumed.history) == _untimed(straight.history)
    assert [row["step"] for row in resumed.history] == list(range(1, 13))
    assert _csv_rows(tmp_path / "b") == _csv_rows(tmp_path / "a")  # no row twice, none lost


def test_a_finished_run_resumed_runs_no_update(tmp_path):
    checkpoint = tmp_path / "checkpoint.pt"
    done = Toy()
    execute(_two_stages(done, None, None), Run(checkpoint, progress=False))
    again = Toy()
    execute(_two_stages(again, None, None), Run(checkpoint, progress=False))
    assert again.calls == []
    assert again.events == ["toy prepare", "toy finish"]
    _assert_same_weights(done.model, again.model)


def test_a_failed_checkpoint_write_leaves_the_previous_one(tmp_path, monkeypatch):
    checkpoint = tmp_path / "checkpoint.pt"
    save, paths = torch.save, []

    def failing_save(obj: Any, path: Path, *args: Any, **kwargs: Any) -> None:
        paths.append(Path(path))
        if len(paths) == 2:  # the 2nd checkpoint: half written, then the disk is full
            Path(path).write_bytes(b"partial")
            raise OSError("disk full")
        save(obj, path, *args, **kwargs)

    monkeypatch.setattr(torch, "save", failing_save)
    with pytest.raises(OSError, match="disk full"):
        execute([toy_stage(Toy(), "only", 6, checkpoint_every=2)], Run(checkpoint, progress=False))
    monkeypatch.setattr(torch, "save", save)
    assert checkpoint not in paths  # written beside it, then renamed
    assert torch.load(checkpoint, weights_only=False)["progress"].done == 2

    straight, resumed = Toy(), Toy()
    execute([toy_stage(straight, "only", 6)], Run(progress=False))
    execute([toy_stage(resumed, "only", 6)], Run(checkpoint, progress=False))
    assert resumed.calls == ["only"] * 4
    _assert_same_weights(straight.model, resumed.model)


def test_a_checkpoint_of_another_config_is_refused_naming_the_changed_field(tmp_path):
    checkpoint = tmp_path / "checkpoint.pt"

    def run(config: dict[str, Any]) -> Run:
        return Run(checkpoint, config, config_changes, progress=False)

    execute([toy_stage(Toy(), "only", 3)], run({"lr": 0.05, "seed": 0}))
    toy = Toy()
    with pytest.raises(ValueError, match=r"different config \(lr: 0\.05 -> 0\.1\)"):
        execute([toy_stage(toy, "only", 3)], run({"lr": 0.1, "seed": 0}))
    assert toy.calls == []
    # a field added since the checkpoint was written is not a change
    execute([toy_stage(Toy(), "only", 3)], run({"lr": 0.05, "seed": 0, "new": 1}))


def test_a_checkpoint_of_another_run_or_unreadable_is_refused(tmp_path):
    checkpoint = tmp_path / "checkpoint.pt"
    execute([toy_stage(Toy(), "critic", 2)], Run(checkpoint, progress=False))
    with pytest.raises(ValueError, match="is of stage 'critic', not one of \\['policy'\\]"):
        execute([toy_stage(Toy(), "policy", 2)], Run(checkpoint, progress=False))
    checkpoint.write_bytes(b"truncated")
    with pytest.raises(ValueError, match="unreadable"):
        execute([toy_stage(Toy(), "critic", 2)], Run(checkpoint, progress=False))
