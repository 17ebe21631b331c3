"""lcgym datasets as ``d3rlpy.dataset.MDPDataset`` (optional extra ``lcgym[d3rlpy]``).

``to_mdp_dataset`` builds the dataset from :func:`lcgym.data.to_arrays` (aligned s_t, a_t,
r_t): rewards are the label rewards (``critique_reward``, the conversion of Cao et al. the
paper follows) or the env's, ``terminals`` the env's terminations and ``timeouts`` its
truncations that are not terminations. d3rlpy splits episodes at ``terminals | timeouts``; an
lcgym episode that ends with neither (a recipe's step budget cut it) gets a timeout on its last
step, so d3rlpy never joins two episodes. d3rlpy drops the last step of a timed-out episode
(it has no stored next observation), so its ``transition_count`` is N minus the number of
timed-out episodes.

Use ``d3rlpy.datasets.get_minari`` on lcgym datasets at your peril: it stacks each episode's
T + 1 observations against its T actions, so its rows drift by one step per episode.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from lcgym.utils import require

REWARDS = ("label", "env")
"""``label``: the label reward of each transition; ``env``: the env's reward."""


def episode_ends(episode: np.ndarray) -> np.ndarray:
    """Bool (N,): the last row of each episode in ``episode`` ids (N,)."""
    ends = np.zeros(len(episode), dtype=bool)
    ends[:-1] = episode[1:] != episode[:-1]
    ends[-1] = True
    return ends


def mdp_arrays(arrays: dict[str, Any], reward: str = "label") -> dict[str, np.ndarray]:
    """The five arrays of an ``MDPDataset`` from :func:`lcgym.data.to_arrays` output."""
    if reward not in REWARDS:
        raise ValueError(f"reward must be one of {', '.join(REWARDS)}, got {reward!r}")
    terminals = np.asarray(arrays["terminals"], dtype=bool)
    timeouts = np.asarray(arrays["timeouts"], dtype=bool)
    cut = episode_ends(np.asarray(arrays["episode"])) & ~terminals & ~timeouts
    rewards = arrays["rewards"] if reward == "label" else arrays["env_rewards"]
    return {
        "observations": np.asarray(arrays["observations"], dtype=np.float32),
        "actions": np.asarray(arrays["actions"], dtype=np.float32),
        "rewards": np.asarray(rewards, dtype=np.float32),
        "terminals": terminals.astype(np.float32),
        "timeouts": (timeouts | cut).astype(np.float32),
    }


def to_mdp_dataset(dataset: Any, reward: str = "label") -> Any:
    """A ``d3rlpy.dataset.MDPDataset`` of an lcgym dataset (id, Minari dataset or episodes)."""
    require("d3rlpy", "lcgym[d3rlpy]")
    from d3rlpy.dataset import MDPDataset

    from lcgym.data import to_arrays

    return MDPDataset(**mdp_arrays(to_arrays(dataset), reward))
