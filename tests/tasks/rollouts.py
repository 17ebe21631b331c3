"""Shared rollouts for the task tests: the expert's episodes and labels of random actions."""

from __future__ import annotations

from collections.abc import Iterable

import gymnasium as gym
import numpy as np

import lcgym  # noqa: F401


def expert_episode(env_id: str, seed: int) -> tuple[np.ndarray, bool]:
    """One expert episode (acting from the info): its critique codes (steps, n_heads) and
    whether it succeeded."""
    env = gym.make(env_id)
    _, info = env.reset(seed=seed)
    codes, done = [], False
    while not done:
        _, _, terminated, truncated, info = env.step(info["expert_action"])
        codes.append(info["critique_codes"])
        done = terminated or truncated
    env.close()
    return np.array(codes), bool(info["success"])


def expert_rollouts(env_id: str, seeds: Iterable[int]) -> tuple[list[bool], list[int]]:
    """The expert's success per episode and its <A> code per step."""
    successes, good = [], []
    for seed in seeds:
        codes, success = expert_episode(env_id, seed)
        good += [int(c) for c in codes[:, 1]]
        successes.append(success)
    return successes, good


def random_action_codes(env_id: str, steps: int, seed: int = 0) -> np.ndarray:
    """Critique codes (steps, n_heads) of uniformly random actions."""
    env = gym.make(env_id)
    env.action_space.seed(seed)
    env.reset(seed=seed + 1)
    codes = []
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        codes.append(info["critique_codes"])
        if terminated or truncated:
            env.reset()
    env.close()
    return np.array(codes)
