"""lcgym datasets as tensors, and the normalizer that travels with every model.

Shapes at the interface (N transitions of a task with obs dim O, action dim A, H heads):

=============  ===========  ==================================================
field          shape        meaning
=============  ===========  ==================================================
obs            (N, O)       s_t
action         (N, A)       a_t
next_obs       (N, O)       s_{t+1}
labels         list[N]      label text l_t of (s_t, a_t)
codes          (N, H)       classifier-head classes of l_t (int64)
label_reward   (N,)         reward r_t of the label l_t (the critique's scalar, not the env's)
terminals      (N,)         s_{t+1} is terminal (the episode's termination flag, bool)
timeouts       (N,)         the episode was cut after this step (truncation flag, bool)
is_expert      (N,)         transition of D_E (bool)
episode        (N,)         episode index in its dataset (int64)
=============  ===========  ==================================================
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from lcgym.core.task import Task, get_task
from lcgym.data.episodes import Episode


@dataclass
class TransitionData:
    """All transitions of a labelled dataset, as tensors (see module docstring)."""

    task: str
    obs: torch.Tensor
    action: torch.Tensor
    next_obs: torch.Tensor
    labels: list[str]
    codes: torch.Tensor
    label_reward: torch.Tensor
    terminals: torch.Tensor
    timeouts: torch.Tensor
    is_expert: torch.Tensor
    episode: torch.Tensor

    def __len__(self) -> int:
        return len(self.obs)

    @property
    def obs_dim(self) -> int:
        return self.obs.shape[1]

    @property
    def act_dim(self) -> int:
        return self.action.shape[1]

    @classmethod
    def from_episodes(cls, task: str | Task, episodes: Sequence[Episode]) -> TransitionData:
        """Flatten episodes into transitions (label of (s_t, a_t) is infos[t + 1])."""
        spec = get_task(task)
        if not episodes:
            raise ValueError(f"no episodes given for task {spec.name!r}")
        obs = np.concatenate([ep.observations[:-1] for ep in episodes])
        if obs.shape[1] != spec.obs_dim:
            raise ValueError(
                f"dataset observations have {obs.shape[1]} dims but task {spec.name!r} "
                f"has {spec.obs_dim}; is this a dataset of another task?"
            )
        action = np.concatenate([ep.actions for ep in episodes])
        if action.shape[1] != spec.act_dim:
            raise ValueError(
                f"dataset actions have {action.shape[1]} dims but task {spec.name!r} "
                f"has {spec.act_dim}"
            )
        data = cls(
            task=spec.name,
            obs=torch.as_tensor(obs, dtype=torch.float32),
            action=torch.as_tensor(action, dtype=torch.float32),
            next_obs=torch.as_tensor(
                np.concatenate([ep.observations[1:] for ep in episodes]), dtype=torch.float32
            ),
            labels=[text for ep in episodes for text in ep.labels],
            codes=torch.as_tensor(np.concatenate([ep.codes for ep in episodes]), dtype=torch.int64),
            label_reward=torch.as_tensor(
                np.concatenate([ep.infos["critique_reward"][1:] for ep in episodes]),
                dtype=torch.float32,
            ),
            terminals=torch.as_tensor(np.concatenate([ep.terminations for ep in episodes])),
            timeouts=torch.as_tensor(np.concatenate([ep.truncations for ep in episodes])),
            is_expert=torch.as_tensor(
                np.concatenate([np.full(ep.steps, ep.is_expert) for ep in episodes])
            ),
            episode=torch.as_tensor(
                np.concatenate([np.full(ep.steps, i) for i, ep in enumerate(episodes)])
            ),
        )
        data.check_finite()
        return data

    def check_finite(self) -> None:
        """Raise if any observation, action or label reward is NaN/inf (names the field and row)."""
        for name in ("obs", "action", "next_obs", "label_reward"):
            values = getattr(self, name)
            bad = ~torch.isfinite(values.reshape(len(values), -1)).all(dim=1)
            if bad.any():
                row = int(torch.nonzero(bad)[0])
                raise ValueError(f"{self.task} data: NaN or inf in {name!r} at transition {row}")

    def subset(self, mask: torch.Tensor) -> TransitionData:
        """The transitions where ``mask`` is True."""
        index = torch.nonzero(mask).squeeze(1)
        fields = {
            f.name: getattr(self, f.name)[index]
            for f in dataclasses.fields(self)
            if f.name not in ("task", "labels")
        }
        return TransitionData(
            task=self.task, labels=[self.labels[i] for i in index.tolist()], **fields
        )


def episode_fraction(data: TransitionData, fraction: float, seed: int) -> TransitionData:
    """Whole episodes of ``data``: ``round(fraction · E)`` of its E episodes (at least one),
    the first of a ``torch.randperm`` seeded with ``seed``; all of it at ``fraction`` 1."""
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"the expert fraction must be in (0, 1], got {fraction}")
    episodes = data.episode.unique()
    count = max(1, round(fraction * len(episodes)))
    if count >= len(episodes):
        return data
    order = torch.randperm(len(episodes), generator=torch.Generator().manual_seed(seed))
    return data.subset(torch.isin(data.episode, episodes[order[:count]]))


def load_task_data(
    task: str | Task,
    kind: str = "general",
    root: str | Path | None = None,
    dataset_id: str | None = None,
) -> TransitionData:
    """Load ``lcgym/<task>/<kind>-vN`` (the task's current dataset version) into tensors;
    ``dataset_id``: another dataset of the task instead (e.g. a pseudo-expert partition)."""
    from lcgym.data.collection import datasets_root
    from lcgym.data.verify import read_episodes

    spec = get_task(task)
    dataset_id = dataset_id or spec.dataset_id(kind)
    base = datasets_root(root)
    if not (base / dataset_id).exists():
        raise FileNotFoundError(
            f"{dataset_id} not found under {base}; build it with `lcgym build {spec.name}`"
        )
    _, episodes, _ = read_episodes(dataset_id, base)  # verified against its build checksum
    return TransitionData.from_episodes(spec, episodes)


RL_FIELDS = ("next_obs", "label_reward", "terminals", "timeouts")
"""Per-transition fields an offline-RL batch carries besides obs and action."""


def normalized_batch(
    data: TransitionData,
    normalizer: Normalizer,
    device: torch.device | str,
    obs_rows: torch.Tensor,
    action_rows: torch.Tensor | None = None,
    fields: Sequence[str] = (),
) -> dict[str, torch.Tensor]:
    """The one place batches are gathered, moved to ``device`` and normalized.

    ``obs`` and ``action`` of rows ``obs_rows`` (and ``action_rows``, default the same; 2-D
    rows give sequences), normalized; each of ``fields`` (:data:`RL_FIELDS`) of ``obs_rows``,
    with ``next_obs`` normalized like ``obs``. Raises ``FloatingPointError`` on NaN or inf.
    """
    action_rows = obs_rows if action_rows is None else action_rows
    batch = {
        "obs": normalizer.obs(data.obs[obs_rows].to(device)),
        "action": normalizer.action(data.action[action_rows].to(device)),
    }
    for name in fields:
        value = getattr(data, name)[obs_rows].to(device)
        batch[name] = normalizer.obs(value) if name == "next_obs" else value
    for name, tensor in batch.items():
        if tensor.is_floating_point() and not torch.isfinite(tensor).all():
            raise FloatingPointError(f"NaN or inf in a training batch ({name!r})")
    return batch


class Normalizer(nn.Module):
    """Observation z-scoring and action scaling to [-1, 1]; saved with every model.

    Observations: (s − mean) / std with std floored at 1e-6. Actions: 2 (a − low)/(high − low) − 1
    with the task's action box, so normalized actions of every learner live in [-1, 1].
    """

    def __init__(self, obs_dim: int, act_dim: int) -> None:
        super().__init__()
        self.register_buffer("obs_mean", torch.zeros(obs_dim))
        self.register_buffer("obs_std", torch.ones(obs_dim))
        self.register_buffer("act_low", -torch.ones(act_dim))
        self.register_buffer("act_high", torch.ones(act_dim))

    @classmethod
    def fit(cls, data: TransitionData) -> Normalizer:
        """Observation statistics of ``data`` and its task's action box."""
        spec = get_task(data.task)
        normalizer = cls(data.obs_dim, data.act_dim)
        normalizer.obs_mean.copy_(data.obs.mean(dim=0))
        normalizer.obs_std.copy_(data.obs.std(dim=0).clamp_min(1e-6))
        space = spec.action_space  # the task's bounds: no simulator needs to be built
        normalizer.act_low.copy_(torch.as_tensor(space.low, dtype=torch.float32))
        normalizer.act_high.copy_(torch.as_tensor(space.high, dtype=torch.float32))
        return normalizer

    def obs(self, obs: torch.Tensor) -> torch.Tensor:
        return (obs - self.obs_mean) / self.obs_std

    def action(self, action: torch.Tensor) -> torch.Tensor:
        return 2.0 * (action - self.act_low) / (self.act_high - self.act_low) - 1.0

    def unaction(self, action: torch.Tensor) -> torch.Tensor:
        return (action + 1.0) * 0.5 * (self.act_high - self.act_low) + self.act_low
