"""Offline RL on label rewards: the d3rlpy-backed learners learn a reward they are given, keep
the paper's features d3rlpy lacks, and any d3rlpy algorithm runs by name (the fit / save / load /
resume contract is in test_learners.py, for every learner)."""

import copy
import importlib.util

import pytest
import torch
from torch import nn

from lcgym.core.task import get_task
from lcgym_algos import learner_spec, make_learner
from lcgym_algos.data import Normalizer, TransitionData
from lcgym_algos.dp import DDPMSchedule
from lcgym_algos.loop import Batches
from lcgym_algos.registry import UnknownLearnerError
from lcgym_algos.schedule import Schedule

if importlib.util.find_spec("d3rlpy") is None:  # importorskip would print gym's notice
    pytest.skip("needs lcgym[d3rlpy]", allow_module_level=True)

OBS, ACT = 9, 4  # BoxClose's dims (the toy borrows its action box)
TASK = get_task("boxclose")


def bandit(rows=8192, seed=0):
    """One-step episodes with uniform actions and reward −‖a − a*(s)‖², a*(s) = tanh(W s)."""
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(rows, OBS, generator=g)
    weights = torch.randn(OBS, ACT, generator=g) / 3
    best = torch.tanh(obs @ weights) * 0.8
    action = torch.rand(rows, ACT, generator=g) * 2 - 1
    data = TransitionData(
        task="boxclose",
        obs=obs,
        action=action,
        next_obs=obs.clone(),
        labels=["<T> x <A> y <M> z"] * rows,
        codes=torch.zeros(rows, 3, dtype=torch.int64),
        label_reward=-((action - best) ** 2).sum(-1),
        terminals=torch.ones(rows, dtype=torch.bool),
        timeouts=torch.zeros(rows, dtype=torch.bool),
        is_expert=torch.zeros(rows, dtype=torch.bool),
        episode=torch.arange(rows),
    )
    return data, weights


def regret(learner, weights, seed=1):
    """Mean ‖π(s) − a*(s)‖² on fresh states, and the same for uniform random actions."""
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(512, OBS, generator=g)
    best = torch.tanh(obs @ weights) * 0.8
    policy = torch.as_tensor(learner.predict(obs.numpy()))
    random = torch.rand(512, ACT, generator=g) * 2 - 1
    return float(((policy - best) ** 2).sum(-1).mean()), float(
        ((random - best) ** 2).sum(-1).mean()
    )


@pytest.mark.parametrize(
    ("name", "extra"),
    [
        # SAC's entropy term at temperature ~1 outweighs a reward of this scale: keep it small
        (
            "cql",
            {
                "bc_epochs": 0,
                "conservative_weight": 0.1,
                "critic_lr": 3e-3,
                "temp_lr": 0,
                "batch_size": 128,
                "n_action_samples": 10,
                "options": {"initial_temperature": 0.001},
            },
        ),
        ("td3+bc", {"alpha": 2.5, "finetune_steps": 1}),  # the TD3+BC paper's α
        ("d3rlpy:IQLConfig", {"batch_size": 64, "options": {"expectile": 0.9}}),
    ],
)
def test_each_learns_the_best_action_of_a_bandit_from_random_actions(name, extra, outcome):
    data, weights = bandit(seed=outcome.seed)
    tiny = {**learner_spec(name).tiny, "hidden": (64, 64)} if name != "d3rlpy:IQLConfig" else {}
    overrides = {**tiny, "lr": 3e-3, **extra, "seed": outcome.seed}
    learner = make_learner(name, task="boxclose", device="cpu", **overrides)
    learner.fit(data, data, steps=1000, progress=False)
    ours, random = regret(learner, weights)
    # 0.22–0.30 over 5 seeds × 3 numerics settings (make test-outcomes)
    outcome.below(ours / random, 0.4, "regret / a random policy's")


def test_cql_warmup_trains_the_actor_by_likelihood_then_by_q(tiny_data):
    expert, general = tiny_data
    learner = make_learner(
        "cql", device="cpu", log_every=1, **{**learner_spec("cql").tiny, "bc_steps": 3}
    )
    history = learner.fit(expert, general, steps=6, progress=False)
    assert [row["bc_warmup"] for row in history] == [1, 1, 1, 0, 0, 0]
    assert "compute_actor_loss" not in learner.impl.__dict__  # the override never outlives a step
    from d3rlpy.models.torch import get_parameter

    assert (
        float(get_parameter(learner.impl.modules.log_alpha).detach().exp()) == 1.0
    )  # α' stays fixed


