"""A dataset build with N worker processes against one process: the same episodes, and how
much faster (``lcgym build --workers N``, docs/datasets.md).

Per task, the packaged recipe scaled by ``--scale`` is collected twice, in one process and
with ``--workers`` processes, side by side in one run (no datasets are written); the table
gives both wall times, their ratio and whether every episode is equal array for array
(observations, actions, rewards, terminations, truncations and every info key, label text
included).

    python studies/build_workers.py --tasks boxclose,maze --scale 0.01 --workers 2
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import lcgym  # noqa: F401  (registers the tasks)
from lcgym.core.task import get_task, list_tasks
from lcgym.data.collection import collect
from lcgym.data.episodes import Episode
from lcgym.data.recipe import load_recipe

ARRAYS = ("observations", "actions", "rewards", "terminations", "truncations")


def same_episodes(a: list[Episode], b: list[Episode]) -> bool:
    """Whether two collections hold the same episodes, in the same order, array for array."""
    if [(e.seed, e.behaviour) for e in a] != [(e.seed, e.behaviour) for e in b]:
        return False
    for x, y in zip(a, b, strict=True):
        if not all(np.array_equal(getattr(x, n), getattr(y, n)) for n in ARRAYS):
            return False
        if x.infos.keys() != y.infos.keys():
            return False
        if not all(np.array_equal(v, y.infos[k]) for k, v in x.infos.items()):
            return False
    return True


def measure(task: str, scale: float, workers: int) -> str:
    recipe = load_recipe(task).scaled(scale)
    seconds, runs = [], []
    for n in (1, workers):
        started = time.perf_counter()
        runs.append(collect(recipe, progress=False, workers=n))
        seconds.append(time.perf_counter() - started)
    steps = sum(e.steps for e in runs[0])
    identical = "yes" if same_episodes(*runs) else "**no**"
    return (
        f"| {task} | {len(runs[0])} | {steps} | {seconds[0]:.1f} | {seconds[1]:.1f} "
        f"| {seconds[0] / seconds[1]:.2f} | {identical} |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", default=",".join(t.name for t in list_tasks()))
    parser.add_argument("--scale", type=float, default=0.01, help="of each packaged recipe")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    tasks = [t for t in args.tasks.split(",") if t]
    try:
        for task in tasks:
            get_task(task)
        load_recipe(tasks[0]).scaled(args.scale)
    except (KeyError, ValueError) as error:
        parser.error(str(error).strip("'\""))
    if args.workers < 2:
        parser.error(f"--workers must be at least 2 (against one process), got {args.workers}")
    print(
        f"| task | episodes | steps | 1 process (s) | {args.workers} workers (s) | speed-up "
        "| episodes identical |\n|---|---:|---:|---:|---:|---:|---|"
    )
    for task in tasks:
        print(measure(task, args.scale, args.workers), flush=True)


if __name__ == "__main__":
    main()
