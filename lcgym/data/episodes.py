"""Labelled episodes in memory, and their conversion to and from Minari.

Per-step fields stored in a dataset's ``infos`` (length T+1: index 0 is the reset info, index
t+1 belongs to the transition (s_t, a_t, s_{t+1})):

==================  =========  ===========================================================
key                 dtype      meaning
==================  =========  ===========================================================
critique            str        label text of the transition ("" at reset)
critique_codes      int64[H]   class per classifier head (-1 at reset)
critique_reward     float64    label reward (0 at reset)
expert_action       float32[A] π_E at this observation (so π_E(s_t) = infos[t])
success             bool       the task's success flag after the step
behaviour           int64      index into the dataset's behaviour table (metadata)
is_expert           bool       the episode belongs to the expert dataset D_E
==================  =========  ===========================================================

Tasks whose expert reports label features (e.g. Maze's ``expert_waypoint``) store those too.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

INFO_FIELDS: dict[str, Any] = {
    "critique": str,
    "critique_codes": np.int64,
    "critique_reward": np.float64,
    "expert_action": np.float32,
    "success": np.bool_,
    "behaviour": np.int64,
    "is_expert": np.bool_,
}
"""Info keys of lcgym datasets and their dtypes (same on reset and every step)."""


class MissingLabelsError(ValueError):
    """A dataset lacks the lcgym label fields."""


@dataclass
class Episode:
    """One labelled episode: T transitions, T+1 observations and infos.

    Attributes:
        seed: the env seed of its reset.
        behaviour: index into the behaviour table.
        observations: float64 ``(T+1, obs_dim)``.
        actions: float32 ``(T, act_dim)``.
        rewards: float64 ``(T,)``.
        terminations, truncations: bool ``(T,)``.
        infos: one array (or list of str) of length T+1 per key of :data:`INFO_FIELDS`.
    """

    seed: int
    behaviour: int
    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminations: np.ndarray
    truncations: np.ndarray
    infos: dict[str, Any]

    @property
    def steps(self) -> int:
        return len(self.actions)

    @property
    def success(self) -> bool:
        return bool(np.asarray(self.infos["success"])[-1])

    @property
    def is_expert(self) -> bool:
        return bool(np.asarray(self.infos["is_expert"])[0])

    @property
    def labels(self) -> list[str]:
        """Label text of each transition (length T)."""
        return list(self.infos["critique"][1:])

    @property
    def codes(self) -> np.ndarray:
        """Head codes of each transition, ``(T, n_heads)``."""
        return np.asarray(self.infos["critique_codes"])[1:]


def stack_infos(infos: list[dict[str, Any]]) -> dict[str, Any]:
    """Per-step info dicts → one array per key (strings stay a list).

    :data:`INFO_FIELDS` get their fixed dtypes; any other key (an expert's label features)
    keeps the dtype numpy infers.
    """
    stacked: dict[str, Any] = {}
    for key in infos[0]:
        values = [info[key] for info in infos]
        dtype = INFO_FIELDS.get(key)
        stacked[key] = [str(v) for v in values] if dtype is str else np.asarray(values, dtype=dtype)
    return stacked


def to_minari_buffer(episode: Episode, episode_id: int) -> Any:
    """An :class:`minari.data_collector.EpisodeBuffer` holding the episode."""
    from minari.data_collector import EpisodeBuffer

    return EpisodeBuffer(
        id=episode_id,
        seed=episode.seed,
        observations=episode.observations,
        actions=episode.actions,
        rewards=episode.rewards.tolist(),
        terminations=episode.terminations.tolist(),
        truncations=episode.truncations.tolist(),
        infos=episode.infos,
    )


def _decode_text(values: Any) -> list[str]:
    return [v.decode("utf-8") if isinstance(v, bytes) else str(v) for v in values]


def from_minari_episode(data: Any, dataset_id: str = "dataset", seed: int = -1) -> Episode:
    """Convert a :class:`minari.EpisodeData` of an lcgym dataset back to an :class:`Episode`."""
    infos = data.infos or {}
    missing = [key for key in INFO_FIELDS if key not in infos]
    if missing:
        raise MissingLabelsError(
            f"{dataset_id} has no lcgym label fields (missing infos: {', '.join(missing)}); "
            "build a labelled dataset with `lcgym build <task>`"
        )
    decoded = {
        key: _decode_text(value) if INFO_FIELDS.get(key) is str else np.asarray(value)
        for key, value in infos.items()
        if not isinstance(value, dict)
    }
    for key, dtype in INFO_FIELDS.items():
        if dtype is not str:
            decoded[key] = decoded[key].astype(dtype)
    return Episode(
        seed=int(seed),
        behaviour=int(decoded["behaviour"][0]),
        observations=np.asarray(data.observations, dtype=np.float64),
        actions=np.asarray(data.actions, dtype=np.float32),
        rewards=np.asarray(data.rewards, dtype=np.float64),
        terminations=np.asarray(data.terminations, dtype=bool),
        truncations=np.asarray(data.truncations, dtype=bool),
        infos=decoded,
    )


def load_episodes(dataset: Any) -> list[Episode]:
    """All episodes of a Minari dataset (an id or a loaded :class:`minari.MinariDataset`)."""
    import minari

    if isinstance(dataset, str):
        dataset = minari.load_dataset(dataset)
    dataset_id = dataset.spec.dataset_id
    indices = list(dataset.episode_indices)
    seeds = [m.get("seed", -1) for m in dataset.storage.get_episode_metadata(indices)]
    episodes = dataset.iterate_episodes(indices)
    return [
        from_minari_episode(ep, dataset_id, seed) for ep, seed in zip(episodes, seeds, strict=True)
    ]


def to_arrays(dataset: Any) -> dict[str, Any]:
    """Aligned per-transition arrays of a dataset (id, :class:`minari.MinariDataset` or a list
    of :class:`Episode`), N = Σ_episodes T:

    ``observations`` (N, O) s_t, ``next_observations`` (N, O) s_{t+1}, ``actions`` (N, A) a_t,
    ``rewards`` (N,) the label reward of (s_t, a_t) (``critique_reward`` of infos[t + 1]),
    ``env_rewards`` (N,), ``terminals`` / ``timeouts`` (N,) bool (a step can be both
    terminated and truncated: ``timeouts`` is truncated and not terminated), ``labels`` (N,)
    label text (str), ``codes`` (N, H), ``episode`` (N,) episode index, ``is_expert`` (N,).

    Minari stores T+1 observations per episode; converters that pair ``observations[t + 1]``
    with ``actions[t]`` misalign every transition by one step — these arrays do not.
    """
    episodes = dataset if isinstance(dataset, list) else load_episodes(dataset)
    if not episodes:
        raise ValueError("no episodes")

    def cat(parts: list[np.ndarray]) -> np.ndarray:
        return np.concatenate(parts) if parts else np.zeros(0)

    terminals = cat([np.asarray(e.terminations, dtype=bool) for e in episodes])
    truncations = cat([np.asarray(e.truncations, dtype=bool) for e in episodes])
    return {
        "observations": cat([e.observations[:-1] for e in episodes]),
        "next_observations": cat([e.observations[1:] for e in episodes]),
        "actions": cat([e.actions for e in episodes]),
        "rewards": cat([np.asarray(e.infos["critique_reward"])[1:] for e in episodes]),
        "env_rewards": cat([e.rewards for e in episodes]),
        "terminals": terminals,
        "timeouts": truncations & ~terminals,
        "labels": np.array([text for e in episodes for text in e.labels], dtype=object),
        "codes": cat([e.codes for e in episodes]),
        "episode": cat([np.full(e.steps, i, dtype=np.int64) for i, e in enumerate(episodes)]),
        "is_expert": cat([np.full(e.steps, e.is_expert) for e in episodes]),
    }
