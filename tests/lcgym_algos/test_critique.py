"""The critique loss: zero at the expert, positive and corrective otherwise, stop-gradient."""

import pytest
import torch

from lcgym_algos.critics import RewardConfig, make_critic
from lcgym_algos.critique import CritiqueTerm, critique_gaps, critique_loss
from lcgym_algos.data import Normalizer
from lcgym_algos.dp import DDPMSchedule


@pytest.fixture(scope="module")
def reward_critic(tiny_data):
    _, general = tiny_data
    generator = torch.Generator().manual_seed(0)
    normalizer = Normalizer.fit(general)
    critic = make_critic(
        RewardConfig(hidden=(64, 64), steps=300, lr=1e-3), "boxclose", [], generator
    )
    critic.fit(general, normalizer, generator, progress=False)
    return critic, normalizer


def test_zero_at_the_expert_action(reward_critic, tiny_data):
    critic, normalizer = reward_critic
    expert, _ = tiny_data
    term = CritiqueTerm(critic, expert, normalizer)
    index = torch.arange(len(expert))
    obs, action = normalizer.obs(expert.obs), normalizer.action(expert.action)
    loss = critique_loss(term.policy_loss(index, obs, action), term.expert_loss(index))
    assert float(loss) == pytest.approx(0.0, abs=1e-6)


def test_positive_and_gradient_lowers_the_critic_loss(reward_critic, tiny_data):
    critic, normalizer = reward_critic
    expert, _ = tiny_data
    term = CritiqueTerm(critic, expert, normalizer)
    index = torch.arange(len(expert))
    obs = normalizer.obs(expert.obs)
    action = (normalizer.action(expert.action) + 0.8).clamp(-1, 1).requires_grad_(True)
    policy = term.policy_loss(index, obs, action)
    loss = critique_loss(policy, term.expert_loss(index))
    assert float(loss) > 0
    loss.backward()
    assert action.grad is not None and action.grad.abs().sum() > 0
    with torch.no_grad():
        moved = action - 0.05 * action.grad / action.grad.norm()
        assert term.policy_loss(index, obs, moved).mean() < policy.mean()


def test_stop_gradient_on_the_expert_term():
    policy = torch.tensor([2.0, 3.0], requires_grad=True)
    expert = torch.tensor([1.0, 1.0], requires_grad=True)
    loss = critique_loss(policy, expert)
    loss.backward()
    assert float(loss) == pytest.approx(1.5)
    assert expert.grad is None
    torch.testing.assert_close(policy.grad, torch.tensor([0.5, 0.5]))
    # hinge: no loss (and no gradient) when the policy already beats the expert
    below = torch.tensor([0.5], requires_grad=True)
    clipped = critique_loss(below, torch.tensor([1.0]))
    clipped.backward()
    assert float(clipped) == 0.0 and float(below.grad) == 0.0


def test_weighted_hinge_uses_omega_on_both_terms():
    policy, expert, weight = (
        torch.tensor([2.0, 1.0]),
        torch.tensor([1.0, 1.0]),
        torch.tensor([3.0, 1.0]),
    )
    assert float(critique_loss(policy, expert, weight)) == pytest.approx((6 + 1) / 2 - (3 + 1) / 2)


def test_cached_and_recomputed_expert_loss_agree(reward_critic, tiny_data):
    critic, normalizer = reward_critic
    expert, _ = tiny_data
    cached = CritiqueTerm(critic, expert, normalizer, recompute=False)
    fresh = CritiqueTerm(critic, expert, normalizer, recompute=True)
    index = torch.tensor([0, 3, 5, 1])
    torch.testing.assert_close(cached.expert_loss(index), fresh.expert_loss(index))


def test_omega_and_one_step_reconstruction():
    schedule = DDPMSchedule(50)
    k = torch.tensor([0, 10, 49])
    ab = schedule.alphas_cumprod[k]
    torch.testing.assert_close(schedule.omega(k), ab / (1 - ab))
    assert torch.all(schedule.alphas_cumprod[1:] < schedule.alphas_cumprod[:-1])
    generator = torch.Generator().manual_seed(0)
    x0 = torch.rand((3, 4, 2), generator=generator) * 2 - 1
    noise = torch.randn((3, 4, 2), generator=generator)
    xk = schedule.add_noise(x0, noise, k)
    torch.testing.assert_close(schedule.reconstruct(xk, noise, k), x0, atol=1e-4, rtol=1e-4)