def test_td3_plus_bc_fine_tunes_on_expert_rows_with_its_own_rates(tiny_data):
    expert, general = tiny_data
    tiny = {**learner_spec("td3+bc").tiny, "finetune_steps": 2, "finetune_lr": 1e-5, "lr": 1e-3}
    learner = make_learner("td3+bc", device="cpu", log_every=1, steps=5, **tiny)
    history = learner.fit(expert, general, progress=False)
    assert [row["finetune"] for row in history] == [0, 0, 0, 1, 1]
    lrs = {g["lr"] for o in learner.optimizers().values() for g in o.param_groups}
    assert lrs == {1e-5}


def test_a_schedule_restarts_at_the_fine_tuning_stage(tiny_data):
    """Warm-up + cosine runs once per stage: fine-tuning starts with its own warm-up at its own
    rate instead of running at the tail of one decay spanning both stages."""
    expert, general = tiny_data
    tiny = {**learner_spec("edp").tiny, "finetune_steps": 4, "lr": 1e-3, "finetune_lr": 2e-3}
    learner = make_learner(
        "edp", device="cpu", lr_schedule="cosine", warmup_steps=2, steps=8, **tiny
    )
    plans = learner.policy_plan(len(expert), len(general))
    assert [(plan.name, plan.updates) for plan in plans] == [("pretrain", 4), ("finetune", 4)]
    assert [Schedule("cosine", 2, 4).factor(k) for k in range(4)] == [0.5, 1.0, 1.0, 0.5]
    learner.fit(expert, general, progress=False)
    # the last update (the stage's 4th) ran at finetune_lr x 0.5, not near the decay's end
    assert learner.optimizer.param_groups[0]["lr"] == pytest.approx(1e-3)


def test_unknown_d3rlpy_names_and_options_fail_clearly():
    with pytest.raises(UnknownLearnerError, match=r"known: .*IQLConfig"):
        learner_spec("d3rlpy:NopeConfig")
    with pytest.raises(ValueError, match="no field"):
        make_learner("d3rlpy:IQLConfig", device="cpu", **{"options.nope": 1}).create()
    with pytest.raises(ValueError, match="continuous"):
        make_learner("d3rlpy:DQNConfig", device="cpu").create()


def test_d3rlpy_noise_does_not_touch_the_global_generator(tiny_data):
    expert, general = tiny_data
    torch.manual_seed(123)
    before = torch.get_rng_state()
    make_learner("cql", device="cpu", **learner_spec("cql").tiny).fit(
        expert, general, steps=3, progress=False
    )
    assert torch.equal(torch.get_rng_state(), before)


def test_dt_conditions_its_action_on_the_return_it_is_asked_for(outcome):
    """One-step episodes: a = +0.5 earns 1, a = −0.5 earns 0 (normalized units, inside the
    action box); asked for 1 it should pick +0.5, asked for 0, −0.5."""
    data, _ = bandit(rows=2048, seed=outcome.seed)
    g = torch.Generator().manual_seed(3 + outcome.seed)
    good = torch.rand(len(data), generator=g) < 0.5
    unit = torch.where(good[:, None], 0.5, -0.5).expand(-1, ACT)
    low, high = (torch.tensor(bound) for bound in (TASK.action_low, TASK.action_high))
    data.action = (low + (unit + 1) * 0.5 * (high - low)).contiguous()
    data.label_reward = good.float()
    tiny = {**learner_spec("dt").tiny, "batch_size": 64, "target_return": "1.0"}
    learner = make_learner("dt", task="boxclose", device="cpu", seed=outcome.seed, **tiny)
    learner.fit(data, data, steps=500, progress=False)
    obs = learner.normalizer.obs(data.obs[:256])[:, None]
    zeros = torch.zeros(256, 1, ACT)
    steps = torch.ones(256, 1, dtype=torch.long)
    with torch.no_grad():
        one = learner.transformer_actions(obs, zeros, torch.ones(256, 1, 1) / learner.scale, steps)
        zero = learner.transformer_actions(obs, zeros, torch.zeros(256, 1, 1), steps)
    assert learner.scale == 1.0 and learner.target == 1.0
    # bounds below the spread over seeds and numerics settings (+0.51…+0.54, −0.34…−0.58)
    outcome.above(one.mean(), 0.25, "mean action asked for return 1")
    outcome.below(zero.mean(), -0.15, "mean action asked for return 0")


