"""The d3rlpy adapter: an lcgym dataset round-trips into ``d3rlpy.dataset.MDPDataset``."""

import numpy as np
import pytest

from lcgym.data import to_arrays
from lcgym.data.verify import read_episodes
from lcgym_algos.d3rlpy_adapter import mdp_arrays, to_mdp_dataset


@pytest.fixture
def episodes(tiny_root):
    return read_episodes("lcgym/boxclose/general-v2", tiny_root)[1]


def test_episodes_counts_rewards_and_terminals_survive_the_conversion(episodes):
    pytest.importorskip("d3rlpy")
    dataset = to_mdp_dataset(episodes)
    assert len(dataset.episodes) == len(episodes)
    for ours, theirs in zip(episodes, dataset.episodes, strict=True):
        np.testing.assert_allclose(theirs.observations, ours.observations[:-1], rtol=1e-6)
        np.testing.assert_allclose(theirs.actions, ours.actions, rtol=1e-6)
        labels = np.asarray(ours.infos["critique_reward"])[1:]
        np.testing.assert_allclose(theirs.rewards[:, 0], labels, rtol=1e-6)
        assert theirs.terminated == bool(ours.terminations[-1])
    timed_out = sum(not e.terminations[-1] for e in episodes)
    assert dataset.transition_count == sum(e.steps for e in episodes) - timed_out
    env = to_mdp_dataset(episodes, reward="env")
    np.testing.assert_allclose(env.episodes[0].rewards[:, 0], episodes[0].rewards, rtol=1e-6)


def test_an_episode_cut_without_an_end_flag_still_ends(episodes):
    arrays = to_arrays(episodes)
    last = len(episodes[0].actions) - 1  # first episode's last row: clear both flags
    arrays["terminals"][last] = arrays["timeouts"][last] = False
    mdp = mdp_arrays(arrays)
    assert mdp["timeouts"][last] == 1.0 and mdp["terminals"][last] == 0.0
    assert (mdp["terminals"] + mdp["timeouts"] > 0).sum() == len(episodes)
    with pytest.raises(ValueError, match="reward must be one of"):
        mdp_arrays(arrays, reward="nope")
