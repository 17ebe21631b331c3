"""BlockPush: the oracle over seeded episodes (success, partial success, each order's share
and success, actions and control steps per episode) and the env's speed, raw and labelled.

    python studies/blockpush_oracle.py --episodes 100

Seeds are ``EVAL_SEED_OFFSET + i`` (disjoint from every dataset's seeds). Speed: steps/s of
the oracle's actions and of uniformly random actions (which cross the workspace and run up
to 20 control steps each), one process, one thread.
"""

from __future__ import annotations

import argparse
import collections
import time

import gymnasium as gym
import numpy as np

import lcgym
from lcgym.data.collection import EVAL_SEED_OFFSET
from lcgym.tasks.blockpush import BlockPushExpert, BlockPushTaskEnv


def oracle(episodes: int) -> None:
    """Success of the oracle on the raw env, per order."""
    env, expert = BlockPushTaskEnv(), BlockPushExpert()
    horizon = lcgym.get_task("blockpush").horizon
    rows = []  # (order, success, at least one block in, actions, control steps)
    started = time.perf_counter()
    for i in range(episodes):
        seed = EVAL_SEED_OFFSET + i
        env.reset(seed=seed)
        expert.reset(env, seed)
        steps = control = 0
        done = False
        while not done and steps < horizon:
            _, _, done, _, info = env.step(expert(env))
            steps, control = steps + 1, control + env.control_steps
        rows.append((expert.order, info["success"], info["blocks_in_targets"] >= 1, steps, control))
    wall = time.perf_counter() - started
    success = np.array([r[1] for r in rows])
    actions = np.array([r[3] for r in rows])
    print(
        f"oracle, {episodes} episodes: success {success.mean():.1%}, at least one block in "
        f"{np.mean([r[2] for r in rows]):.1%}; actions per episode {actions.mean():.1f} "
        f"({actions[success].mean():.1f} in successes), control steps per episode "
        f"{np.mean([r[4] for r in rows]):.1f}; {wall / episodes:.2f} s per episode"
    )
    by_order = collections.defaultdict(list)
    for order, ok, *_ in rows:
        by_order[order].append(ok)
    for order, results in sorted(by_order.items()):
        print(
            f"  order {order} (block, target, block, target): {len(results) / episodes:.0%} "
            f"of episodes, success {np.mean(results):.0%}"
        )
    env.close()


def speed(seconds: float) -> None:
    """Actions/s and control steps/s, raw and labelled, for oracle and random actions."""
    for labelled in (False, True):
        for policy in ("oracle", "random"):
            env = gym.make("lcgym/BlockPush-v0") if labelled else BlockPushTaskEnv()
            expert = BlockPushExpert()
            env.action_space.seed(0)
            _, info = env.reset(seed=0)
            expert.reset(env.unwrapped, 0)
            n = control = 0
            started = time.perf_counter()
            while time.perf_counter() - started < seconds:
                if policy == "random":
                    action = env.action_space.sample()
                else:
                    action = info["expert_action"] if labelled else expert(env)
                _, _, done, truncated, info = env.step(action)
                n, control = n + 1, control + env.unwrapped.control_steps
                if done or truncated:
                    _, info = env.reset()
                    expert.reset(env.unwrapped, None)
            wall = time.perf_counter() - started
            kind = "labelled" if labelled else "raw"
            print(
                f"{kind:8s} {policy:6s}: {n / wall:6.1f} actions/s, {control / wall:6.1f} "
                f"control steps/s ({control / n:.1f} per action)"
            )
            env.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seconds", type=float, default=20.0, help="per speed measurement")
    args = parser.parse_args()
    oracle(args.episodes)
    speed(args.seconds)


if __name__ == "__main__":
    main()
