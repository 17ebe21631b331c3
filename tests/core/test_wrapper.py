import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import lcgym
from lcgym.core.wrapper import LanguageLabelWrapper

ENV_IDS = ["lcgym/Sweep-v0", "lcgym/BoxClose-v0", "lcgym/Maze-v0", "lcgym/Parking-v0"]
INFO_TYPES = {
    "critique": str,
    "critique_codes": np.ndarray,
    "critique_reward": float,
    "expert_action": np.ndarray,
}


def rollout(env_id, seed, steps=6, policy="expert", **kwargs):
    env = gym.make(env_id, **kwargs)
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    trace = [(obs, info)]
    for _ in range(steps):
        action = info["expert_action"] if policy == "expert" else env.action_space.sample()
        obs, _, terminated, truncated, info = env.step(action)
        trace.append((obs, info))
        if terminated or truncated:
            break
    env.close()
    return trace


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_check_env_passes(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    check_env(env, skip_render_check=True)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_make_returns_the_labelled_env(env_id):
    env = gym.make(env_id)
    assert isinstance(env.unwrapped, gym.Env)
    wrapper = env
    while not isinstance(wrapper, LanguageLabelWrapper):
        wrapper = wrapper.env
    assert env.spec.entry_point == "lcgym.core.wrapper:make_labelled_env"
    assert env.spec.max_episode_steps == lcgym.get_task(env_id).horizon


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_same_info_keys_and_dtypes_on_reset_and_every_step(env_id):
    trace = rollout(env_id, seed=3, policy="random")
    reference = trace[0][1]
    for _, info in trace:
        assert set(info) == set(reference)
        for key, kind in INFO_TYPES.items():
            assert isinstance(info[key], kind)
            if isinstance(info[key], np.ndarray):
                assert info[key].dtype == reference[key].dtype
                assert info[key].shape == reference[key].shape
    assert reference["critique"] == ""
    assert np.all(reference["critique_codes"] == -1)
    assert all(info["critique"] for _, info in trace[1:])


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_same_seed_same_observations_and_labels(env_id):
    a, b = rollout(env_id, seed=11, policy="random"), rollout(env_id, seed=11, policy="random")
    for (obs_a, info_a), (obs_b, info_b) in zip(a, b, strict=True):
        np.testing.assert_array_equal(obs_a, obs_b)
        assert info_a["critique"] == info_b["critique"]
        np.testing.assert_array_equal(info_a["critique_codes"], info_b["critique_codes"])


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_different_seeds_differ(env_id):
    a, b = rollout(env_id, seed=1), rollout(env_id, seed=2)
    assert not np.allclose(a[0][0], b[0][0])
    assert [i["critique"] for _, i in a] != [i["critique"] for _, i in b]


def test_wrong_action_shape_and_nan_give_clear_errors():
    env = gym.make("lcgym/BoxClose-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"BoxClose expects an action of shape \(4,\)"):
        env.step(np.zeros(3, dtype=np.float32))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([0.0, 0.6, np.nan, 0.0], dtype=np.float32))


def test_components_subset_and_callbacks():
    seen = []
    trace = rollout(
        "lcgym/BoxClose-v0",
        seed=0,
        components="A",
        callbacks=[lambda critique, info: seen.append(critique)],
    )
    for _, info in trace[1:]:
        assert info["critique"].startswith("The action is")
        assert "lid" not in info["critique"]
    assert len(seen) == len(trace) - 1
    assert seen[0].text == trace[1][1]["critique"]


def test_language_stream_is_independent_of_the_simulator():
    plain = rollout("lcgym/Sweep-v0", seed=5)
    verbose = rollout("lcgym/Sweep-v0", seed=5, verbose=True)
    for (obs_a, info_a), (obs_b, info_b) in zip(plain, verbose, strict=True):
        np.testing.assert_array_equal(obs_a, obs_b)
        np.testing.assert_array_equal(info_a["critique_codes"], info_b["critique_codes"])
    assert plain[1][1]["critique"] != verbose[1][1]["critique"]
