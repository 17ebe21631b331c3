"""The shared loop serves the streams a learner declares and resumes a learner-owned update."""

from __future__ import annotations

import dataclasses

import pytest
import torch
from torch import nn

from lcgym_algos.base import Learner
from lcgym_algos.config import RUN_FIELDS, LearnerConfig, RunSettings
from lcgym_algos.init import init_weights
from lcgym_algos.loop import Batches


class TwoOptimizerLearner(Learner):
    """A toy actor-critic that owns its update: a Q step on D_G every update, a delayed actor
    step on D_E every second update (the shape of TD3+BC / DWBC updates)."""

    data_needs = ("expert", "general", "dataset")

    def build(self, obs_dim: int, act_dim: int) -> None:
        # every random choice from the learner's generator (global RNG would break resume)
        self.actor = init_weights(nn.Linear(obs_dim, act_dim), self.generator)
        self.q = init_weights(nn.Linear(obs_dim + act_dim, 1), self.generator)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=1e-2)
        self.q_opt = torch.optim.Adam(self.q.parameters(), lr=1e-2)
        self.seen: list[set[str]] = []

    def modules(self) -> dict[str, nn.Module]:
        return {"actor": self.actor, "q": self.q}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"actor": self.actor_opt, "q": self.q_opt}

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.actor(obs))

    def train_step(self, batches: Batches) -> dict[str, float]:
        data = batches.dataset()
        general = batches.general()
        self.seen.append(set(data) | set(general))
        target = data["label_reward"]
        q = self.q(torch.cat([data["obs"], data["action"]], dim=-1)).squeeze(-1)
        q_loss = ((q - target) ** 2).mean()
        self.q_opt.zero_grad()
        q_loss.backward()
        self.q_opt.step()
        losses = {"q": float(q_loss.detach())}
        if (self.step + 1) % 2 == 0:
            expert = batches.expert()
            bc = ((self.act(expert["obs"]) - expert["action"]) ** 2).sum(-1).mean()
            self.actor_opt.zero_grad()
            bc.backward()
            self.actor_opt.step()
            losses["bc"] = float(bc.detach())
        return losses


def _learner(steps: int, **fields) -> TwoOptimizerLearner:
    run_keys = {k: fields.pop(k) for k in list(fields) if k in RUN_FIELDS}
    config = LearnerConfig(task="boxclose", batch_size=16, **fields)
    return TwoOptimizerLearner(config, "toy", RunSettings(steps=steps, log_every=1, **run_keys))


def test_dataset_batches_carry_terminals_timeouts_and_label_rewards(tiny_data):
    expert, general = tiny_data
    learner = _learner(4)
    learner.fit(expert, general, progress=False)
    assert {"obs", "action", "next_obs", "label_reward", "terminals", "timeouts"} <= set.union(
        *learner.seen
    )
    rows = [r for r in learner.history if "bc" in r]
    assert [r["step"] for r in rows] == [2, 4]  # the learner's own delayed actor update
    assert general.terminals.any() or general.timeouts.any()


def test_undeclared_stream_is_refused(tiny_data):
    class ExpertOnly(TwoOptimizerLearner):
        data_needs = ("expert",)

    expert, general = tiny_data
    learner = ExpertOnly(LearnerConfig(task="boxclose", batch_size=16), "toy", RunSettings(steps=2))
    with pytest.raises(KeyError, match="declares data_needs"):
        learner.fit(expert, general, progress=False)


def test_resume_of_a_learner_owned_update_is_exact(tiny_data, tmp_path):
    expert, general = tiny_data
    full = _learner(9)
    full.fit(expert, general, progress=False)
    part = _learner(9, checkpoint_every=3)
    part.fit(expert, general, steps=5, checkpoint_dir=tmp_path, progress=False)
    resumed = _learner(9, checkpoint_every=3)
    resumed.fit(expert, general, checkpoint_dir=tmp_path, progress=False)
    for name, module in full.modules().items():
        for a, b in zip(
            module.state_dict().values(),
            resumed.modules()[name].state_dict().values(),
            strict=True,
        ):
            assert torch.equal(a, b), name
    strip = [{k: v for k, v in r.items() if k != "time"} for r in full.history]
    assert [{k: v for k, v in r.items() if k != "time"} for r in resumed.history] == strip
    assert resumed.config == full.config
    assert dataclasses.asdict(resumed.run) == dataclasses.asdict(full.run) | {"checkpoint_every": 3}


def test_a_checkpoint_of_another_config_is_refused_with_the_changed_field(tiny_data, tmp_path):
    expert, general = tiny_data
    _learner(9, checkpoint_every=3).fit(
        expert, general, steps=3, checkpoint_dir=tmp_path, progress=False
    )
    with pytest.raises(ValueError, match=r"different config \(lr: 0\.001 -> 0\.01\)"):
        _learner(9, checkpoint_every=3, lr=1e-2).fit(
            expert, general, checkpoint_dir=tmp_path, progress=False
        )
    # a field added to the config after the checkpoint was written is not a change
    path = tmp_path / "checkpoint.pt"
    state = torch.load(path, weights_only=False)
    del state["config"]["warmup_steps"]
    torch.save(state, path)
    resumed = _learner(9, checkpoint_every=3)
    resumed.fit(expert, general, checkpoint_dir=tmp_path, progress=False)
    assert resumed.step == 9 and resumed.history[0]["step"] == 1
