"""Policy rollouts on ``lcgym/<Task>-v0`` with held-out seeds.

Evaluation seeds are ``EVAL_SEED_OFFSET + i`` (10⁹ + i), disjoint from every dataset's seeds.
Several envs step in lockstep so the policy runs on batches.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from lcgym.data.collection import EVAL_SEED_OFFSET


@dataclasses.dataclass(frozen=True)
class EpisodeRecord:
    """One evaluation episode."""

    seed: int
    success: bool
    length: int
    episode_return: float


class StatelessSession:
    """Acts with ``learner.predict`` on the current observations."""

    def __init__(self, learner: Any, n_envs: int) -> None:
        self.learner = learner

    def reset(self, env_index: int, obs: np.ndarray) -> None:
        del env_index, obs

    def act(self, obs: np.ndarray, active: list[int]) -> np.ndarray:
        return self.learner.predict(obs[active])

    def observe(self, env_index: int, info: dict[str, Any]) -> None:
        """After each step of env ``env_index``: its info (label reward, critique)."""
        del env_index, info


class PlanningSession(StatelessSession):
    """Observation history (T_o) and an action queue (T_a) per env, for diffusion policies."""

    def __init__(self, learner: Any, n_envs: int) -> None:
        self.learner = learner
        config = learner.config
        self.history = [deque(maxlen=config.obs_horizon) for _ in range(n_envs)]
        self.queue: list[deque] = [deque() for _ in range(n_envs)]

    def reset(self, env_index: int, obs: np.ndarray) -> None:
        self.history[env_index].clear()
        self.history[env_index].extend([obs] * self.history[env_index].maxlen)
        self.queue[env_index].clear()

    def act(self, obs: np.ndarray, active: list[int]) -> np.ndarray:
        learner = self.learner
        for i in active:
            self.history[i].append(obs[i])
        need = [i for i in active if not self.queue[i]]
        if need:
            hist = torch.as_tensor(
                np.stack([np.stack(self.history[i]) for i in need]),
                dtype=torch.float32,
                device=learner.device,
            )
            with torch.no_grad():
                plan = learner.plan(learner.normalizer.obs(hist))
                actions = learner.normalizer.unaction(plan).cpu().numpy()
            for row, i in enumerate(need):
                self.queue[i].extend(actions[row, : learner.config.action_horizon])
        return np.stack([self.queue[i].popleft() for i in active])


def evaluate(
    learner: Any,
    episodes: int = 50,
    n_envs: int = 10,
    seed_offset: int = EVAL_SEED_OFFSET,
    **env_kwargs: Any,
) -> list[EpisodeRecord]:
    """Roll out ``learner`` for ``episodes`` seeded episodes; one record per episode."""
    task = learner.task
    n_envs = max(1, min(n_envs, episodes))
    envs = [gym.make(task.env_id, **env_kwargs) for _ in range(n_envs)]
    session = learner.session(n_envs)
    records: list[EpisodeRecord] = []
    next_episode = 0
    obs = np.zeros((n_envs, task.obs_dim), dtype=np.float32)
    state: list[dict[str, Any] | None] = [None] * n_envs

    def start(i: int) -> None:
        nonlocal next_episode
        seed = seed_offset + next_episode
        next_episode += 1
        obs[i], _ = envs[i].reset(seed=seed)
        session.reset(i, obs[i].copy())
        state[i] = {"seed": seed, "length": 0, "return": 0.0}

    for i in range(n_envs):
        if next_episode < episodes:
            start(i)
    while any(s is not None for s in state):
        active = [i for i, s in enumerate(state) if s is not None]
        actions = session.act(obs, active)
        for row, i in enumerate(active):
            obs[i], reward, terminated, truncated, info = envs[i].step(actions[row])
            session.observe(i, info)
            record = state[i]
            assert record is not None
            record["length"] += 1
            record["return"] += float(reward)
            if terminated or truncated:
                records.append(
                    EpisodeRecord(
                        record["seed"], bool(info["success"]), record["length"], record["return"]
                    )
                )
                state[i] = None
                if next_episode < episodes:
                    start(i)
    for env in envs:
        env.close()
    return sorted(records, key=lambda r: r.seed)


def success_rate(records: list[EpisodeRecord]) -> float:
    """Share of successful episodes (NaN for none)."""
    return float(np.mean([r.success for r in records])) if records else float("nan")


def make_evaluator(episodes: int = 50, n_envs: int = 10) -> Any:
    """An ``evaluator(learner) -> {"success": ...}`` for :meth:`Learner.fit`."""

    def evaluator(learner: Any) -> dict[str, float]:
        records = evaluate(learner, episodes=episodes, n_envs=n_envs)
        return {
            "success": success_rate(records),
            "length": float(np.mean([r.length for r in records])),
        }

    return evaluator
