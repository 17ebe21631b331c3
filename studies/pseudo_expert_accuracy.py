"""Expert accuracy of the pseudo-expert partitions of stored D_G datasets, without writing them.

    python studies/pseudo_expert_accuracy.py --root data/minari \
        lcgym/boxclose/general-v2 lcgym/boxclose/general-strict-v2 lcgym/sweep/general-v2

One line per dataset: the share of expert steps in it (the base rate) and, per N, the expert
accuracy of the partition (`lcgym pseudo-expert SRC --n N` keeps the same runs) and its steps.
With ``--by-behaviour``, a table per dataset of which behaviours fill each partition: their
share of its steps, their runs and how many of those runs come from an episode that succeeded.
"""

from __future__ import annotations

import argparse

from lcgym.core.task import get_task
from lcgym.data.collection import datasets_root
from lcgym.data.episodes import Episode
from lcgym.data.pseudo_expert import Run, pseudo_expert_partition
from lcgym.data.verify import read_episodes, read_metadata


def behaviour_table(names: list[str], episodes: list[Episode], parts: dict[int, list[Run]]) -> str:
    """Markdown: per behaviour and N, its share of the partition's steps, its runs, and of them
    the runs cut from an episode that succeeded."""
    lines = [
        "| behaviour | " + " | ".join(f"N={n}: steps, runs (from successes)" for n in parts) + " |",
        "|---|" + "---:|" * len(parts),
    ]
    for index, name in enumerate(names):
        cells = []
        for runs in parts.values():
            mine = [r for r in runs if episodes[r.episode].behaviour == index]
            share = sum(r.length for r in mine) / max(1, sum(r.length for r in runs))
            won = sum(episodes[r.episode].success for r in mine)
            cells.append(f"{100 * share:.1f}%, {len(mine)} ({won})")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("datasets", nargs="+", help="labelled lcgym/<task>/... dataset ids")
    parser.add_argument("--root", help="Minari datasets folder")
    parser.add_argument("--n", default="2,3,5,10", help="comma list of N")
    parser.add_argument("--by-behaviour", action="store_true", help="which behaviours fill them")
    args = parser.parse_args()
    ns = [int(n) for n in args.n.split(",")]
    for dataset_id in args.datasets:
        task = get_task(dataset_id.split("/")[1])
        root = datasets_root(args.root)
        _, episodes, _ = read_episodes(dataset_id, root)
        partitions = {n: pseudo_expert_partition(task, episodes, n) for n in ns}
        stats = [stat for _, _, stat in partitions.values()]
        cells = "; ".join(
            f"N={s.n} {100 * s.expert_accuracy:.1f}% of {s.kept_steps} steps" for s in stats
        )
        print(f"{dataset_id}: base rate {100 * stats[0].base_rate:.1f}%; {cells}", flush=True)
        if args.by_behaviour:
            names = read_metadata(dataset_id, root)["lcgym"]["behaviours"]
            runs = {n: part[1] for n, part in partitions.items()}
            print(behaviour_table(names, episodes, runs) + "\n", flush=True)


if __name__ == "__main__":
    main()
