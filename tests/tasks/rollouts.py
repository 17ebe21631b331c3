"""Shared rollouts for the task tests: expert success and labels of random actions."""

import gymnasium as gym
import numpy as np

import lcgym  # noqa: F401


def expert_success(env_id: str, seeds: range) -> float:
    """Success rate of the env's expert (acting from ``info["expert_action"]``)."""
    env = gym.make(env_id)
    successes = []
    for seed in seeds:
        _, info = env.reset(seed=seed)
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(info["expert_action"])
            done = terminated or truncated
        successes.append(info["success"])
    return float(np.mean(successes))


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
    return np.array(codes)
