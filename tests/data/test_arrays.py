"""``to_arrays``: aligned transitions for third-party libraries."""

import gymnasium as gym
import numpy as np

import lcgym  # noqa: F401
from lcgym.data import build, to_arrays
from lcgym.data.verify import read_episodes
from tests.data.test_collect import GENERAL_ID, tiny


def test_arrays_are_aligned_transitions_that_replay_in_the_env(tmp_path):
    build(tiny(), root=tmp_path, progress=False)
    _, episodes, _ = read_episodes(GENERAL_ID, tmp_path)
    arrays = to_arrays(episodes)
    n = sum(e.steps for e in episodes)
    assert {len(v) for v in arrays.values()} == {n}
    first = episodes[0]
    env = gym.make("lcgym/BoxClose-v0")
    obs, _ = env.reset(seed=first.seed)
    np.testing.assert_allclose(arrays["observations"][0], obs)
    for t in range(3):  # s_t, a_t → s_{t+1} and the label of (s_t, a_t)
        obs, _, _, _, info = env.step(arrays["actions"][t])
        np.testing.assert_allclose(arrays["next_observations"][t], obs)
        assert arrays["labels"][t] == info["critique"]
        assert arrays["rewards"][t] == info["critique_reward"]
    ends = [*np.flatnonzero(np.diff(arrays["episode"])).tolist(), n - 1]
    done = arrays["terminals"] | arrays["timeouts"]
    assert done[ends].all() and done.sum() == len(episodes)  # one end per episode, at its end
    assert not (arrays["terminals"] & arrays["timeouts"]).any()
