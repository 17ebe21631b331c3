"""Expert accuracy of the pseudo-expert partitions of stored D_G datasets, without writing them.

    python studies/pseudo_expert_accuracy.py --root data/minari \
        lcgym/boxclose/general-v2 lcgym/boxclose/general-strict-v2 lcgym/sweep/general-v2

One line per dataset: the share of expert steps in it (the base rate) and, per N, the expert
accuracy of the partition (`lcgym pseudo-expert SRC --n N` keeps the same runs) and its steps.
"""

from __future__ import annotations

import argparse

from lcgym.core.task import get_task
from lcgym.data.collection import datasets_root
from lcgym.data.pseudo_expert import pseudo_expert_partition
from lcgym.data.verify import read_episodes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("datasets", nargs="+", help="labelled lcgym/<task>/... dataset ids")
    parser.add_argument("--root", help="Minari datasets folder")
    parser.add_argument("--n", default="2,3,5,10", help="comma list of N")
    args = parser.parse_args()
    ns = [int(n) for n in args.n.split(",")]
    for dataset_id in args.datasets:
        task = get_task(dataset_id.split("/")[1])
        _, episodes, _ = read_episodes(dataset_id, datasets_root(args.root))
        parts = [pseudo_expert_partition(task, episodes, n)[2] for n in ns]
        cells = "; ".join(
            f"N={s.n} {100 * s.expert_accuracy:.1f}% of {s.kept_steps} steps" for s in parts
        )
        print(f"{dataset_id}: base rate {100 * parts[0].base_rate:.1f}%; {cells}", flush=True)


if __name__ == "__main__":
    main()
