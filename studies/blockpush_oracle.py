"""BlockPush: the oracle over seeded episodes (success, partial success, each order's share
and success, actions and control steps per episode), the env's speed, raw and labelled, and
the labels per behaviour.

    python studies/blockpush_oracle.py --episodes 100
    python studies/blockpush_oracle.py --labels 10 [--rule paper]

Seeds are ``EVAL_SEED_OFFSET + i`` (disjoint from every dataset's seeds). Speed: steps/s of
the oracle's actions and of uniformly random actions (which cross the workspace and run up
to 20 control steps each), one process, one thread.

``--labels N``: N episodes of each behaviour (the noisy oracle at ``--noise`` levels, default
0.02 / 0.05 / 0.10 / 0.30 of the half-range, uniform random; ``--labels-oracle`` episodes of
the oracle), each acting through a labelled env; the good-<A> share is read back from the
critique text (``LabelSchema.parse``), not from the labeler. Per behaviour: good <A> over all
steps, success, episodes with at least one block in, and episodes whose <T> stage ever goes
backwards (with the stage pairs).
"""

from __future__ import annotations

import argparse
import collections
import itertools
import time

import gymnasium as gym
import numpy as np

import lcgym
from lcgym.core.task import PAPER_RULE
from lcgym.data.behaviours import Behaviour
from lcgym.data.collection import BEHAVIOUR_STREAM, EVAL_SEED_OFFSET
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


def behaviours(noises: list[float]) -> list[Behaviour]:
    """The oracle, the noisy oracle at each noise level, uniform random."""
    noisy = [Behaviour(f"noisy-{noise:.2f}", "noisy", noise=noise) for noise in noises]
    return [Behaviour("oracle", "expert"), *noisy, Behaviour("random", "random")]


def labels(episodes: int, oracle_episodes: int, noises: list[float], rule: str) -> None:
    """Good-<A> share, success and stage regressions per behaviour (module docstring)."""
    task = lcgym.get_task("blockpush")
    env = gym.make(task.env_id, label_rule=rule)
    low, high = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)
    print(f"labels ({rule!r} rule)")
    for behaviour in behaviours(noises):
        n = oracle_episodes if behaviour.is_expert else episodes
        good = steps = successes = partial = 0
        regressions: collections.Counter[tuple[int, int]] = collections.Counter()
        regressed = 0
        for i in range(n):
            rng = np.random.default_rng([i, BEHAVIOUR_STREAM])
            _, info = env.reset(seed=EVAL_SEED_OFFSET + i)
            stages, done = [], False
            while not done:
                action = behaviour.act(info["expert_action"], low, high, rng)
                _, _, terminated, truncated, info = env.step(action)
                stage, optimal = task.schema.parse(info["critique"])[:2]
                stages.append(int(stage))
                good, steps = good + int(optimal == 1), steps + 1
                done = terminated or truncated
            successes += bool(info["success"])
            partial += info["blocks_in_targets"] >= 1
            backwards = [(a, b) for a, b in itertools.pairwise(stages) if b < a]
            regressions.update(backwards)
            regressed += bool(backwards)
        names = [s.name for s in task.schema.stages]
        pairs = ", ".join(f"{names[a]} → {names[b]} ×{k}" for (a, b), k in regressions.items())
        print(
            f"  {behaviour.name:10s} {n:3d} episodes, {steps:6d} steps: good <A> "
            f"{good / steps:6.1%}, success {successes / n:4.0%}, ≥ 1 block in "
            f"{partial / n:4.0%}; stage regressions in {regressed} of {n} episodes"
            + (f" ({pairs})" if pairs else "")
        )
    env.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seconds", type=float, default=20.0, help="per speed measurement")
    parser.add_argument("--labels", type=int, default=0, help="episodes per behaviour (only)")
    parser.add_argument("--labels-oracle", type=int, default=30, help="oracle episodes")
    parser.add_argument(
        "--noise", type=float, nargs="+", default=[0.02, 0.05, 0.1, 0.3], help="noisy oracles"
    )
    parser.add_argument("--rule", default=PAPER_RULE, help="label rule of --labels")
    args = parser.parse_args()
    if args.labels:
        labels(args.labels, args.labels_oracle, args.noise, args.rule)
        return
    oracle(args.episodes)
    speed(args.seconds)


if __name__ == "__main__":
    main()