def test_dt_windows_stay_inside_their_episode(tiny_data):
    expert, general = tiny_data
    learner = make_learner("dt", device="cpu", **learner_spec("dt").tiny)  # context 4
    learner.fit(expert, general, steps=1, progress=False)
    second = int(torch.nonzero(general.episode == 1)[0])  # first row of episode 1
    batch = learner.batch_tensors(general, torch.tensor([second + 1, second + 5]))
    assert batch["timesteps"].tolist() == [[0, 0, 1, 2], [3, 4, 5, 6]]
    assert torch.all(batch["obs"][0, :2] == 0)
    real = learner.normalizer.obs(general.obs[second : second + 2])
    assert torch.equal(batch["obs"][0, 2:], real)
    rewards = general.label_reward[general.episode == 1].double()
    expected = float(rewards[1:].sum()) / learner.scale  # R̂ at the window's last row
    assert float(batch["rtg"][0, -1, 0]) == pytest.approx(expected, rel=1e-5)
    assert learner.target == pytest.approx(
        float(expert.label_reward.sum()) / int(expert.episode.max() + 1), rel=1e-5
    )


def test_dt_rollouts_subtract_each_steps_label_reward(tiny_data):
    from lcgym_algos.evaluation import evaluate

    expert, general = tiny_data
    learner = make_learner("dt", device="cpu", **learner_spec("dt").tiny)
    learner.fit(expert, general, steps=2, progress=False)
    session = learner.session(1)
    obs = expert.obs[:3].numpy()
    session.reset(0, obs[0])
    session.act(obs[:1], [0])
    session.observe(0, {"critique_reward": 0.75})
    session.act(obs[1:2], [0])
    ctx = session.context[0]
    assert ctx["rtg"] == pytest.approx(
        [learner.target / learner.scale, (learner.target - 0.75) / learner.scale]
    )
    assert ctx["step"] == [1, 2]
    records = evaluate(learner, episodes=2, n_envs=2, max_episode_steps=30)
    assert len(records) == 2 and all(1 <= r.length <= 30 for r in records)


