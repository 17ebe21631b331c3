"""The critique loss: zero at the expert, positive and corrective otherwise, stop-gradient."""

import pytest
import torch

from lcgym_algos.critics import RewardConfig, make_critic
from lcgym_algos.critique import CritiqueTerm, critique_loss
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
