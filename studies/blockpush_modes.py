"""Does a BlockPush policy pick a mode or average them? (issue 33 §5, "language separates the
modes").

Per policy, over held-out seeded episodes: success; the share of episodes by the block pushed
first (:func:`~lcgym.tasks.blockpush.first_push`: moved more than 1 cm) and the success
of each; and, on every state before the first push (both blocks still valid) in which the
effector is more than 5 cm from every pre-block point (:func:`~lcgym.tasks.blockpush.undecided`:
no order's push has begun), the policy's xy step against the oracle's four valid steps from
that state (one per (block, target) order,
:func:`~lcgym.tasks.blockpush.order_steps`): the share of those states where the step is nearer
the four modes' mean than any mode (:func:`~lcgym.tasks.blockpush.between_modes`), and its mean
distance to the nearest mode.

Policies: ``oracle`` (the IBC oracle, its order drawn per episode: picks a mode by
construction), ``mean-of-modes`` (the mean of the four valid steps at every state: averages by
construction, a check of the measure), and saved learners (``--model NAME=PATH``, rolled out
through ``lcgym_algos.evaluate``'s sessions, so UNet chunks and DP sampling act as in a bench
run).

    python studies/blockpush_modes.py --episodes 20 --model bc=runs/blockpush/bc/model \
        --model lc-bc=runs/blockpush/lc-bc/model
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np
import torch

import lcgym  # noqa: F401  (registers the tasks)
from lcgym.core.task import get_task
from lcgym.data.collection import EVAL_SEED_OFFSET
from lcgym.tasks.blockpush import (
    BlockPushExpert,
    BlockPushTaskEnv,
    between_modes,
    first_push,
    order_steps,
    undecided,
)
from lcgym_algos.evaluation import Recording, StatelessSession, evaluate

Episode = tuple[np.ndarray, np.ndarray, bool]
"""(observations (T, 16) before each action, actions (T, 2), success)."""


def oracle_episodes(episodes: int) -> list[Episode]:
    """The oracle on the base env (as ``studies/blockpush_oracle.py``)."""
    env, expert = BlockPushTaskEnv(), BlockPushExpert()
    horizon = get_task("blockpush").horizon
    out = []
    for i in range(episodes):
        seed = EVAL_SEED_OFFSET + i
        obs, _ = env.reset(seed=seed)
        expert.reset(env, seed)
        rows, actions, done, info = [], [], False, {"success": False}
        while not done and len(actions) < horizon:
            rows.append(obs)
            actions.append(expert(env))
            obs, _, done, _, info = env.step(actions[-1])
        out.append((np.stack(rows), np.stack(actions), bool(info["success"])))
    env.close()
    return out


class MeanOfModes:
    """At every state the mean of the oracle's four valid steps from a fresh plan."""

    task = get_task("blockpush")

    def session(self, n_envs: int) -> StatelessSession:
        return StatelessSession(self, n_envs)

    def predict(self, obs: np.ndarray) -> np.ndarray:
        steps = np.stack([order_steps(row).mean(axis=0) for row in obs])
        return (obs[:, 8:10] + steps).astype(np.float32)


def policy_episodes(learner: Any, episodes: int) -> list[Episode]:
    """``learner``'s evaluation episodes (the bench's seeds and lockstep envs)."""
    recording = Recording(learner)
    records = evaluate(recording, episodes=episodes)
    out = []
    for k, record in enumerate(records):
        rows = recording.steps[k]
        out.append((np.stack([o for o, _ in rows]), np.stack([a for _, a in rows]), record.success))
    return out


def summary(name: str, episodes: list[Episode]) -> str:
    """One table row (module docstring)."""
    pushes = [first_push(obs) for obs, _, _ in episodes]
    first = np.array([block for block, _ in pushes])
    success = np.array([s for _, _, s in episodes])
    distances, between = [], []
    for (obs, actions, _), (_, until) in zip(episodes, pushes, strict=True):
        for t in range(until):  # no block has moved yet in these states
            if not undecided(obs[t]):
                continue
            d, b = between_modes(actions[t] - obs[t, 8:10], order_steps(obs[t]))
            distances.append(d)
            between.append(b)

    def share(mask: np.ndarray) -> str:
        return f"{mask.mean():.0%}"

    def success_of(block: int) -> str:
        chosen = first == block
        return f"{success[chosen].mean():.0%} (n={chosen.sum()})" if chosen.any() else "–"

    return (
        f"| {name} | {len(episodes)} | {share(success)} | {share(first == 0)} / "
        f"{share(first == 1)} / {share(first == -1)} | {success_of(0)} / {success_of(1)} | "
        f"{len(between)} | {np.mean(between):.0%} | {100 * np.mean(distances):.2f} |"
    )


HEADER = (
    "| policy | episodes | success | first pushed: block 1 / block 2 / none | "
    "success when block 1 / block 2 first | undecided states before the first push | "
    "nearer the modes' mean | distance to the nearest mode (cm) |\n"
    "|---|---:|---:|---|---|---:|---:|---:|"
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--policies", default="oracle,mean-of-modes", help="built-in policies")
    parser.add_argument("--model", action="append", default=[], help="NAME=PATH of a saved learner")
    args = parser.parse_args()
    builtin = {
        "oracle": lambda: oracle_episodes(args.episodes),
        "mean-of-modes": lambda: policy_episodes(MeanOfModes(), args.episodes),
    }
    names = [name for name in args.policies.split(",") if name]
    if unknown := sorted(set(names) - set(builtin)):
        parser.error(f"--policies: unknown {', '.join(unknown)} (known: {', '.join(builtin)})")
    models = [spec.partition("=")[::2] for spec in args.model]
    if missing := [path for _, path in models if not Path(path).exists()]:
        parser.error(f"--model: no saved learner at {', '.join(missing)} (NAME=PATH)")
    if args.episodes < 1:
        parser.error(f"--episodes must be at least 1, got {args.episodes}")
    torch.set_num_threads(1)
    print(HEADER, flush=True)
    for name in names:
        print(summary(name, builtin[name]()), flush=True)
    for name, path in models:
        from lcgym_algos.api import load_learner

        print(summary(name, policy_episodes(load_learner(path), args.episodes)), flush=True)


if __name__ == "__main__":
    main()