class KnownQ(nn.Module):
    """Both heads Q(s, a) = −‖a − a*(s)‖², a*(s) = 0.8 tanh(s W), in normalized units."""

    def __init__(self, weights: torch.Tensor) -> None:
        super().__init__()
        self.weights = weights

    def best(self, state: torch.Tensor) -> torch.Tensor:
        return 0.8 * torch.tanh(state @ self.weights)

    def forward(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        q = -((action - self.best(state)) ** 2).sum(-1)
        return torch.stack([q, q])


def edp_update_gradient(alpha, seed, weights):
    """One EDP update with the critic replaced by :class:`KnownQ`: the policy's gradient, its
    batch's (a^k, k, condition) and the policy before the update."""
    data, _ = bandit(rows=1024, seed=seed)
    tiny = {**learner_spec("edp").tiny, "alpha": alpha, "seed": seed, "steps": 2}
    tiny["finetune_steps"] = 1  # update 1 pretrains (at α), update 2 fine-tunes
    learner = make_learner("edp", task="boxclose", device="cpu", **tiny)
    learner.normalizer = Normalizer.fit(data)
    learner.create()
    learner.q = learner.q_target = KnownQ(weights)
    learner.update_critic = lambda *args: 0.0
    before = copy.deepcopy(learner.model)
    seen = []
    denoise = learner.denoise

    def recorded(batch):
        dp, xk, eps, k = denoise(batch)
        seen.append((xk.detach(), k, batch["obs"]))
        return dp, xk, eps, k

    learner.denoise = recorded
    learner.train_step(Batches(learner, {"expert": data, "general": data, "dataset": data}))
    gradient = torch.cat([p.grad.flatten() for p in learner.model.parameters()])
    return gradient, seen[0], before


def test_edp_q_guidance_is_the_gradient_of_the_normalised_q_at_the_one_step_a0(outcome):
    """The guidance part of the policy's gradient (α > 0 minus α = 0, same seed and batch) is
    −α / sg(mean |Q|) · ∇_θ mean Q(s, â⁰) with â⁰ the update's own one-step reconstruction: a
    step along it moves â⁰ toward a*(s) of a fixed, known Q."""
    weights = torch.randn(OBS, ACT, generator=torch.Generator().manual_seed(outcome.seed)) / 3
    guided, (xk, k, obs), before = edp_update_gradient(2.5, outcome.seed, weights)
    plain, (xk_plain, _, _), _ = edp_update_gradient(0.0, outcome.seed, weights)
    assert torch.equal(xk, xk_plain)  # the same batch and noise
    a0 = before.forward(xk, k, obs.flatten(1))
    a0 = DDPMSchedule(learner_spec("edp").tiny["diffusion_steps"]).reconstruct(xk, a0, k)
    q = KnownQ(weights)(obs[:, -1], a0[:, 0].clamp(-1.0, 1.0))[0]
    ascent = torch.cat(
        [g.flatten() for g in torch.autograd.grad(q.mean(), list(before.parameters()))]
    )
    expected = -2.5 / q.abs().mean().detach() * ascent
    guidance = guided - plain
    cosine = torch.nn.functional.cosine_similarity(guidance, expected, dim=0)
    outcome.above(cosine, 0.999, "cosine(guidance gradient, −λ ∇θ Q(s, â⁰))")
    outcome.below(abs(guidance.norm() / expected.norm() - 1), 1e-3, "norm ratio − 1")
    outcome.above(-(guidance @ ascent), 0.0, "rise of Q(s, â⁰) along −guidance")


def test_d3rlpy_options_are_a_table_that_round_trips_through_save(tmp_path, tiny_data):
    from lcgym_algos import load_learner

    expert, general = tiny_data
    learner = make_learner(
        "d3rlpy:IQLConfig", device="cpu", batch_size=16, **{"options.expectile": 0.8}
    )
    assert learner.config.options == {"expectile": 0.8}
    learner.fit(expert, general, steps=2, progress=False)
    assert learner.algo.config.expectile == 0.8
    learner.save(tmp_path / "iql")
    assert load_learner(tmp_path / "iql").config.options == {"expectile": 0.8}


def test_prefixed_names_work_by_name_without_joining_the_registered_list():
    from lcgym_algos import available_learners

    before = available_learners()
    assert learner_spec("d3rlpy:TD3Config").family == "offline-RL"
    assert available_learners() == before and "d3rlpy:TD3Config" not in before


# the paper's "Model architectures" tables, DT rows: GPT2 hidden size, layers, attention heads
PAPER_DT = {
    "maze": (512, 6, 8),
    "parking": (512, 6, 8),
    "sweep": (512, 6, 8),
    "boxclose": (512, 6, 8),
    "blockpush": (1024, 6, 8),
    "peginsert": (512, 6, 8),
    "hammer": (128, 2, 4),
    "relocate": (128, 4, 4),
}


@pytest.mark.parametrize("task", sorted(PAPER_DT))
def test_the_task_files_give_dt_the_papers_transformer(task):
    from lcgym_algos import make_config

    width, layers, heads = PAPER_DT[task]
    config = make_config("dt", task=task)
    assert (config.hidden, config.num_layers, config.num_heads) == ((width,), layers, heads)


def test_dt_builds_the_papers_transformer_at_its_width_and_depth(tiny_data):
    expert, general = tiny_data
    learner = make_learner("dt", task="boxclose", device="cpu", batch_size=4, context_size=2)
    learner.fit(expert, general, steps=1, progress=False)
    transformer = learner.modules()["transformer"]
    blocks = [m for m in transformer.modules() if type(m).__name__ == "Block"]
    attention = blocks[0].get_submodule("_attention")
    assert len(blocks) == 6 and attention._num_heads == 8
    assert transformer._action_embed.out_features == 512
