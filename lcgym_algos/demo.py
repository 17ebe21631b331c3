"""The main job on a small default: build BoxClose datasets, train BC and LC-BC, evaluate.

    lcgym demo [--tasks boxclose] [--scale 0.05] [--episodes 20] [--root DIR] [--overwrite]
    lcgym demo --data-only [--tasks boxclose,sweep]   # datasets + per-behaviour table only

(``lcgym-demo`` is the same command.) CPU-sized settings (every reduction from the paper's
protocol is listed in ``DEMO``): 5% of the dataset recipe, 1000 policy updates, a ``tiny``
captioner trained for 300 + 300 updates. Each success rate is printed with its 95% Wilson
interval over the evaluation episodes, and LC-BC - BC with its 95% interval (Newcombe's hybrid
score method): at 20 episodes a difference of 10 points is well inside it. The demo builds
its small datasets in ``--root``; datasets there that another recipe built (e.g. full-size
ones) are replaced only with ``--overwrite``, while its own earlier datasets are reused.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from lcgym.cli import Command, Parser, add_root_argument, parse_args, run_command, show_progress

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


Z95 = 1.959963984540054
"""The standard normal's 97.5% quantile: two-sided 95% intervals."""


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a success rate ``successes / n`` (good at small ``n`` and at
    rates near 0 or 1, where the normal approximation fails)."""
    if n < 1:
        raise ValueError("n must be at least 1")
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * (p * (1 - p) / n + z * z / (4 * n * n)) ** 0.5
    return max(0.0, centre - half), min(1.0, centre + half)


def difference_interval(
    a: tuple[int, int], b: tuple[int, int], z: float = Z95
) -> tuple[float, float, float]:
    """``rate(a) - rate(b)`` and its 95% interval by Newcombe's hybrid score method (his
    method 10: the two Wilson intervals combined), for ``(successes, n)`` pairs."""
    pa, pb = a[0] / a[1], b[0] / b[1]
    la, ua = wilson_interval(*a, z=z)
    lb, ub = wilson_interval(*b, z=z)
    d = pa - pb
    return (
        d,
        d - ((pa - la) ** 2 + (ub - pb) ** 2) ** 0.5,
        d + ((ua - pa) ** 2 + (pb - lb) ** 2) ** 0.5,
    )


def comparison_lines(rows: Sequence[tuple[str, int, int]]) -> list[str]:
    """Each learner after the first against the first: the difference of success rates in
    points with its 95% interval, and whether that interval settles the sign."""
    (base, base_k, base_n), lines = rows[0], []
    for name, k, n in rows[1:]:
        d, low, high = difference_interval((k, n), (base_k, base_n))
        verdict = (
            "the interval includes 0: undecided, within evaluation noise at this size"
            if low <= 0 <= high
            else "the interval excludes 0 (evaluation noise only; one training seed)"
        )
        lines.append(
            f"{name} - {base}: {100 * d:+.1f} points, 95% interval "
            f"[{100 * low:+.1f}, {100 * high:+.1f}] (Newcombe): {verdict}"
        )
    return lines


def _canonical(data: Any) -> str:
    return json.dumps(data, sort_keys=True, default=list)


def demo_datasets(
    task: str, scale: float, root: str, overwrite: bool = False, progress: bool = False
) -> list[Any]:
    """The task's recipe × ``scale`` as datasets in ``root``: reused when this recipe and this
    code built them, rebuilt when only the code changed; episodes of D_G are returned."""
    import minari

    from lcgym.core.task import get_task
    from lcgym.data import build, load_episodes, load_recipe, use_datasets_root
    from lcgym.data.collection import code_digest

    spec = get_task(task)
    recipe = load_recipe(spec.name).scaled(scale)
    base = Path(root).resolve()
    general = spec.dataset_id("general")
    if not overwrite and (base / general).exists():
        with use_datasets_root(base):
            dataset = minari.load_dataset(general)
        meta = dataset.storage.metadata.get("lcgym", {})
        if _canonical(meta.get("recipe")) != _canonical(recipe.to_dict()):
            raise FileExistsError(
                f"{general} under {base} was built from another recipe; the demo replaces it "
                "only with --overwrite (or give another --root)"
            )
        if meta.get("code") == code_digest():
            with use_datasets_root(base):
                return load_episodes(general)
        overwrite = True
    _, episodes = build(recipe, root=base, overwrite=overwrite, progress=progress)
    return episodes


def data_table(
    tasks: Sequence[str], scale: float, root: str, overwrite: bool, progress: bool
) -> str:
    """Per-behaviour episodes, steps, success and good-<A> share of each task's demo datasets."""
    from lcgym.core.task import get_task
    from lcgym.data import LabelStats, load_recipe

    rows = []
    for name in tasks:
        task = get_task(name)
        episodes = demo_datasets(task.name, scale, root, overwrite, progress)
        for index, behaviour in enumerate(load_recipe(task.name).behaviours):
            own = [e for e in episodes if e.behaviour == index]
            if not own:
                continue
            stats = LabelStats.of(task, own)
            success = sum(e.success for e in own) / len(own)
            rows.append(
                (task.title, behaviour.name, len(own), stats.steps, success, stats.good_share)
            )
    line = "{:<9} {:<13} {:>8} {:>6} {:>8} {:>9}"
    lines = ["", line.format("task", "behaviour", "episodes", "steps", "success", "good <A>")]
    for title, behaviour, n_eps, steps, success, good in rows:
        lines.append(
            line.format(
                title, behaviour, n_eps, steps, f"{100 * success:.1f}%", f"{100 * good:.1f}%"
            )
        )
    return "\n".join(lines)


