"""Task specification, the expert and labeler protocols, and the task registry.

A task bundles what the paper's Appendix "Environment and tasks details" states per task:
the base simulator env with its compact observation and action semantics, the horizon,
success, the expert π_E, and the label generator μ_g (a :class:`Labeler` + its
:class:`~lcgym.core.critique.LabelSchema`). Adding a task = one module in ``lcgym.tasks``
that builds a :class:`Task` and calls :func:`register_task` (``lcgym.tasks`` imports every
module it contains), plus its recipe ``lcgym/data/recipes/<name>.toml``; the shared test
suite (``tests/tasks/test_shared_suite.py``) covers every registered task.
"""

from __future__ import annotations

import re
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from importlib.resources.abc import Traversable
from typing import Any, ClassVar, Protocol

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lcgym.core.critique import Critique, Guidance, LabelSchema


class Expert(Protocol):
    """π_E: maps the (unwrapped) base env's current state to the expert action.

    Optional methods the wrapper calls when present:

    * ``reset(env, seed)`` at every episode start (stateful experts, e.g. waypoint planners);
    * ``label_features(env) -> dict[str, np.ndarray]``: expert quantities the labeler needs
      (e.g. the current waypoint); they are added to ``info`` on reset and every step with
      fixed keys and shapes, so datasets store them and stored data can be relabelled.
    """

    def __call__(self, env: gym.Env) -> np.ndarray: ...


@dataclass(frozen=True)
class Transition:
    """One labelled transition (s_t, a_t, s_{t+1}) with everything a labeler may use.

    Attributes:
        obs: s_t.
        action: a_t as the simulator executed it: the validated action clipped into the
            task's action bounds (:meth:`Task.transition`).
        next_obs: s_{t+1}.
        expert_action: π_E(s_t).
        next_expert_action: π_E(s_{t+1}).
        info: the step info (base env info + the expert's label features at s_{t+1}).
    """

    obs: np.ndarray
    action: np.ndarray
    next_obs: np.ndarray
    expert_action: np.ndarray
    next_expert_action: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)


class Labeler(Protocol):
    """μ_g without the text: judges one :class:`Transition` into a structured :class:`Critique`.

    State that must persist within an episode (e.g. an object's position at reset) is
    captured in ``reset``. :class:`TransitionLabeler` is the shared base of lcgym's labelers.
    """

    schema: LabelSchema

    def reset(self, obs: np.ndarray, info: dict[str, Any]) -> None: ...

    def label(self, transition: Transition) -> Critique: ...


