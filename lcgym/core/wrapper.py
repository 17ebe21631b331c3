"""LanguageLabelWrapper: every step says, in structured language, how the task is going.

After each step ``info`` carries (same keys and dtypes on reset and on every step, as Minari
requires):

* ``critique`` (str): the label of the transition just taken (``""`` on reset);
* ``critique_codes`` (int64, shape ``(n_heads,)``): class index per classifier head
  (``-1`` on reset, when there is no transition);
* ``critique_reward`` (float64): the label's scalar reward (``0.0`` on reset);
* ``expert_action`` (float32, shape ``(act_dim,)``): π_E at the *returned* observation, so a
  collector can act from the first step.

The label text is drawn from a dedicated language generator seeded by ``reset(seed=...)``
(independent of the simulator's randomness), so the same seed gives the same labels.
"""

from __future__ import annotations

import atexit
import weakref
from collections.abc import Callable, Sequence
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium.utils import RecordConstructorArgs

from lcgym.core.critique import Critique
from lcgym.core.task import PAPER_RULE, Task, get_task
from lcgym.core.templates import Style

LabelCallback = Callable[[Critique, dict[str, Any]], None]
"""Called after each labelled step with the critique and the step's info (may add keys)."""

LANGUAGE_STREAM = 0x1A6C
"""Spawn key separating the language generator from every simulator stream."""


def language_rng(seed: int) -> np.random.Generator:
    """The language generator for an episode reset with ``seed``."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), LANGUAGE_STREAM]))


_RENDERING: weakref.WeakSet[gym.Env] = weakref.WeakSet()
"""Envs that rendered and are not closed: closed at exit, while OpenGL can still free its
contexts (else MuJoCo's EGL context reports errors from ``__del__`` at interpreter exit)."""


_exit_hook = False  # registered (after the first frame)


def _close_rendering_envs() -> None:
    for env in list(_RENDERING):
        env.close()


class LanguageLabelWrapper(gym.Wrapper, RecordConstructorArgs):
    """Adds the language critique μ_g(s_t, a_t, s_{t+1}) of each step to ``info``.

    Args:
        env: the task's base env (compact observation, the task's action semantics).
        task: the task name (or :class:`Task`) whose expert and labeler are used.
        components: which label components to render, any subset of ``"TAM"``.
        verbose: render with the verbose paraphrase pools (same content, diverse wording).
        callbacks: functions called as ``callback(critique, info)`` after each step.
        label_rule: the task's label rule, ``"paper"`` or one of ``Task.label_rules``.
    """

    def __init__(
        self,
        env: gym.Env,
        task: str | Task,
        components: str = "TAM",
        verbose: bool = False,
        callbacks: Sequence[LabelCallback] = (),
        label_rule: str = PAPER_RULE,
    ) -> None:
        self.task = get_task(task)
        RecordConstructorArgs.__init__(
            self,
            task=self.task.name,
            components=components,
            verbose=verbose,
            label_rule=label_rule,
        )
        gym.Wrapper.__init__(self, env)
        self.style = Style.make(components, verbose)
        self.expert = self.task.make_expert()
        self.label_rule = label_rule
        self.labeler = self.task.labeler(label_rule)
        self.callbacks = tuple(callbacks)
        self._rng = np.random.default_rng()
        self._obs: np.ndarray | None = None
        self._expert_action: np.ndarray | None = None
        self._no_codes = np.full(len(self.task.schema.heads), -1, dtype=np.int64)

    def _expert(self) -> np.ndarray:
        return np.asarray(self.expert(self.env.unwrapped), dtype=np.float32)

    def render(self) -> Any:
        """The base env's frame (headless by default: see ``lcgym.headless_gl_default``)."""
        global _exit_hook
        frame = self.env.render()
        if not _exit_hook:
            # registered after the first frame, i.e. after MuJoCo's GL backend registered its
            # own exit hook (eglTerminate): exit hooks run last-in first-out, so ours is first
            atexit.register(_close_rendering_envs)
            _exit_hook = True
        _RENDERING.add(self)
        return frame

    def close(self) -> None:
        _RENDERING.discard(self)
        super().close()

    def _features(self) -> dict[str, Any]:
        features = getattr(self.expert, "label_features", None)
        return dict(features(self.env.unwrapped)) if features is not None else {}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        if seed is not None:
            self._rng = language_rng(seed)
        expert_reset = getattr(self.expert, "reset", None)
        if expert_reset is not None:
            expert_reset(self.env.unwrapped, seed)
        self.labeler.reset(obs, info)
        self._obs = obs
        self._expert_action = self._expert()
        info = {**info, **self._features()}
        info.update(
            critique="",
            critique_codes=self._no_codes.copy(),
            critique_reward=0.0,
            expert_action=self._expert_action.copy(),
        )
        return obs, info

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._obs is None or self._expert_action is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        action = self.task.check_action(action)
        obs, reward, terminated, truncated, info = self.env.step(action)
        next_expert = self._expert()
        info = {**info, **self._features()}
        transition = self.task.transition(
            self._obs, action, obs, self._expert_action, next_expert, info
        )
        critique = self.labeler.label(transition)
        critique = critique.with_text(self._rng, self.style)
        self._obs = obs
        self._expert_action = next_expert
        info.update(
            critique=critique.text,
            critique_codes=critique.codes,
            critique_reward=critique.reward,
            expert_action=self._expert_action.copy(),
        )
        for callback in self.callbacks:
            callback(critique, info)
        return obs, reward, terminated, truncated, info


def make_labelled_env(
    task: str,
    components: str = "TAM",
    verbose: bool = False,
    callbacks: Sequence[LabelCallback] = (),
    label_rule: str = PAPER_RULE,
    **env_kwargs: Any,
) -> LanguageLabelWrapper:
    """Entry point of ``lcgym/<Task>-v0``: the task's base env wrapped with its labels."""
    spec = get_task(task)
    spec.labeler(label_rule)  # an unknown rule fails before the simulator starts
    base = spec.make_base_env(**env_kwargs)
    return LanguageLabelWrapper(
        base,
        spec,
        components=components,
        verbose=verbose,
        callbacks=callbacks,
        label_rule=label_rule,
    )
