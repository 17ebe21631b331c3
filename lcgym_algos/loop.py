"""A learner's run as stages of :mod:`lcgym_algos.run`: its critic's, then its policy's.

A policy stage calls the learner's update (:meth:`Learner.train_step`, or a stage's own of
:meth:`Learner.policy_plan`) once per update with a :class:`Batches` that serves the streams
the learner declared (``data_needs``); the runner owns the step counter, log rows, evaluation
and resumable checkpoints, the same for every learner and critic.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator, Mapping
from typing import TYPE_CHECKING, Any

import torch

from lcgym_algos.config import critic_of
from lcgym_algos.critics import Critic, make_critic
from lcgym_algos.critics.base import CriticFit, critic_data, label_texts
from lcgym_algos.critique import CritiqueTerm
from lcgym_algos.data import TransitionData
from lcgym_algos.run import Evaluation, Sink, Stage
from lcgym_algos.sampling import BatchSampler, epochs_to_steps
from lcgym_algos.schedule import Schedule
from lcgym_algos.train_log import TrainLogger

if TYPE_CHECKING:
    from lcgym_algos.base import Learner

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
    """D_E batches in the order a policy stage would draw them (diagnostics outside a run)."""
    batches = Batches(learner, {"expert": expert})
    while True:
        yield batches.expert()


def check_data(learner: Learner, expert: TransitionData, general: TransitionData) -> None:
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


@dataclasses.dataclass(frozen=True)
class PolicyStage:
    """One planned stage of a policy's training (:meth:`Learner.policy_plan`).

    Attributes:
        name: ``"policy"`` (a one-stage learner), ``"pretrain"``, ``"finetune"``.
        updates: planned updates (the last stage runs on to the run's end).
        update: one update from the run's batch streams; returns its logged values.
        lr: the stage's base learning rate of ``lr_optimizers`` (None: the optimizers').
        lr_optimizers: the names (``Learner.optimizers``) ``lr`` is for (None: all).
    """

    name: str
    updates: int
    update: Callable[[Batches], dict[str, float]]
    lr: float | None = None
    lr_optimizers: tuple[str, ...] | None = None


def two_stage_plan(
    learner: Learner,
    n: int,
    expert_rows: int,
    update: Callable[[Batches, bool], dict[str, float]],
    lr_optimizers: tuple[str, ...] | None = None,
) -> list[PolicyStage]:
    """Pretrain on D_G, then fine-tune on D_E (the offline-RL recipes of the paper's table).

    The run's ``steps`` > 0 counts all updates, the last ``finetune_steps`` of which
    fine-tune; else ``epochs`` over the ``n`` D_G rows plus ``finetune_epochs`` over the
    ``expert_rows`` of D_E (``finetune_steps`` > 0 overrides the latter). Each stage has its
    base rate (``lr``, ``finetune_lr``) for ``lr_optimizers`` (None: all), and its schedule;
    ``update(batches, finetune)`` is one update of either stage.
    """
    c, run = learner.config, learner.run
    per_update = c.batch_size * c.grad_accum
    finetune = c.finetune_steps or epochs_to_steps(c.finetune_epochs, expert_rows, per_update)
    total = run.steps if run.steps > 0 else epochs_to_steps(run.epochs, n, per_update) + finetune
    pretrain = max(0, total - finetune)
    names = lr_optimizers
    return [
        PolicyStage("pretrain", pretrain, lambda b: update(b, False), c.lr, names),
        PolicyStage("finetune", total - pretrain, lambda b: update(b, True), c.finetune_lr, names),
    ]


def policy_bounds(learner: Learner, expert_rows: int, general_rows: int) -> tuple[int, int]:
    """(planned policy updates, updates before the last policy stage begins)."""
    plans = learner.policy_plan(expert_rows, general_rows)
    total = sum(plan.updates for plan in plans)
    return total, total - plans[-1].updates


class PolicyFit:
    """A learner's policy training as a run :class:`~lcgym_algos.run.Trainable`.

    ``prepare`` derives what the learner needs from the data (``use_data``) and binds the
    critic (trained by the run's earlier stages, or loaded) as the critique term.
    """

    def __init__(
        self,
        learner: Learner,
        expert: TransitionData,
        general: TransitionData,
        critic: CriticFit | None,
    ) -> None:
        self.learner, self.expert, self.general, self.critic = learner, expert, general, critic
        self.label = learner.name

    def prepare(self) -> None:
        learner = self.learner
        learner.use_data(self.expert, self.general)
        if critic_of(learner.config) is None:
            return
        if learner.critic is None:
            assert self.critic is not None
            learner.critic = self.critic.critic
        assert learner.normalizer is not None
        learner.critique = CritiqueTerm(
            learner.critic, self.expert, learner.normalizer, learner.config.recompute_expert_loss
        )

    def state(self) -> dict[str, Any]:
        learner = self.learner
        return {**learner.state(), "step": learner.step, "history": list(learner.history)}

    def load_state(self, state: dict[str, Any]) -> None:
        learner = self.learner
        learner.load_state(state)
        learner.step = int(state["step"])
        learner.history[:] = state["history"]

    def finish(self) -> None:
        for module in self.learner.modules().values():
            module.eval()


def learner_stages(
    learner: Learner,
    expert: TransitionData,
    general: TransitionData,
    total: int | None,
    evaluator: Evaluator | None,
    logger: TrainLogger | None,
) -> list[Stage]:
    """The run of ``learner``: its critic's stages (when it trains one), the stages the learner
    trains before its policy (:meth:`Learner.stages_before_policy`), then its policy's.

    ``total`` ends the run after that many policy updates (None: the planned ones); each
    policy stage's schedule spans its planned updates, so a run stopped early resumes exactly.
    """
    settings = learner.run
    assert learner.normalizer is not None
    stages: list[Stage] = []
    critic = None
    if critic_of(learner.config) is not None and learner.critic is None:
        critic = critic_fit(learner, expert, general)
        stages += critic.stages(settings.checkpoint_every, stage_logger(logger, "critic"))
    stages += learner.stages_before_policy(expert, general, logger)
    fit = PolicyFit(learner, expert, general, critic)
    plans = learner.policy_plan(len(expert), len(general))
    end = total if total is not None else sum(plan.updates for plan in plans)
    batches = Batches(learner, {"expert": expert, "general": general, "dataset": general})
    config, start = learner.config, 0
    scheduled = config.lr_schedule != "constant" or config.warmup_steps > 0
    for index, plan in enumerate(plans):
        last = index + 1 == len(plans)
        updates = end - start if last else min(plan.updates, end - start)
        if updates <= 0:
            break
        schedule = Schedule(config.lr_schedule, config.warmup_steps, plan.updates)
        base_lr = None
        if plan.lr is not None:
            names = plan.lr_optimizers
            base_lr = (plan.lr, lambda names=names: _optimizers(learner, names))
        stages.append(
            Stage(
                name=plan.name,
                trainable=fit,
                update=lambda plan=plan: _policy_update(learner, plan, batches),
                updates=updates,
                optimizers=lambda: list(learner.optimizers().values()),
                generator=learner.generator,
                stream=batches,
                sink=Sink(settings.log_every, logger, learner.history),
                schedule=schedule if scheduled else None,
                base_lr=base_lr,
                evaluation=_policy_evaluation(learner, evaluator, settings.eval_every),
                checkpoint_every=settings.checkpoint_every,
                shared_count=True,
                closes=last or start + updates == end,
                enter=lambda: _train_mode(learner),
                eta=lambda ms, left: (
                    f"{learner.name}: {ms:.0f} ms/update, about {left} of updates left "
                    "(+ evaluations)"
                ),
            )
        )
        start += updates
    return stages


def stage_logger(logger: TrainLogger | None, name: str) -> TrainLogger | None:
    """The logger of a stage beside the policy's: ``<logger dir>/<name>`` (None: no logging)."""
    if logger is None:
        return None
    return TrainLogger(logger.directory / name, tensorboard=logger.tensorboard)


def critic_fit(learner: Learner, expert: TransitionData, general: TransitionData) -> CriticFit:
    """The training of ``learner``'s critic on D_G (or what ``critic_data`` picks), on its own
    generator (so the policy's initialisation and batch order are the same whether the critic
    is trained or loaded)."""
    config = critic_of(learner.config)
    assert config is not None
    assert learner.normalizer is not None
    data = critic_data(config, expert, general)
    labels = label_texts(config, data)

    def make() -> Critic:
        made = make_critic(config, learner.task.name, labels, learner.critic_generator)
        return made.to(learner.device)

    return CriticFit(make, data, learner.normalizer, learner.critic_generator, config)


def _policy_update(learner: Learner, plan: PolicyStage, batches: Batches) -> dict[str, float]:
    values = plan.update(batches)
    learner.step += 1
    return values


def _optimizers(learner: Learner, names: tuple[str, ...] | None) -> list[torch.optim.Optimizer]:
    optimizers = learner.optimizers()
    return list(optimizers.values()) if names is None else [optimizers[k] for k in names]


def _train_mode(learner: Learner) -> None:
    for module in learner.modules().values():
        module.train()


def _policy_evaluation(
    learner: Learner, evaluator: Evaluator | None, every: int
) -> Evaluation | None:
    if evaluator is None:
        return None

    def score() -> dict[str, float]:
        scores = evaluator(learner)
        _train_mode(learner)
        return scores

    return Evaluation(every, score)


def plan(
    learner: Learner,
    total: int,
    expert: TransitionData,
    general: TransitionData,
    evaluates: bool,
) -> str:
    """What a fit is about to train, as text: the critic's stages and the policy's run."""
    config = learner.config
    lines = [f"{learner.name} on {learner.task.name}: D_E {len(expert)} / D_G {len(general)} steps"]
    critic = critic_of(config)
    if critic is not None and learner.critic is None:
        stages = critic.stages(critic.training_rows(critic_data(critic, expert, general)))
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
