"""Write a task's datasets at its current version from an older version's episodes, relabelled
by today's label generator, without simulating: for a fix that changes labels only (BlockPush
v0 → v1: the 1 mm progress margin of its <A> rule).

    python scripts/upgrade_labels.py blockpush --from-version 0 --root data/minari \\
        --card datasets/blockpush.md

The older D_G must have been collected from the task's current recipe (the recipe recorded in
its metadata equals today's), so its episodes are the ones ``lcgym build`` would collect now;
relabelled (:func:`lcgym.data.relabel.relabelled`, deterministic given the episode) and
written by the build's own writer, they give the datasets and the card a fresh build gives,
except the card's build time. ``--out-root`` writes elsewhere (default: ``--root``). Bad input
gets one error line and exit code 2.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from lcgym.cli import run_command
from lcgym.core.task import get_task
from lcgym.data.card import render_card
from lcgym.data.collection import write_datasets
from lcgym.data.recipe import load_recipe
from lcgym.data.relabel import relabelled
from lcgym.data.verify import read_episodes


def upgrade(
    task_name: str,
    from_version: int,
    root: Path,
    out_root: Path,
    card: str = "<card>",
    scale: float = 1.0,
) -> tuple[dict[str, str], str]:
    """Write ``task``'s current-version datasets under ``out_root``; returns (ids, the card
    text, naming ``card`` as the build's ``--card`` path)."""
    task = get_task(task_name)
    source = f"lcgym/{task.name}/general-v{from_version}"
    if from_version == task.dataset_version and out_root == root:
        raise ValueError(f"{source} is already the current version; pass --out-root")
    if from_version < task.episodes_version:
        raise ValueError(
            f"{source} has other episodes than -v{task.dataset_version} (they changed in "
            f"-v{task.episodes_version}, docs/datasets.md); rebuild with `lcgym build {task.name}`"
        )
    recipe = load_recipe(task.name)
    recipe = recipe.scaled(scale) if scale != 1.0 else recipe
    dataset, episodes, _ = read_episodes(source, root)
    recorded = dataset.storage.metadata.get("lcgym", {}).get("recipe")
    if recorded != recipe.to_dict():
        raise ValueError(
            f"{source} was collected from another recipe than lcgym/data/recipes/"
            f"{task.name}.toml today; rebuild it with `lcgym build {task.name}`"
        )
    started = time.perf_counter()
    scaled = f" --scale {scale:g}" if scale != 1.0 else ""
    episodes = [relabelled(task.name, episode) for episode in episodes]
    ids = write_datasets(recipe, episodes, root=out_root)
    command = f"lcgym build {task.name}{scaled} --root {out_root} --quiet --card {card}"
    note = (
        f"The episodes of `{source}` relabelled by this version's label generator (`python "
        f"scripts/upgrade_labels.py {task.name} --from-version {from_version}{scaled}`, "
        f"{time.perf_counter() - started:.0f} s); `lcgym build` collects the same episodes."
    )
    text = render_card(recipe, episodes, command).replace(
        "\n\n## Sizes", f"\n\n{note}\n\n## Sizes", 1
    )
    return ids, text


def _upgrade(args: argparse.Namespace) -> int:
    root = Path(args.root)
    out_root = Path(args.out_root or root)
    card = args.card or "<card>"
    ids, text = upgrade(args.task, args.from_version, root, out_root, card, args.scale)
    if args.card:
        Path(args.card).write_text(text)
    print("wrote " + ", ".join(ids.values()))
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("task", help="a registered task, e.g. blockpush")
    parser.add_argument("--from-version", type=int, required=True, help="N of the older -vN")
    parser.add_argument("--root", help="Minari datasets folder (default: as lcgym's --root)")
    parser.add_argument("--out-root", help="where to write (default: --root)")
    parser.add_argument("--scale", type=float, default=1.0, help="the older build's --scale")
    parser.add_argument("--card", help="also write the dataset card (Markdown) to this path")
    parser.set_defaults(func=_upgrade)
    return run_command(parser, parser.parse_args())


if __name__ == "__main__":
    sys.exit(main())