class TransitionLabeler(ABC):
    """Base labeler: <T> from :meth:`stage`, <A> from :meth:`optimal`, <M> from :meth:`guidance`.

    Every lcgym labeler implements the same three helpers on a :class:`Transition`;
    :meth:`label` combines them (a task with an override label, e.g. Parking's crash, extends
    :meth:`label`).
    """

    schema: ClassVar[LabelSchema]

    def reset(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        """Start of an episode (default: nothing to capture)."""
        del obs, info

    @abstractmethod
    def stage(self, t: Transition) -> int:
        """<T>: index into ``schema.stages``."""

    @abstractmethod
    def optimal(self, t: Transition) -> bool:
        """<A>: True if the action is judged good."""

    @abstractmethod
    def guidance(self, t: Transition) -> list[Guidance]:
        """<M>: the guidance slots that fire."""

    def label(self, t: Transition) -> Critique:
        """The text-less critique of a transition."""
        return self.schema.critique(
            stage=self.stage(t), optimal=self.optimal(t), guidance=self.guidance(t)
        )


class InvalidActionError(ValueError, TypeError):
    """An action that is not a finite real vector of the task's shape.

    Subclasses both ``ValueError`` and ``TypeError``, so callers catching either keep working.
    """


def _describe(action: Any, array: np.ndarray | None) -> str:
    """Short description of what a caller passed as an action."""
    if array is None or (not isinstance(action, np.ndarray) and array.dtype == object):
        return f"a {type(action).__name__}"
    kind = "an array" if isinstance(action, np.ndarray) else f"a {type(action).__name__}"
    return f"{kind} of dtype {array.dtype} and shape {array.shape}"


@dataclass(frozen=True)
class ActionOracle:
    """A simulator-free ground truth of "action a is worse than the expert's a^E at s".

    The task's exact <A> rule needs s_{t+1}; an oracle approximates it from (s, a^E, a) alone
    (e.g. MetaWorld's: the hand's next position taken as the commanded target). The critic
    report scores a critic's "ℓ says worse" against it.

    Attributes:
        name: how reports name it (``"kinematic <A>"``).
        worse: (obs (N, O), expert action (N, A), action (N, A)), unnormalised torch tensors
            → bool tensor (N,), True where ``action`` is truly worse.
    """

    name: str
    worse: Callable[[Any, Any, Any], Any]


PAPER_RULE = "paper"
"""Name of the label rule every task has: the paper's μ_g (with the fixes docs/labels.md lists)."""


class UnknownLabelRuleError(ValueError):
    """A label rule the task does not offer (one line naming the rules it has)."""


@dataclass(frozen=True)
class LabelRule:
    """A documented alternative <A>/<T>/<M> rule of a task, selectable as a labeler setting.

    Attributes:
        name: how envs, relabelling and recipes select it (``label_rule="strict"``).
        make_labeler: factory of the labeler with this rule.
        departure: one sentence: how it departs from the paper's rule and why
            (docs/labels.md has the measurement).
    """

    name: str
    make_labeler: Callable[[], Labeler]
    departure: str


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
        action_low, action_high: the action bounds the simulator clips to (the base env's
            ``action_space``).
        expert_success_threshold: the success rate the expert must reach on a few seeds
            (checked by the shared task test suite).
        requirements: pip requirement strings stored in dataset metadata.
        dataset_version: N of the dataset ids ``lcgym/<name>/<kind>-vN``; bumped whenever
            the task's labels or data change.
        critic_features: optional deterministic extra critic inputs f(s, a) → (..., F) of
            *unnormalised* observations (..., O) and actions (..., A), e.g. MetaWorld's
            commanded target − hand. Written with slicing and arithmetic only, so it runs on
            NumPy arrays and on torch tensors alike and critics can differentiate it in the
            action. Used only when a critic config sets ``features`` (a deviation from the
            paper, see docs/algorithms.md).
        card_statistics: optional per-task rows of the dataset card: episodes → {statistic:
            share of the episodes}, e.g. BlockPush's share of each (block, target) order.
        action_oracle: optional :class:`ActionOracle`, the critic report's ground truth of a
            perturbed action (None: the report falls back on the distance to a^E).
        label_rules: the task's alternative label rules (:class:`LabelRule`), beside
            ``"paper"`` (:attr:`make_labeler`); select one with :meth:`labeler`.
        episodes_version: the first dataset version whose episodes (not only labels) differ
            from the versions before it, e.g. because the expert changed: older datasets
            cannot be relabelled into the current version, only rebuilt.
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
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    expert_success_threshold: float = 0.9
    requirements: tuple[str, ...] = ()
    dataset_version: int = 0
    critic_features: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None
    card_statistics: Callable[[Sequence[Any]], dict[str, float]] | None = None
    action_oracle: ActionOracle | None = None
    label_rules: tuple[LabelRule, ...] = ()
    episodes_version: int = 0

    def __post_init__(self) -> None:
        n = len(self.action_names)
        if len(self.action_low) != n or len(self.action_high) != n:
            raise ValueError(f"task {self.name!r}: action bounds must have {n} entries")
        if not 0 <= self.episodes_version <= self.dataset_version:
            raise ValueError(
                f"task {self.name!r}: episodes_version must be in [0, dataset_version]"
            )
        names = [PAPER_RULE, *(r.name for r in self.label_rules)]
        if len(set(names)) != len(names):
            raise ValueError(f"task {self.name!r}: label rule names repeat: {names}")

    @property
    def rule_names(self) -> tuple[str, ...]:
        """``("paper", *alternatives)``: every label rule :meth:`labeler` accepts."""
        return (PAPER_RULE, *(r.name for r in self.label_rules))

    def labeler(self, rule: str = PAPER_RULE) -> Labeler:
        """A fresh labeler μ_g with label rule ``rule``.

        Raises:
            UnknownLabelRuleError: ``rule`` is not one of :attr:`rule_names`.
        """
        if rule == PAPER_RULE:
            return self.make_labeler()
        for alternative in self.label_rules:
            if alternative.name == rule:
                return alternative.make_labeler()
        raise UnknownLabelRuleError(
            f"task {self.name!r} has no label rule {rule!r}; its rules: "
            + ", ".join(self.rule_names)
        )

    @property
    def env_id(self) -> str:
        return f"lcgym/{self.title}-v0"

    @property
    def obs_dim(self) -> int:
        return len(self.observation_names)

    @property
    def act_dim(self) -> int:
        return len(self.action_names)

    @property
    def action_space(self) -> spaces.Box:
        """The action box (float32), equal to the base env's ``action_space``."""
        return spaces.Box(
            low=np.asarray(self.action_low, dtype=np.float32),
            high=np.asarray(self.action_high, dtype=np.float32),
            dtype=np.float32,
        )

    @property
    def recipe_file(self) -> Traversable:
        """The packaged dataset recipe ``lcgym/data/recipes/<name>.toml``."""
        return resources.files("lcgym.data") / "recipes" / f"{self.name}.toml"

    def dataset_id(self, kind: str) -> str:
        """Minari id of this task's ``expert`` or ``general`` dataset."""
        if kind not in ("expert", "general"):
            raise ValueError(f"dataset kind must be 'expert' or 'general', got {kind!r}")
        return f"lcgym/{self.name}/{kind}-v{self.dataset_version}"

    def check_action(self, action: Any) -> np.ndarray:
        """Validate an action: a finite real vector of shape ``(act_dim,)``; float64 copy.

        Raises:
            InvalidActionError: one line naming the task, the expected shape and dtype, and
                what was given (None, a dict, strings, complex or bool values, a wrong shape,
                NaN or inf).
        """
        expected = (
            f"{self.title} expects an action of shape ({self.act_dim},) with real (int or "
            f"float) values [{', '.join(self.action_names)}]"
        )
        array: np.ndarray | None = None
        if action is not None and not isinstance(action, (str, bytes, Mapping)):
            try:
                array = np.asarray(action)
            except (TypeError, ValueError):
                array = None
        if array is None or array.dtype.kind not in "iuf":
            raise InvalidActionError(f"{expected}, got {_describe(action, array)}")
        if array.shape != (self.act_dim,):
            raise InvalidActionError(f"{expected}, got shape {array.shape}")
        array = array.astype(np.float64)
        if not np.all(np.isfinite(array)):
            raise InvalidActionError(
                f"{self.title} action contains NaN or inf: "
                f"{np.array2string(array, max_line_width=10**9, threshold=12, edgeitems=3)}"
            )
        return array

    def transition(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        next_obs: np.ndarray,
        expert_action: np.ndarray,
        next_expert_action: np.ndarray,
        info: dict[str, Any],
    ) -> Transition:
        """The :class:`Transition` a labeler judges (the wrapper and relabelling both use it).

        The action is labelled as the simulator executes it: clipped into the task's action
        bounds (every base env clips to its ``action_space``, which equals
        :attr:`action_space`).
        """
        space = self.action_space
        executed = np.clip(
            np.asarray(action, dtype=np.float64),
            space.low.astype(np.float64),
            space.high.astype(np.float64),
        )
        return Transition(
            obs=obs,
            action=executed,
            next_obs=next_obs,
            expert_action=expert_action,
            next_expert_action=next_expert_action,
            info=info,
        )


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
