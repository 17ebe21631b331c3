"""Numbers the results pages quote in prose, computed from the bench records.

    python studies/record_facts.py --protocol cpu-v2 --out docs/results/bench

Per learner on BoxClose + Sweep: the seeds per task, the whole runs (a cached critic, not
resumed: ``studies/budget.py``'s rule, since a resumed run's wall time is only the part after the
resume) and their wall-time range and mean. Then the BC family's budget at the seeds it has.
The pages' run-time ranges and seed counts come from this output, and
``tests/lcgym_algos/test_docs.py`` fails when a page and the records disagree.
"""

from __future__ import annotations

import argparse

import numpy as np

from lcgym_algos.bench.budget import TASKS, bc_family_core_hours, seeds, walls
from lcgym_algos.bench.report import load_records


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--protocol", default="cpu-v2")
    parser.add_argument("--out", default="docs/results/bench")
    args = parser.parse_args()
    records = load_records(args.out, args.protocol)
    counts = seeds(records)
    print("| learner | seeds (BoxClose / Sweep) | whole runs | wall s (min–max) | mean s |")
    print("|---|---|---:|---|---:|")
    for algo in sorted(counts):
        per_task = " / ".join(str(counts[algo].get(t, 0)) for t in TASKS)
        values = walls(records, algo)
        if values:
            span = f"{values[0]:.0f}–{values[-1]:.0f}"
            print(f"| {algo} | {per_task} | {len(values)} | {span} | {np.mean(values):.0f} |")
        else:
            print(f"| {algo} | {per_task} | 0 | – | – |")
    total, critics = bc_family_core_hours(records)
    print(
        f"\nBC-family table, both tasks, at its seeds: {total:.2f} core-h ({critics:.2f} critics)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
