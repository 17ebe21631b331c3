"""Success rate and label statistics of each task's expert over seeded episodes.

    python studies/expert_success.py --episodes 100
    python studies/expert_success.py --episodes 100 --variant scripted   # unmodified sweep policy

Seeds are ``EVAL_SEED_OFFSET + i`` (disjoint from every dataset's seeds).
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import lcgym
from lcgym.data.collection import EVAL_SEED_OFFSET
from lcgym.tasks.metaworld import SweepExpert


def run(task_name: str, episodes: int, variant: str) -> dict[str, float]:
    task = lcgym.get_task(task_name)
    env = gym.make(task.env_id)
    if variant == "scripted" and task.name == "sweep":
        env.set_wrapper_attr("expert", SweepExpert(grab_height=0.15))
    successes, lengths, good = [], [], []
    for i in range(episodes):
        _, info = env.reset(seed=EVAL_SEED_OFFSET + i)
        done, steps = False, 0
        while not done:
            _, _, terminated, truncated, info = env.step(info["expert_action"])
            good.append(info["critique_codes"][1])
            steps += 1
            done = terminated or truncated
        successes.append(info["success"])
        lengths.append(steps)
    env.close()
    ok = [n for n, s in zip(lengths, successes, strict=True) if s]
    return {
        "success": float(np.mean(successes)),
        "length": float(np.mean(lengths)),
        "length_success": float(np.mean(ok)) if ok else float("nan"),
        "good": float(np.mean(good)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument(
        "--tasks",
        default=",".join(t.name for t in lcgym.list_tasks()),
        help="comma-separated task names (default: every registered task)",
    )
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--variant", choices=("lcgym", "scripted"), default="lcgym")
    args = parser.parse_args()
    print("| task | expert | episodes | success | mean length | length (successes) | good <A> |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for name in args.tasks.split(","):
        r = run(name, args.episodes, args.variant)
        print(
            f"| {name} | {args.variant} | {args.episodes} | {100 * r['success']:.0f}% | "
            f"{r['length']:.2f} | {r['length_success']:.2f} | {100 * r['good']:.1f}% |"
        )


if __name__ == "__main__":
    main()
