"""Task specification, the expert and labeler protocols, and the task registry.

A task bundles what the paper's Appendix "Environment and tasks details" states per task:
the base simulator env with its compact observation and action semantics, the horizon,
success, the expert π_E, and the label generator μ_g (a :class:`Labeler` + its
:class:`~lcgym.core.critique.LabelSchema`). Adding a task = one module in ``lcgym.tasks``
that builds a :class:`Task` and calls :func:`register_task`.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from lcgym.core.critique import Critique, LabelSchema


class Expert(Protocol):
    """π_E: maps the (unwrapped) base env's current state to the expert action.

    Optional methods the wrapper calls when present:

    * ``reset(env, seed)`` at every episode start (stateful experts, e.g. waypoint planners);
    * ``label_features(env) -> dict[str, np.ndarray]``: expert quantities the labeler needs
      (e.g. the current waypoint); they are added to ``info`` on reset and every step with
      fixed keys and shapes, so datasets store them and stored data can be relabelled.
    """

    def __call__(self, env: gym.Env) -> np.ndarray: ...


class Labeler(Protocol):
    """μ_g without the text: judges one transition into a structured :class:`Critique`.

    ``label`` receives s_t, a_t, s_{t+1}, the step info (base env info + the expert's label
    features at s_{t+1}), the expert action computed at s_t and the one computed at s_{t+1}
    (label-rules §1.1). State that must persist within an episode (e.g. an object's position at
    reset) is captured in ``reset``.
    """

    schema: LabelSchema

    def reset(self, obs: np.ndarray, info: dict[str, Any]) -> None: ...

    def label(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        next_obs: np.ndarray,
        info: dict[str, Any],
        expert_action: np.ndarray,
        next_expert_action: np.ndarray,
    ) -> Critique: ...


@dataclass(frozen=True)
class Task:
    """Everything lcgym knows about one task.

    Attributes:
        name: registry key, lower case (``"boxclose"``); also the dataset namespace.
        title: CamelCase name used in the env id (``"BoxClose"``).
        description: one paragraph for docs and dataset metadata.
        make_base_env: factory of the base env (compact observation, action semantics,
            success termination); keyword arguments are forwarded from ``gymnasium.make``.
        make_expert: factory of the expert π_E.
        make_labeler: factory of the labeler μ_g.
        schema: the label schema (stages, pools, guidance slots, heads, reward).
        horizon: episode length limit (TimeLimit).
        observation_names: one name per observation dimension.
        action_names: one name per action dimension.
        requirements: pip requirement strings stored in dataset metadata.
    """

    name: str
    title: str
    description: str
    make_base_env: Callable[..., gym.Env]
    make_expert: Callable[[], Expert]
    make_labeler: Callable[[], Labeler]
    schema: LabelSchema
    horizon: int
    observation_names: tuple[str, ...]
    action_names: tuple[str, ...]
    requirements: tuple[str, ...] = ()

    @property
    def env_id(self) -> str:
        return f"lcgym/{self.title}-v0"

    @property
    def obs_dim(self) -> int:
        return len(self.observation_names)

    @property
    def act_dim(self) -> int:
        return len(self.action_names)

    def dataset_id(self, kind: str) -> str:
        """Minari id of this task's ``expert`` or ``general`` dataset."""
        if kind not in ("expert", "general"):
            raise ValueError(f"dataset kind must be 'expert' or 'general', got {kind!r}")
        return f"lcgym/{self.name}/{kind}-v0"

    def check_action(self, action: Any) -> np.ndarray:
        """Validate an action's shape and values; returns it as a float array."""
        array = np.asarray(action, dtype=np.float64)
        if array.shape != (self.act_dim,):
            raise ValueError(
                f"{self.title} expects an action of shape ({self.act_dim},) "
                f"[{', '.join(self.action_names)}], got shape {array.shape}"
            )
        if not np.all(np.isfinite(array)):
            raise ValueError(f"{self.title} action contains NaN or inf: {array}")
        return array


class UnknownTaskError(KeyError):
    """Raised for a task id that is not registered."""

    def __str__(self) -> str:
        return str(self.args[0])


_TASKS: dict[str, Task] = {}


def canonical_name(name: str) -> str:
    """``"BoxClose"``, ``"box-close"``, ``"lcgym/BoxClose-v0"`` → ``"boxclose"``."""
    key = name.strip().lower()
    key = re.sub(r"^lcgym/", "", key)
    key = re.sub(r"-v\d+$", "", key)
    return re.sub(r"[-_ ]", "", key)


def register_task(task: Task) -> Task:
    """Add a task to the registry and register its Gymnasium id ``lcgym/<Title>-v0``."""
    if canonical_name(task.name) != task.name:
        raise ValueError(f"task name must be canonical (lower case, no dashes): {task.name!r}")
    _TASKS[task.name] = task
    if task.env_id not in gym.registry:
        gym.register(
            id=task.env_id,
            entry_point="lcgym.core.wrapper:make_labelled_env",
            kwargs={"task": task.name},
            max_episode_steps=task.horizon,
        )
    return task


def get_task(name: str | Task) -> Task:
    """Look up a task by any spelling of its name or env id."""
    if isinstance(name, Task):
        return name
    key = canonical_name(name)
    if key not in _TASKS:
        known = ", ".join(sorted(_TASKS)) or "none"
        raise UnknownTaskError(f"unknown task {name!r}; registered tasks: {known}")
    return _TASKS[key]


def list_tasks() -> list[Task]:
    """All registered tasks, sorted by name."""
    return [_TASKS[k] for k in sorted(_TASKS)]
