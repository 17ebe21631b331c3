"""BC's policies: the MLP (the former code path, unchanged) and the UNet action-chunk regressor
(BlockPush's): fit, chunk shapes and execution, resume and reload, LC-BC with it, config
errors."""

import numpy as np
import pytest
import torch

from lcgym_algos import evaluate, learner_spec, load_learner, make_learner
from lcgym_algos.bc import ChunkRegressor
from lcgym_algos.data import Normalizer, normalized_batch
from lcgym_algos.dp import ConditionalUnet1D
from lcgym_algos.evaluation import PlanningSession
from lcgym_algos.init import init_weights
from lcgym_algos.nets import mlp
from lcgym_algos.sampling import BatchSampler

TINY_UNET = {
    "policy": "unet",
    "dims": (16, 32),
    "kernel": 3,
    "pred_horizon": 4,
    "lr": 3e-3,
    "batch_size": 64,
}


def tiny(name, **extra):
    overrides = {**learner_spec(name).tiny, **TINY_UNET, **extra}
    return make_learner(name, task="boxclose", device="cpu", log_every=1, **overrides)


def test_the_mlp_policy_is_the_former_code_path(tiny_data):
    """Default BC: the MLP from the seed's generator, its first batch from the same generator,
    L_BC = mean ‖a − π(s)‖² and one Adam step, rebuilt here from the parts."""
    expert, general = tiny_data
    learner = make_learner("bc", task="boxclose", device="cpu", seed=3, hidden=(32, 32))
    assert learner.config.policy == "mlp"
    history = learner.fit(expert, general, steps=1, progress=False)

    generator = torch.Generator().manual_seed(3)
    net = init_weights(mlp(9, (32, 32), 4, "relu"), generator)
    assert sum(p.numel() for p in learner.policy.parameters()) == sum(
        p.numel() for p in net.parameters()
    )
    index = BatchSampler(len(expert), 128, generator).next()
    batch = normalized_batch(expert, Normalizer.fit(general), "cpu", index)
    loss = ((net(batch["obs"]) - batch["action"]) ** 2).sum(dim=-1).mean()
    assert history[0]["loss"] == pytest.approx(float(loss.detach()), rel=1e-6)
    optimizer = torch.optim.Adam(net.parameters(), lr=learner.config.lr)
    loss.backward()
    optimizer.step()
    for (name, value), (_, mine) in zip(
        learner.policy.state_dict().items(), net.state_dict().items(), strict=True
    ):
        assert torch.allclose(value, mine, atol=1e-7), name


def test_blockpush_selects_the_unet_for_the_bc_family_only():
    for name in ("bc", "lc-bc", "lc-bc-reward", "lc-bc-classifier"):
        config = make_learner(name, task="blockpush").config
        assert (config.policy, config.dims) == ("unet", (256, 512, 1024)), name
        assert make_learner(name, task="boxclose").config.policy == "mlp"
    regressor = ChunkRegressor(2, 16, 4, (16, 32), 5)
    unet = ConditionalUnet1D(2, 16, (16, 32), 5)  # DP's network at the same dims
    assert sum(p.numel() for p in regressor.parameters()) == sum(
        p.numel() for p in unet.parameters()
    )


def test_unet_bc_fits_and_predicts_chunks_executed_as_dp(tiny_data):
    expert, general = tiny_data
    learner = tiny("bc", steps=60, action_horizon=2)
    history = learner.fit(expert, general, progress=False)
    losses = [row["bc"] for row in history]
    assert np.mean(losses[-5:]) < 0.5 * np.mean(losses[:5])
    obs = torch.zeros(5, 9)
    chunks = learner.plan(obs[:, None])  # (B, T_o, O) -> (B, T_p, A)
    assert chunks.shape == (5, 4, 4)
    assert torch.equal(learner.act(obs), chunks[:, 0])
    assert learner.predict(expert.obs[:5].numpy()).shape == (5, 4)
    assert learner.predict(expert.obs[0].numpy()).shape == (4,)

    assert isinstance(learner.session(1), PlanningSession)
    calls = []
    plan = learner.plan
    learner.plan = lambda hist: calls.append(len(hist)) or plan(hist)
    (record,) = evaluate(learner, episodes=1, n_envs=1)
    assert sum(calls) == -(-record.length // 2)  # a new chunk every 2 executed actions


def test_unet_bc_resumes_bit_identically_and_reloads(tiny_data, tmp_path):
    expert, general = tiny_data
    straight = tiny("bc", steps=8)
    straight.fit(expert, general, progress=False)
    tiny("bc", steps=8, checkpoint_every=4).fit(
        expert, general, steps=4, checkpoint_dir=tmp_path, progress=False
    )
    resumed = tiny("bc", steps=8, checkpoint_every=4)
    resumed.fit(expert, general, checkpoint_dir=tmp_path, progress=False)
    assert resumed.step == 8
    for param, value in straight.policy.state_dict().items():
        assert torch.equal(value, resumed.policy.state_dict()[param]), param
    loaded = load_learner(resumed.save(tmp_path / "model"))
    assert loaded.config.policy == "unet"
    obs = expert.obs[:5].numpy()
    assert np.array_equal(loaded.predict(obs), resumed.predict(obs))


def test_lc_bc_reward_with_the_unet_critiques_the_first_action(tiny_data):
    expert, general = tiny_data
    learner = tiny("lc-bc-reward", steps=10, lc_weight=1.0)
    history = learner.fit(expert, general, progress=False)
    assert learner.critic is not None
    assert all(np.isfinite(row["lc"]) and np.isfinite(row["loss"]) for row in history)
    seen = {}
    score = learner.critique.loss

    def spy(index, state, action, **kwargs):
        seen.update(state=state, action=action)
        return score(index, state, action, **kwargs)

    learner.critique.loss = spy
    batch = learner.batch_tensors(expert, torch.arange(32))
    batch["index"] = torch.arange(32)
    losses = learner.losses(batch)
    assert batch["obs"].shape == (32, 1, 9) and batch["action"].shape == (32, 4, 4)
    assert torch.equal(seen["state"], batch["obs"][:, -1])
    assert torch.equal(seen["action"], learner.policy(batch["obs"])[:, 0])
    expected = losses["bc"] + learner.config.lc_weight * losses["lc"]
    assert torch.allclose(losses["loss"], expected)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"policy": "rnn"}, r"^policy='rnn': must be one of 'mlp', 'unet'$"),
        ({"pred_horizon": 3}, r"^pred_horizon=3: must be divisible by 2\^1 for a UNet with 2 "),
        ({"action_horizon": 8}, r"^action_horizon=8: must not exceed pred_horizon=4 "),
        ({"kernel": 0}, r"^kernel=0: must be positive$"),
        ({"dims": (16, 0)}, r"^dims=\(16, 0\): sizes must be positive integers$"),
    ],
)
def test_bad_policy_fields_give_one_clear_line(overrides, message):
    with pytest.raises(ValueError, match=message) as error:
        tiny("bc", **overrides)
    assert "\n" not in str(error.value)