@pytest.mark.parametrize(("dims", "horizon"), [((16, 32), 2), ((16, 32, 64), 4), ((8, 16, 32), 8)])
def test_unet_predicts_noise_of_the_input_shape(dims, horizon):
    from lcgym_algos.dp import ConditionalUnet1D

    net = ConditionalUnet1D(act_dim=3, cond_dim=5, dims=dims, groups=8)
    x = torch.zeros(4, horizon, 3)
    out = net(x, torch.tensor([0, 1, 2, 3]), torch.zeros(4, 5))
    assert out.shape == x.shape


def _old_critique_loss(policy, expert, weight=None):
    """The single-hinge loss before per-micro-batch hinges (kept here as the reference)."""
    if weight is None:
        weight = torch.ones_like(policy)
    gap = (weight * policy).mean() - (weight * expert).detach().mean()
    return torch.clamp(gap, min=0.0)


@pytest.mark.parametrize("weighted", [False, True])
def test_one_group_is_bit_identical_to_the_single_hinge(weighted):
    generator = torch.Generator().manual_seed(3)
    for _ in range(20):
        policy = (torch.rand(16, generator=generator) * 3).requires_grad_(True)
        expert = torch.rand(16, generator=generator) * 3
        weight = torch.rand(16, generator=generator) * 5 if weighted else None
        new = critique_loss(policy, expert, weight, group=16)
        (g_new,) = torch.autograd.grad(new, policy)
        old = _old_critique_loss(policy, expert, weight)
        (g_old,) = torch.autograd.grad(old, policy)
        assert torch.equal(new, old) and torch.equal(g_new, g_old)
        assert torch.equal(critique_loss(policy, expert, weight, group=0), old)


def test_hinge_per_micro_batch_is_the_mean_of_the_group_hinges():
    policy = torch.tensor([3.0, 3.0, 0.0, 0.0], requires_grad=True)
    expert = torch.tensor([1.0, 1.0, 2.0, 2.0])
    # groups of 2: [3 − 1]_+ = 2 and [0 − 2]_+ = 0 → 1; one hinge over 4: [1.5 − 1.5]_+ = 0
    grouped = critique_loss(policy, expert, group=2)
    assert float(grouped) == pytest.approx(1.0)
    assert float(critique_loss(policy, expert, group=0)) == 0.0
    grouped.backward()
    torch.testing.assert_close(policy.grad, torch.tensor([0.25, 0.25, 0.0, 0.0]))
    # a short last group is its own micro-batch
    short = critique_loss(torch.tensor([2.0, 2.0, 5.0]), torch.tensor([1.0, 1.0, 1.0]), group=2)
    assert float(short) == pytest.approx((1.0 + 4.0) / 2)


def test_micro_batch_subset_scores_only_its_rows_and_is_unbiased(reward_critic, tiny_data):
    critic, normalizer = reward_critic
    expert, _ = tiny_data
    term = CritiqueTerm(critic, expert, normalizer)
    index = torch.randperm(len(expert), generator=torch.Generator().manual_seed(0))[:32]
    obs = normalizer.obs(expert.obs[index])
    action = (normalizer.action(expert.action[index]) + 0.3).clamp(-1, 1)
    weight = torch.rand(32, generator=torch.Generator().manual_seed(1)) + 0.5
    seen = []
    original = critic.loss
    critic.loss = lambda o, a, t: seen.append(len(o)) or original(o, a, t)
    try:
        part = term.loss(index, obs, action, weight, group=8, microbatches=2)
    finally:
        del critic.loss
    assert seen == [16]
    expected = critique_loss(
        term.policy_loss(index[:16], obs[:16], action[:16]),
        term.expert_loss(index[:16]),
        weight[:16],
        group=8,
    )
    assert torch.equal(part, expected)
    # m = 1 averaged over which group comes first (a uniformly drawn group) = all 4 groups
    full = term.loss(index, obs, action, weight, group=8)
    assert float(full) > 0
    singles = []
    for g in range(4):
        roll = torch.roll(torch.arange(32), -8 * g)
        singles.append(
            term.loss(index[roll], obs[roll], action[roll], weight[roll], group=8, microbatches=1)
        )
    torch.testing.assert_close(torch.stack(singles).mean(), full)
    assert torch.equal(term.loss(index, obs, action, weight, group=8, microbatches=9), full)