def run_demo(args: argparse.Namespace) -> int:
    """``lcgym demo``: the main job (or ``--data-only``: the per-behaviour data table)."""
    tasks = [t.strip() for t in args.tasks.split(",") if t.strip()]
    if not tasks:
        raise ValueError("--tasks is empty")
    if args.scale <= 0 or args.episodes < 1:
        raise ValueError("--scale must be positive and --episodes at least 1")
    progress = show_progress(args.quiet)
    if args.data_only:
        print(data_table(tasks, args.scale, args.root, args.overwrite, progress))
        return 0
    import numpy as np
    import torch

    from lcgym_algos import evaluate, load_task_data, make_learner, success_rate

    torch.set_num_threads(1)
    for task in tasks:
        demo_datasets(task, args.scale, args.root, args.overwrite, progress)
        expert = load_task_data(task, "expert", args.root)
        general = load_task_data(task, "general", args.root)
        rows = []
        for name, overrides in DEMO.items():
            started = time.perf_counter()
            learner = make_learner(name, task=task, seed=args.seed, device="cpu", **overrides)
            learner.fit(expert, general, progress=progress)
            records = evaluate(learner, episodes=args.episodes)
            seconds = time.perf_counter() - started
            length = float(np.mean([r.length for r in records]))
            successes = round(success_rate(records) * len(records))
            rows.append((name, successes, len(records), length, seconds))
        print(
            f"\n{learner.task.name}: D_E {len(expert)} steps, D_G {len(general)} steps, "
            f"{args.episodes} evaluation episodes (seeds 10^9 ...), learner seed {args.seed}"
        )
        print(
            f"{'algorithm':<10} {'success':>8} {'95% interval':>14} {'mean length':>12} "
            f"{'train+eval s':>13}"
        )
        for name, k, n, length, seconds in rows:
            low, high = wilson_interval(k, n)
            interval = f"[{100 * low:.1f}, {100 * high:.1f}]"
            print(
                f"{name:<10} {100 * k / n:>7.1f}% {interval:>14} {length:>12.1f} {seconds:>13.0f}"
            )
        for line in comparison_lines([(name, k, n) for name, k, n, *_ in rows]):
            print(line)
        print(
            "(Wilson intervals over the evaluation episodes; they leave out the spread between "
            "training seeds, which `lcgym bench` measures over 5-10 seeds)"
        )
    return 0


def add_demo_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``lcgym demo`` / ``lcgym-demo``."""
    parser.add_argument(
        "--tasks", "--task", default="boxclose", help="comma list of tasks (default boxclose)"
    )
    parser.add_argument("--scale", type=float, default=0.05, help="dataset recipe scale")
    parser.add_argument("--episodes", type=int, default=20, help="evaluation episodes")
    add_root_argument(parser)
    parser.add_argument("--seed", type=int, default=0, help="learner seed")
    parser.add_argument(
        "--overwrite", action="store_true", help="replace datasets another recipe built"
    )
    parser.add_argument(
        "--data-only", action="store_true", help="build the datasets, print the data table only"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.set_defaults(func=run_demo)


DEMO_COMMAND = Command(
    "the main job: small BoxClose datasets, BC vs LC-BC (--data-only: data table)",
    add_demo_arguments,
)
"""``lcgym demo``, a plugin command (entry point ``lcgym.commands``: ``demo``)."""


def main(argv: Sequence[str] | None = None) -> int:
    """``lcgym-demo``: the same as ``lcgym demo``."""
    parser = Parser(prog="lcgym-demo", description=__doc__)
    add_demo_arguments(parser)
    return run_command(parser, parse_args(parser, argv))


if __name__ == "__main__":
    raise SystemExit(main())
