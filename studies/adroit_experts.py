"""The DAPG experts of Hammer and Relocate over held-out seeds, by both success conventions.

    python studies/adroit_experts.py --episodes 100

Each episode runs the full 200-step horizon without terminating (the raw gymnasium-robotics
env), acting with the expert's mean action. Reported: the share of episodes with success at
some step (lcgym's convention: its env terminates there), the first successful step, and
D4RL's convention (success on more than 25 of the steps, i.e. the goal held). Seeds are
``EVAL_SEED_OFFSET + i``.
"""

from __future__ import annotations

import argparse

import numpy as np

from lcgym.data.collection import EVAL_SEED_OFFSET
from lcgym.tasks.adroit import HORIZON, AdroitTaskEnv, DapgExpert


def run(name: str, episodes: int) -> str:
    env, expert = AdroitTaskEnv(name), DapgExpert(name)
    first, held = [], []
    for i in range(episodes):
        obs, _ = env.reset(seed=EVAL_SEED_OFFSET + i)
        flags = []
        for _ in range(HORIZON):
            obs, _, _, _, info = env.step(expert.act(obs))
            flags.append(info["success"])
        first.append(flags.index(True) + 1 if any(flags) else None)
        held.append(sum(flags) > 25)
    env.close()
    hit = [f for f in first if f is not None]
    return (
        f"| {name} | {episodes} | {100 * len(hit) / episodes:.0f}% | "
        f"{np.mean(hit):.1f} (median {np.median(hit):.0f}) | {100 * np.mean(held):.0f}% |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--tasks", default="hammer,relocate")
    args = parser.parse_args()
    print("| task | episodes | success within 200 steps | steps to success | D4RL (> 25 steps) |")
    print("|---|---:|---:|---:|---:|")
    for name in args.tasks.split(","):
        print(run(name, args.episodes), flush=True)


if __name__ == "__main__":
    main()