def test_lc_bc_at_batch_16_keeps_the_papers_loss_bit_for_bit(tiny_data):
    from lcgym_algos import make_learner
    from lcgym_algos.loop import Batches
    from lcgym_algos.registry import learner_spec

    expert, general = tiny_data
    learner = make_learner(
        "lc-bc",
        task="boxclose",
        device="cpu",
        **{**learner_spec("lc-bc").tiny, "lc_weight": 10.0, "batch_size": 16},
    )
    learner.fit(expert, general, steps=1, progress=False)
    assert learner.config.lc_group == 16 and learner.config.lc_microbatches == 0
    batches = Batches(learner, {"expert": expert})
    active = 0
    for _ in range(3):
        batch = batches.expert()
        losses = learner.losses(batch)
        new = torch.autograd.grad(losses["loss"], list(learner.policy.parameters()))
        predicted = learner.policy(batch["obs"])
        bc = ((predicted - batch["action"]) ** 2).sum(dim=-1).mean()
        old_lc = _old_critique_loss(
            learner.critique.policy_loss(batch["index"], batch["obs"], predicted),
            learner.critique.expert_loss(batch["index"]),
        )
        old = bc + learner.config.lc_weight * old_lc
        reference = torch.autograd.grad(old, list(learner.policy.parameters()))
        assert torch.equal(losses["loss"], old) and torch.equal(losses["lc"], old_lc)
        assert all(torch.equal(a, b) for a, b in zip(new, reference, strict=True))
        active += float(old_lc) > 0
    assert active  # the hinge was open, so the L_LC gradient was compared too


def test_lc_dp_passes_omega_group_and_micro_batches(tiny_data, monkeypatch):
    from lcgym_algos import make_learner
    from lcgym_algos.loop import Batches
    from lcgym_algos.registry import learner_spec

    expert, general = tiny_data
    learner = make_learner(
        "lc-dp-reward",
        task="boxclose",
        device="cpu",
        **{**learner_spec("lc-dp-reward").tiny, "lc_microbatches": 2},
    )
    learner.fit(expert, general, steps=1, progress=False)
    calls = []
    original = learner.critique.loss

    def spy(index, obs, action, weight=None, group=0, microbatches=0):
        calls.append((len(index), weight is not None, group, microbatches))
        return original(index, obs, action, weight, group, microbatches)

    monkeypatch.setattr(learner.critique, "loss", spy)
    losses = learner.losses(Batches(learner, {"expert": expert}).expert())
    assert calls == [(min(64, len(expert)), True, 16, 2)] and torch.isfinite(losses["lc"])


def test_hinge_activity_is_the_share_of_groups_with_a_positive_gap(reward_critic, tiny_data):
    gaps = critique_gaps(
        torch.tensor([3.0, 3.0, 0.0, 0.0]), torch.tensor([1.0, 1.0, 2.0, 2.0]), group=2
    )
    torch.testing.assert_close(gaps, torch.tensor([2.0, -2.0]))
    expert, _ = tiny_data
    critic, normalizer = reward_critic
    term = CritiqueTerm(critic, expert, normalizer)
    index = torch.arange(32)
    obs = normalizer.obs(expert.obs[index])
    exact = normalizer.action(expert.action[index])
    term.loss(index, obs, exact, group=8)
    assert float(term.active) == 0.0  # the expert's own actions: every gap is 0
    term.loss(index, obs, exact + 0.5, group=8)
    assert 0.0 < float(term.active) <= 1.0
