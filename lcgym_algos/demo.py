"""The main job on a small default: build BoxClose datasets, train BC and LC-BC, evaluate.

    lcgym-demo [--scale 0.05] [--episodes 20] [--root data/minari-demo]

CPU-sized settings (every reduction from the paper's protocol is listed in ``DEMO``): 5% of
the dataset recipe, 1000 policy updates, a ``tiny`` captioner trained for 300 + 300 updates.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from lcgym.data import build, load_recipe
from lcgym_algos import evaluate, load_task_data, make_learner, success_rate

DEMO = {
    "bc": {"steps": 1000},
    "lc-bc": {
        "steps": 1000,
        "grad_accum": 1,
        "batch_size": 64,
        "critic.projector_steps": 300,
        "critic.steps": 300,
        "critic.batch_size": 64,
        "critic.projector_batch_size": 64,
        "critic.projector_grad_accum": 1,
        "critic.lr": 1e-3,
        "critic.finetune_projector_lr": 1e-3,
        "critic.projector_lr": 1e-3,
    },
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="lcgym-demo", description=__doc__)
    parser.add_argument("--task", default="boxclose")
    parser.add_argument("--scale", type=float, default=0.05)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--root", default="data/minari-demo")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    build(load_recipe(args.task).scaled(args.scale), root=args.root, overwrite=True)
    expert = load_task_data(args.task, "expert", args.root)
    general = load_task_data(args.task, "general", args.root)
    rows = []
    for name, overrides in DEMO.items():
        started = time.perf_counter()
        learner = make_learner(name, task=args.task, seed=args.seed, device="cpu", **overrides)
        learner.fit(expert, general)
        records = evaluate(learner, episodes=args.episodes)
        rows.append(
            (
                name,
                success_rate(records),
                np.mean([r.length for r in records]),
                time.perf_counter() - started,
            )
        )
    print(
        f"\n{args.task}: D_E {len(expert)} steps, D_G {len(general)} steps, "
        f"{args.episodes} evaluation episodes (seeds 10^9 ...)"
    )
    print(f"{'algorithm':<10} {'success':>8} {'mean length':>12} {'train+eval s':>13}")
    for name, success, length, seconds in rows:
        print(f"{name:<10} {100 * success:>7.1f}% {length:>12.1f} {seconds:>13.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
