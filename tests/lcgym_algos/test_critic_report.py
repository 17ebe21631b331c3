"""The critic report: keys and ranges, the gate, a critic trained to fit <A>, one that fails."""

import math

import numpy as np
import pytest
import torch

from lcgym.core.task import get_task
from lcgym_algos.critics import ClassifierConfig, RewardConfig, make_critic
from lcgym_algos.critics.report import (
    auc,
    balanced_accuracy,
    critic_report,
    flip_optimality,
    format_report,
    gate,
)
from lcgym_algos.data import Normalizer

TASK = get_task("boxclose")


def test_metrics_on_known_cases():
    truth = np.array([0, 0, 1, 1])
    assert balanced_accuracy(truth, np.array([0, 0, 1, 1])) == 1.0
    assert balanced_accuracy(truth, np.array([1, 1, 1, 1])) == 0.5
    assert balanced_accuracy(truth, np.array([-1, 0, 1, -1])) == 0.5  # unparsed = wrong
    assert auc(truth, np.array([0.1, 0.2, 0.3, 0.4])) == 1.0
    assert auc(truth, np.array([0.4, 0.3, 0.2, 0.1])) == 0.0
    assert auc(truth, np.ones(4)) == 0.5
    assert math.isnan(auc(np.ones(3, dtype=int), np.zeros(3)))


def test_flipped_label_has_the_other_optimality_and_the_same_rest(tiny_data):
    _, general = tiny_data
    schema = TASK.schema
    for text, codes in zip(general.labels[:200], general.codes[:200].numpy(), strict=True):
        flipped = flip_optimality(schema, text)
        assert flipped is not None and flipped != text
        parsed = schema.parse(flipped)
        assert parsed[1] == 1 - codes[1]
        assert np.array_equal(np.delete(parsed, 1), np.delete(codes, 1))


def _oracle_classifier(general, seed=0):
    """Trained on purpose: long enough on the tiny data that <A> is learnt (with features).

    It trains on all of D_G (``in_sample``): the report's held-out split is then seen data,
    which is the point here (a critic that fits <A> must pass the gate's arithmetic)."""
    config = ClassifierConfig(hidden=(64, 64), steps=1500, batch_size=64, lr=3e-3, features=True)
    generator = torch.Generator().manual_seed(seed)
    critic = make_critic(config, "boxclose", general.labels, generator)
    normalizer = Normalizer.fit(general)
    critic.fit(general, normalizer, generator, progress=False)
    return critic, normalizer


@pytest.mark.parametrize("kind", ["reward", "classifier"])
def test_report_keys_and_ranges_and_an_untrained_critic_fails_the_gate(tiny_data, kind):
    expert, general = tiny_data
    config = RewardConfig(hidden=(16,)) if kind == "reward" else ClassifierConfig(hidden=(16,))
    generator = torch.Generator().manual_seed(0)
    critic = make_critic(config, "boxclose", general.labels, generator)
    normalizer = Normalizer.fit(general)
    critic.freeze()  # untrained
    report = critic_report(
        critic, general, expert, normalizer, TASK, torch.Generator().manual_seed(1), max_expert=50
    )
    held = report["held_out"]
    assert report["kind"] == kind and report["in_sample"]
    assert 0 <= held["a_base_rate"] <= 1 and 0 <= held["a_balanced_accuracy"] <= 1
    assert 0 <= held["a_auc"] <= 1 and 0 <= held["t_accuracy"] <= 1
    if kind == "classifier":
        assert set(held["m"]) == {"gripper", "x", "y", "z"}
    assert set(report["perturbation"]["sigmas"]) == {"0.02", "0.05", "0.1", "0.2"}
    for row in report["perturbation"]["sigmas"].values():
        assert -1 <= row["cosine"] <= 1 and 0 <= row["worse_share"] <= 1
        assert 0 <= row["oracle_agreement"] <= 1
        share, worse, flat = (
            row[k] for k in ("oracle_worse_share", "cosine_oracle_worse", "cosine_oracle_flat")
        )
        if row["zero_gradient_share"] == 0 and 0 < share < 1:  # the split recombines
            assert share * worse + (1 - share) * flat == pytest.approx(row["cosine"], abs=1e-5)
    assert report["perturbation"]["oracle"] == "kinematic <A>"
    assert not report["gate"]["passed"]
    assert "Gate (misses)" in format_report(report)


def test_a_critic_trained_on_purpose_learns_the_label_and_the_direction(tiny_data, outcome):
    """Trained long on the tiny data, the classifier fits held-out <A> and its gradient points
    toward the expert's action (the cosine's threshold sits below the spread measured over
    seeds and numerics settings, 0.40–0.57: the gate's 0.5 is for the benchmark's critics)."""
    expert, general = tiny_data
    critic, normalizer = _oracle_classifier(general, outcome.seed)
    report = critic_report(
        critic, general, expert, normalizer, TASK, torch.Generator().manual_seed(1), max_expert=200
    )
    gate = report["gate"]
    outcome.above(gate["a_balanced_accuracy"], 0.9, "held-out <A> balanced accuracy")
    outcome.above(gate["cosine"], 0.25, "gradient cosine at σ 0.1")


@pytest.mark.parametrize(
    ("accuracy", "cosine", "passed"),
    [(0.9, 0.5, True), (0.95, 0.49, False), (0.89, 0.9, False), (1.0, math.nan, False)],
)
def test_the_gate_needs_both_the_accuracy_and_the_cosine(accuracy, cosine, passed):
    report = {
        "held_out": {"a_balanced_accuracy": accuracy},
        "perturbation": {"sigmas": {"0.1": {"cosine": cosine}}},
    }
    result = gate(report)
    assert result["passed"] is passed
    assert result["a_margin"] == pytest.approx(accuracy - 0.9)


def test_the_captioner_report_and_its_in_sample_flag(tiny_data, small_captioner):
    from lcgym_algos.critics import CaptionerConfig

    expert, general = tiny_data
    fields = {**small_captioner, "projector_steps": 2, "steps": 2}
    # the captioner's fit trains without the held-out episodes: not "in sample"
    config = CaptionerConfig(**fields, holdout=0.1)
    generator = torch.Generator().manual_seed(0)
    critic = make_critic(config, "boxclose", general.labels, generator)
    normalizer = Normalizer.fit(general)
    critic.fit(general, normalizer, generator, progress=False)
    report = critic_report(
        critic,
        general,
        expert,
        normalizer,
        TASK,
        torch.Generator().manual_seed(1),
        max_held_out=64,
        max_generate=4,
        max_expert=16,
    )
    assert not report["in_sample"] and report["holdout"] == 0.1
    held = report["held_out"]
    assert held["a_scored"] == held["transitions"] and 0 <= held["a_auc"] <= 1
    assert held["generate"]["samples"] == 4
    row = report["perturbation"]["sigmas"]["0.1"]
    assert "loss_rise_nats" in row and -1 <= row["cosine"] <= 1
    assert "generate:" in format_report(report)
