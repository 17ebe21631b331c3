"""Good-<A> share per behaviour and label rule for Hammer and Relocate (docs/labels.md).

    python studies/adroit_labels.py --episodes 20 [--tasks hammer,relocate]
    python studies/adroit_labels.py --stored lcgym/relocate/general-v1,... --root data/minari

An independent rollout loop: each behaviour (the expert, the expert + Gaussian noise of std
0.05 / 0.1 / 0.3 of the action half-range, uniform random) runs ``--episodes`` episodes on
the held-out seeds ``EVAL_SEED_OFFSET + i``, once per label rule of the task
(``gym.make(env_id, label_rule=rule)``; the same seeds and noise give the same episodes),
and the <A> head of ``info["critique_codes"]`` is counted. Per rule it prints the share of
good steps, that share within successful and within failed episodes, and the number of the
expert's steps labelled bad.

``--stored`` instead reads built datasets of one task (e.g. D_G and its ``lcgym relabel
--rule strict`` copy) and prints the good-<A> share per recipe behaviour of each (within
successful / failed episodes in parentheses).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np

import lcgym  # noqa: F401 (registers the envs)
from lcgym.core.task import Task, get_task
from lcgym.data.collection import EVAL_SEED_OFFSET
from lcgym.data.recipe import load_recipe
from lcgym.data.verify import read_episodes

BEHAVIOURS: tuple[tuple[str, float | None], ...] = (
    ("expert", 0.0),
    ("noisy-0.05", 0.05),
    ("noisy-0.1", 0.1),
    ("noisy-0.3", 0.3),
    ("random", None),
)
"""(name, Gaussian noise std as a share of the half-range; None: uniform random actions)."""
NOISE_STREAM = 0xAD01
OPTIMAL_HEAD = 1


def rollouts(task: Task, rule: str, noise: float | None, index: int, episodes: int) -> list:
    """(success, <A> codes) of each episode of one behaviour under label ``rule``."""
    env = gym.make(task.env_id, label_rule=rule)
    low, high = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)
    result = []
    for i in range(episodes):
        rng = np.random.default_rng([i, index, NOISE_STREAM])
        _, info = env.reset(seed=EVAL_SEED_OFFSET + i)
        codes, done = [], False
        while not done:
            expert = np.asarray(info["expert_action"], dtype=np.float64)
            if noise is None:
                action = rng.uniform(low, high)
            else:
                action = expert + rng.normal(0.0, noise, expert.shape) * (high - low) / 2.0
            _, _, terminated, truncated, info = env.step(np.clip(action, low, high))
            codes.append(int(info["critique_codes"][OPTIMAL_HEAD]))
            done = terminated or truncated
        result.append((bool(info["success"]), np.asarray(codes)))
    env.close()
    return result


def share(episodes: list, success: bool | None = None) -> str:
    codes = [c for s, c in episodes if success is None or s == success]
    return f"{100 * np.mean(np.concatenate(codes) == 1):.1f}" if codes else "–"


def report(task: Task, episodes: int) -> list[str]:
    rules = task.rule_names
    header = "| behaviour | episodes | steps | success | " + " | ".join(
        f"good <A> `{r}` (succ. / failed)" for r in rules
    )
    lines = [f"{task.title} ({episodes} episodes per behaviour)", "", header + " |"]
    lines.append("|---|---:|---:|---:|" + "---:|" * len(rules))
    expert_bad = ""
    for index, (name, noise) in enumerate(BEHAVIOURS):
        runs = {rule: rollouts(task, rule, noise, index, episodes) for rule in rules}
        first = runs[rules[0]]
        steps = sum(len(c) for _, c in first)
        success = 100 * np.mean([s for s, _ in first])
        cells = [f"{share(e)} ({share(e, True)} / {share(e, False)})" for e in runs.values()]
        lines.append(
            f"| {name} | {episodes} | {steps} | {success:.0f}% | " + " | ".join(cells) + " |"
        )
        if name == "expert":
            expert_bad = ", ".join(
                f"`{r}` {sum(int(np.sum(c != 1)) for _, c in e)}" for r, e in runs.items()
            )
            expert_bad += f" of {steps}"
    return [*lines, "", f"expert steps labelled bad: {expert_bad}"]


def stored(ids: list[str], root: Path) -> list[str]:
    """Good-<A> share per recipe behaviour of each stored dataset (one task)."""
    tasks = {i.split("/")[1] for i in ids}
    if len(tasks) != 1:
        raise SystemExit(f"--stored: datasets of one task, got {', '.join(sorted(tasks))}")
    names = [b.name for b in load_recipe(tasks.pop()).behaviours]
    shares = {}
    for dataset_id in ids:
        _, episodes, _ = read_episodes(dataset_id, root)
        codes = [np.asarray(e.infos["critique_codes"])[1:, OPTIMAL_HEAD] for e in episodes]
        runs = [(bool(e.infos["success"][-1]), c) for e, c in zip(episodes, codes, strict=True)]
        for index, name in enumerate(names):
            mine = [r for r, e in zip(runs, episodes, strict=True) if e.behaviour == index]
            shares[dataset_id, name] = f"{share(mine)} ({share(mine, True)} / {share(mine, False)})"
    lines = ["| behaviour | " + " | ".join(f"`{i}`" for i in ids) + " |"]
    lines.append("|---|" + "---:|" * len(ids))
    lines += [f"| {n} | " + " | ".join(shares[i, n] for i in ids) + " |" for n in names]
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--tasks", default="hammer,relocate")
    parser.add_argument("--stored", help="comma-separated dataset ids of one task")
    parser.add_argument("--root", default="data/minari", help="Minari datasets folder")
    args = parser.parse_args()
    if args.stored:
        print("\n".join(stored(args.stored.split(","), Path(args.root))))
        return
    for name in args.tasks.split(","):
        print("\n".join(report(get_task(name), args.episodes)) + "\n")


if __name__ == "__main__":
    main()
