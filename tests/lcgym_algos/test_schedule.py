"""Learning-rate schedules and EMA weights (diffusion_policy's recipe), resumable exactly."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch
from torch import nn

from lcgym_algos import load_learner, make_learner
from lcgym_algos.registry import learner_spec
from lcgym_algos.schedule import EMA, lr_factor


def test_lr_factor_warmup_then_cosine_to_zero():
    assert [lr_factor(k, 10, "constant") for k in range(10)] == [1.0] * 10
    assert [lr_factor(k, 10, "constant", warmup=4) for k in range(4)] == [0.25, 0.5, 0.75, 1.0]
    cosine = [lr_factor(k, 104, "cosine", warmup=4) for k in range(104)]
    assert cosine[4] == 1.0 and cosine[54] == pytest.approx(0.5)
    assert cosine[-1] == pytest.approx(0.5 * (1 + math.cos(math.pi * 99 / 100)))
    assert all(a >= b for a, b in itertools.pairwise(cosine[4:]))
    with pytest.raises(ValueError, match="lr_schedule must be one of"):
        lr_factor(0, 10, "linear")


def test_ema_follows_chi_et_al_decay():
    model = nn.Linear(2, 1)
    ema = EMA(nn.Linear(2, 1), power=0.75, max_decay=0.9999)
    assert ema.decay(0) == 0.0  # the first update copies the weights
    assert ema.decay(1) == pytest.approx(1 - 2**-0.75)
    assert ema.decay(10**9) == 0.9999
    expected = None
    for update in range(5):
        with torch.no_grad():
            model.weight.add_(1.0)
        current = model.weight.detach().clone()
        d = ema.decay(update)
        expected = current if expected is None else d * expected + (1 - d) * current
        ema.step(model, update)
        torch.testing.assert_close(ema.average.weight, expected)
    assert not any(p.requires_grad for p in ema.average.parameters())


def test_the_loop_sets_the_scheduled_learning_rate(tiny_data):
    expert, general = tiny_data
    learner = make_learner(
        "bc",
        steps=12,
        lr_schedule="cosine",
        warmup_steps=2,
        device="cpu",
        **learner_spec("bc").tiny,
    )
    learner.fit(expert, general, progress=False)
    group = learner.optimizers()["policy"].param_groups[0]
    assert group["initial_lr"] == learner.config.lr
    assert group["lr"] == pytest.approx(learner.config.lr * lr_factor(11, 12, "cosine", 2))


def _dp(**fields):
    tiny = {**learner_spec("dp").tiny, "device": "cpu", "log_every": 1}
    return make_learner(
        "dp", steps=8, ema=True, lr_schedule="cosine", warmup_steps=3, **tiny, **fields
    )


def test_dp_with_ema_and_schedule_resumes_exactly_and_saves_its_ema(tiny_data, tmp_path):
    expert, general = tiny_data
    full = _dp()
    full.fit(expert, general, progress=False)
    part = _dp(checkpoint_every=2)
    part.fit(expert, general, steps=5, checkpoint_dir=tmp_path / "run", progress=False)
    resumed = _dp(checkpoint_every=2)
    resumed.fit(expert, general, checkpoint_dir=tmp_path / "run", progress=False)
    for name in ("model", "ema_model"):
        for a, b in zip(
            full.modules()[name].state_dict().values(),
            resumed.modules()[name].state_dict().values(),
            strict=True,
        ):
            assert torch.equal(a, b), name
    model, average = full.modules()["model"], full.modules()["ema_model"]
    assert not all(
        torch.equal(a, b) for a, b in zip(model.parameters(), average.parameters(), strict=True)
    )
    obs = expert.obs[:4].numpy()
    full.save(tmp_path / "model")
    np.testing.assert_array_equal(load_learner(tmp_path / "model").predict(obs), full.predict(obs))
