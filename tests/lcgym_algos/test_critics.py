"""MLP critics' training recipe (holdout, schedule, early stopping) and task features.

The reference loops below are the critic training code before the recipe fields existed:
with the defaults, the reward model, the classifier and the captioner must train exactly
as they did (same seed → same losses and weights).
"""

import math

import pytest
import torch

from lcgym_algos.critics import (
    ClassifierConfig,
    RewardConfig,
    holdout_split,
    make_critic,
    take,
)
from lcgym_algos.critics.base import critic_schedule
from lcgym_algos.data import Normalizer, normalized_batch
from lcgym_algos.sampling import BatchSampler
from tests.lcgym_algos.critic_pairs import critic_pair


def reference_train(
    critic,
    data,
    normalizer,
    targets,
    optimizer,
    steps,
    batch_size,
    generator,
    device,
    progress,
    desc,
    grad_accum=1,
):
    """``Critic._train`` before the recipe fields (verbatim loop, no bar)."""
    del progress, desc
    critic.train()
    losses = []
    sampler = BatchSampler(len(data), batch_size, generator)
    for _ in range(steps):
        optimizer.zero_grad(set_to_none=True)
        total = 0.0
        for _ in range(grad_accum):
            index = sampler.next()
            batch = normalized_batch(data, normalizer, device, index)
            targets_b = take(targets, index, device)
            loss = critic.loss(batch["obs"], batch["action"], targets_b).mean() / grad_accum
            loss.backward()
            total += float(loss.detach())
        optimizer.step()
        losses.append(total)
    critic.freeze()
    return losses


def reference_fit(critic, data, normalizer, generator):
    """``Critic.fit`` before the recipe fields."""
    device = next(critic.parameters()).device
    optimizer = torch.optim.Adam(
        [p for p in critic.parameters() if p.requires_grad], critic.config.lr
    )
    return reference_train(
        critic,
        data,
        normalizer,
        critic.targets(data),
        optimizer,
        critic.config.total_steps(len(data)),
        critic.config.batch_size,
        generator,
        device,
        False,
        "critic",
    )


@pytest.mark.parametrize(
    "config",
    [
        RewardConfig(hidden=(16, 16), steps=12, batch_size=32),
        ClassifierConfig(hidden=(16,), steps=12, batch_size=32),
    ],
    ids=["reward", "classifier"],
)
def test_defaults_and_features_off_train_bit_identically_to_before(tiny_data, config):
    _, general = tiny_data
    normalizer = Normalizer.fit(general)
    (new, g_new), (old, g_old) = critic_pair(config, general)
    assert set(new.state_dict()) == set(old.state_dict())  # no feature buffers when off
    losses = new.fit(general, normalizer, g_new, progress=False)
    assert losses == reference_fit(old, general, normalizer, g_old)
    for key, value in new.state_dict().items():
        assert torch.equal(value, old.state_dict()[key]), key


def test_holdout_split_is_by_episode_and_seeded(tiny_data):
    _, general = tiny_data
    train, held = holdout_split(general, 0.25, seed=1)
    assert torch.all(train ^ held) and held.any()
    assert not set(general.episode[train].tolist()) & set(general.episode[held].tolist())
    again = holdout_split(general, 0.25, seed=1)[1]
    assert torch.equal(held, again)
    assert not torch.equal(held, holdout_split(general, 0.25, seed=2)[1])
    assert not holdout_split(general, 0.0)[1].any()


def test_cosine_schedule_warms_up_and_decays():
    schedule = critic_schedule(RewardConfig(schedule="cosine", warmup_steps=10), 110)
    factor = schedule.factor
    assert factor(0) == pytest.approx(0.1) and factor(9) == pytest.approx(1.0)
    assert factor(60) == pytest.approx(0.5) and factor(110) == pytest.approx(0.0, abs=1e-12)
    assert critic_schedule(RewardConfig(warmup_steps=4), 5) is None  # constant: no warm-up
    with pytest.raises(ValueError, match="lr_schedule must be one of"):
        critic_schedule(RewardConfig(schedule="step"), 5)


def test_early_stopping_restores_the_best_held_out_weights(tiny_data, outcome):
    _, general = tiny_data
    config = RewardConfig(
        hidden=(64, 64),
        steps=400,
        batch_size=32,
        lr=3e-2,
        holdout=0.3,
        eval_every=10,
        patience=3,
        schedule="cosine",
        warmup_steps=5,
    )
    generator = torch.Generator().manual_seed(outcome.seed)
    critic = make_critic(config, "boxclose", general.labels, generator)
    normalizer = Normalizer.fit(general)
    losses = critic.fit(general, normalizer, generator, progress=False)
    history = critic.history
    values = [v for _, v in history["evaluations"]]
    assert history["stopped_at"] == len(losses)
    outcome.below(len(losses), 400, "updates before early stopping (of 400)")
    assert history["best_held_out_loss"] == min(values)
    assert values.index(min(values)) == len(values) - 1 - config.patience
    _, held = critic.split(general)
    assert math.isclose(critic.mean_loss(held, normalizer), min(values), rel_tol=1e-6)
    assert not any(p.requires_grad for p in critic.parameters())


@pytest.mark.parametrize("kind", ["reward", "classifier"])
def test_task_features_are_inputs_differentiable_in_the_action(tiny_data, kind):
    _, general = tiny_data
    config = (RewardConfig if kind == "reward" else ClassifierConfig)(
        hidden=(16, 16), steps=3, batch_size=32, features=True
    )
    generator = torch.Generator().manual_seed(0)
    critic = make_critic(config, "boxclose", general.labels, generator)
    normalizer = Normalizer.fit(general)
    critic.fit(general, normalizer, generator, progress=False)
    assert critic.input_dim == 9 + 4 + 3
    obs = normalizer.obs(general.obs[:5])
    action = normalizer.action(general.action[:5]).requires_grad_(True)
    inputs = critic.inputs(obs, action)
    assert inputs.shape == (5, 16)
    assert torch.equal(inputs[:, :13], torch.cat([obs, action], -1))
    raw = general.action[:5, :3] - general.obs[:5, :3]  # MetaWorld: target − hand
    expected = (raw - critic.feature_mean) / critic.feature_std
    assert torch.allclose(inputs[:, 13:], expected, atol=1e-5)
    inputs[:, 13:].sum().backward()
    assert action.grad[:, :3].abs().min() > 0 and action.grad[:, 3].abs().max() == 0
    # the features and their statistics travel with the weights
    from lcgym_algos.critics import critic_from_state, critic_state

    clone = critic_from_state(config, "boxclose", critic_state(critic))
    assert torch.equal(clone.inputs(obs, action.detach()), critic.inputs(obs, action.detach()))
