"""``lcgym list | build | show | demo``: the command line of the environment/data package."""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

from lcgym.core.task import get_task, list_tasks


def _cmd_list(args: argparse.Namespace) -> int:
    from lcgym.data.collection import datasets_root

    root = datasets_root(args.root)
    print(f"{'task':<10} {'env id':<22} {'obs':>4} {'act':>4} {'horizon':>7}  local datasets")
    for task in list_tasks():
        local = [k for k in ("expert", "general") if (root / task.dataset_id(k)).exists()]
        print(
            f"{task.name:<10} {task.env_id:<22} {task.obs_dim:>4} {task.act_dim:>4} "
            f"{task.horizon:>7}  {', '.join(local) or '-'}"
        )
    return 0


def _cmd_build(args: argparse.Namespace) -> int:
    from lcgym.data.card import render_card
    from lcgym.data.collection import build
    from lcgym.data.recipe import load_recipe

    recipe = load_recipe(args.recipe or args.task)
    if get_task(args.task).name != recipe.task:
        raise ValueError(f"recipe {args.recipe} is for task {recipe.task!r}, not {args.task!r}")
    if args.seed is not None:
        recipe = recipe.with_seed(args.seed)
    if args.scale != 1.0:
        recipe = recipe.scaled(args.scale)
    ids, episodes = build(recipe, root=args.root, overwrite=args.overwrite, progress=not args.quiet)
    command = "lcgym " + " ".join(shlex.quote(a) for a in args.argv)
    card = render_card(recipe, episodes, command)
    if args.card:
        Path(args.card).parent.mkdir(parents=True, exist_ok=True)
        Path(args.card).write_text(card)
    if not args.quiet:
        print(card)
    print("wrote " + ", ".join(ids.values()))
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    import json

    import minari

    from lcgym.data.card import LabelStats
    from lcgym.data.collection import datasets_root, use_datasets_root
    from lcgym.data.episodes import load_episodes

    with use_datasets_root(datasets_root(args.root)):
        dataset = minari.load_dataset(args.dataset)
        episodes = load_episodes(dataset)
    meta = dataset.storage.metadata
    task = get_task(meta["lcgym"]["task"]) if "lcgym" in meta else None
    print(f"{args.dataset}: {dataset.total_episodes} episodes, {dataset.total_steps} steps")
    print(
        json.dumps(
            {k: v for k, v in meta.items() if k in ("description", "requirements")}, indent=1
        )
    )
    if task is not None:
        stats = LabelStats.of(task, episodes)
        print(f"good <A>: {100 * stats.good_share:.1f}%  stages: {stats.stage_shares}")
    for text in episodes[0].labels[: args.labels]:
        print("  ", text)
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from lcgym.data.card import LabelStats
    from lcgym.data.collection import build
    from lcgym.data.recipe import load_recipe

    rows = []
    for name in args.tasks.split(","):
        recipe = load_recipe(name).scaled(args.scale)
        _, episodes = build(recipe, root=args.root, overwrite=True, progress=not args.quiet)
        task = get_task(name)
        for index, behaviour in enumerate(recipe.behaviours):
            own = [e for e in episodes if e.behaviour == index]
            stats = LabelStats.of(task, own)
            success = sum(e.success for e in own) / len(own)
            rows.append(
                (task.title, behaviour.name, len(own), stats.steps, success, stats.good_share)
            )
    header = ("task", "behaviour", "episodes", "steps", "success", "good <A>")
    print("\n{:<9} {:<13} {:>8} {:>6} {:>8} {:>9}".format(*header))
    for title, behaviour, n_eps, steps, success, good in rows:
        cells = (title, behaviour, n_eps, steps, f"{100 * success:.1f}%", f"{100 * good:.1f}%")
        print("{:<9} {:<13} {:>8} {:>6} {:>8} {:>9}".format(*cells))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="lcgym", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("list", help="registered tasks and which datasets exist locally")
    p.add_argument("--root", help="Minari datasets folder (default: $MINARI_DATASETS_PATH)")
    p.set_defaults(func=_cmd_list)

    p = sub.add_parser("build", help="collect and write lcgym/<task>/{expert,general}-v0")
    p.add_argument("task")
    p.add_argument("--recipe", help="recipe TOML (default: the task's packaged recipe)")
    p.add_argument("--scale", type=float, default=1.0, help="multiply every episode/step budget")
    p.add_argument("--seed", type=int, help="override the recipe's seed")
    p.add_argument("--root", help="Minari datasets folder (default: $MINARI_DATASETS_PATH)")
    p.add_argument("--overwrite", action="store_true", help="replace existing datasets")
    p.add_argument("--card", help="also write the dataset card (Markdown) to this path")
    p.add_argument("--quiet", action="store_true", help="no progress bars, no card on stdout")
    p.set_defaults(func=_cmd_build)

    p = sub.add_parser("show", help="summarise a labelled Minari dataset")
    p.add_argument("dataset", help="e.g. lcgym/boxclose/general-v0")
    p.add_argument("--root", help="Minari datasets folder (default: $MINARI_DATASETS_PATH)")
    p.add_argument("--labels", type=int, default=5, help="labels of the first episode to print")
    p.set_defaults(func=_cmd_show)

    p = sub.add_parser("demo", help="build small datasets and print per-behaviour results")
    p.add_argument("--tasks", default="boxclose,sweep")
    p.add_argument("--scale", type=float, default=0.02)
    p.add_argument("--root", default="data/minari")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; bad input (unknown task, existing dataset, bad recipe) exits with code 2."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = argv
    try:
        return int(args.func(args))
    except (KeyError, ValueError, FileExistsError, FileNotFoundError, ImportError) as err:
        parser.exit(2, f"lcgym: error: {err}\n")


if __name__ == "__main__":
    raise SystemExit(main())
