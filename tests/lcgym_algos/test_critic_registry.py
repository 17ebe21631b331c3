"""The critic registry: a critic kind registered in a test trains an LC learner end to end, its
report hooks run, and its metadata drives which learners use it and the bench's pairings."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest
import torch
import torch.nn.functional as F

import lcgym_algos.critics.registry as critic_registry
import lcgym_algos.registry as learner_registry
from lcgym.core.task import Task, get_task
from lcgym_algos import make_learner, register_learner
from lcgym_algos.bc import BCLearner, LCBCConfig
from lcgym_algos.bench.report import comparisons
from lcgym_algos.critics import (
    CriticConfig,
    RewardConfig,
    UnknownCriticError,
    critic_kinds,
    critic_spec,
    learners_using,
    make_critic,
    register_critic,
)
from lcgym_algos.critics.base import Critic, FeatureFn, Targets
from lcgym_algos.critics.report import critic_report, format_report
from lcgym_algos.data import Normalizer, TransitionData
from lcgym_algos.init import init_weights
from lcgym_algos.nets import mlp

TASK = get_task("boxclose")


@dataclasses.dataclass
class ToyConfig(CriticConfig):
    """A one-head <A> critic: MLP(s, a) → logit of "good"."""

    kind: str = "toy"
    hidden: tuple[int, ...] = (16,)


class ToyCritic(Critic):
    """Per-sample loss BCE(MLP(s, a), <A>)."""

    config: ToyConfig

    def __init__(
        self, config: ToyConfig, obs_dim: int, act_dim: int, features: FeatureFn | None
    ) -> None:
        super().__init__(config, obs_dim, act_dim, features)
        self.net = mlp(self.input_dim, config.hidden, 1, "relu")

    def targets(self, data: TransitionData) -> Targets:
        return {"good": data.codes[:, 1].to(torch.float32)}

    def logit(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(self.inputs(obs, action)).squeeze(-1)

    def loss(self, obs: torch.Tensor, action: torch.Tensor, targets: Targets) -> torch.Tensor:
        logit = self.logit(obs, action)
        return F.binary_cross_entropy_with_logits(logit, targets["good"], reduction="none")


def _build(
    config: ToyConfig,
    task: Task,
    labels: list[str],
    generator: torch.Generator,
    extra: dict[str, Any],
    features: FeatureFn | None,
) -> ToyCritic:
    del labels, extra
    return init_weights(ToyCritic(config, task.obs_dim, task.act_dim, features), generator)


def _scores(critic, obs, action, data, task, chunk, max_generate) -> dict[str, Any]:
    score = critic.logit(obs, action).sigmoid().cpu().numpy()
    return {"a_score": score, "a_pred": (score > 0.5).astype(np.int64)}


def _extra(scores: dict[str, Any], data: TransitionData, task: Task) -> dict[str, Any]:
    return {"toy_mean_score": float(np.mean(scores["a_score"])), "toy_rows": len(data)}


@pytest.fixture
def toy(monkeypatch):
    """Kind ``toy`` and learner ``lc-bc-toy`` registered for this test only."""
    monkeypatch.setattr(critic_registry, "_REGISTRY", dict(critic_registry._REGISTRY))
    monkeypatch.setattr(learner_registry, "_REGISTRY", dict(learner_registry._REGISTRY))
    register_critic(
        "toy",
        ToyConfig,
        _build,
        scores=_scores,
        held_out_extra=_extra,
        loss_tokens=lambda targets: torch.full((len(targets["good"]),), 2.0),
    )
    register_learner(
        "lc-bc-toy",
        BCLearner,
        lambda: LCBCConfig(critic=ToyConfig()),
        family="BC",
        order=7,
        baseline="bc",
        imitation_loss="bc",
    )


def test_a_registered_critic_trains_an_lc_learner_and_reports_through_its_hooks(tiny_data, toy):
    expert, general = tiny_data
    assert "toy" in critic_kinds() and learners_using("toy") == ["lc-bc-toy"]
    learner = make_learner(
        "lc-bc-toy",
        task="boxclose",
        device="cpu",
        steps=20,
        hidden=(32, 32),
        **{"critic.steps": 10, "critic.batch_size": 32},
    )
    learner.fit(expert, general, progress=False)
    assert isinstance(learner.critic, ToyCritic)
    assert np.isfinite(learner.predict(expert.obs[:4].numpy())).all()

    report = critic_report(
        learner.critic,
        general,
        expert,
        learner.normalizer,
        TASK,
        torch.Generator().manual_seed(1),
        max_expert=32,
    )
    held = report["held_out"]
    assert report["kind"] == "toy" and held["toy_rows"] == held["transitions"]
    assert 0 <= held["toy_mean_score"] <= 1 and "t_accuracy" not in held
    row = report["perturbation"]["sigmas"]["0.1"]
    assert row["loss_rise_nats"] == pytest.approx(2 * row["loss_rise"])
    assert report["perturbation"]["oracle"] == "kinematic <A>"
    assert "loss rise (nats, summed)" in format_report(report)


def test_a_task_without_an_action_oracle_reports_the_distance_one(tiny_data, toy):
    expert, general = tiny_data
    critic = make_critic(ToyConfig(), "boxclose", [], torch.Generator().manual_seed(0))
    critic.freeze()
    plain = dataclasses.replace(TASK, action_oracle=None)
    report = critic_report(
        critic,
        general,
        expert,
        Normalizer.fit(general),
        plain,
        torch.Generator().manual_seed(1),
        max_expert=16,
    )
    row = report["perturbation"]["sigmas"]["0.1"]
    assert report["perturbation"]["oracle"] == "distance"
    assert row["oracle_agreement"] == pytest.approx(row["worse_share"])


def test_the_bench_pairs_a_new_critics_learner_by_its_registered_baseline(toy):
    pairs = set(comparisons({"bc", "lc-bc", "lc-bc-reward", "lc-bc-toy", "dp", "lc-dp-reward"}))
    assert {("lc-bc", "lc-bc-reward"), ("lc-bc-toy", "bc")} <= pairs
    assert ("lc-bc", "lc-dp-reward") not in pairs and ("lc-bc-toy", "lc-bc") not in pairs


def test_third_party_critic_via_entry_point(monkeypatch):
    class Plugin:
        def load(self):
            return lambda: register_critic("toy", ToyConfig, _build, scores=_scores)

    monkeypatch.setattr(critic_registry, "_REGISTRY", dict(critic_registry._REGISTRY))
    monkeypatch.setattr(
        critic_registry,
        "entry_points",
        lambda group: [Plugin()] if group == critic_registry.ENTRY_POINT_GROUP else [],
    )
    assert critic_spec("toy").config_cls is ToyConfig


def test_unknown_and_mismatched_kinds_are_value_errors():
    with pytest.raises(UnknownCriticError, match="unknown critic kind 'nope'; available: "):
        critic_spec("nope")
    with pytest.raises(ValueError, match=r"RewardConfig.kind is 'reward'"):
        register_critic("other", RewardConfig, _build, scores=_scores)
    with pytest.raises(ValueError, match="critic kind 'reward' needs a RewardConfig"):
        make_critic(
            dataclasses.replace(ToyConfig(), kind="reward"),
            "boxclose",
            [],
            torch.Generator().manual_seed(0),
        )
