"""Numbers the results pages quote in prose, computed from the bench records.

    python bench/record_facts.py --protocol cpu-v2 --out docs/results/bench

Per learner on BoxClose + Sweep: the seeds per task, the whole runs (a cached critic, not
resumed: ``bench/budget.py``'s rule, since a resumed run's wall time is only the part after the
resume) and their wall-time range and mean. Then the BC family's budget at the seeds it has.
The pages' run-time ranges and seed counts come from this output, and
``tests/lcgym_algos/test_docs.py`` fails when a page and the records disagree.
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from budget import run_walls

from lcgym_algos.bench.report import load_records

TASKS = ("boxclose", "sweep")
BC_FAMILY = ("bc", "lc-bc-reward", "lc-bc-classifier", "lc-bc")
CRITIC_S = {"lc-bc-reward": 336, "lc-bc-classifier": 326, "lc-bc": 1160}
"""Critic training seconds per task (``bench/critic_report.py``; as in the protocol's budget)."""


def seeds(records: list[dict], tasks: tuple[str, ...] = TASKS) -> dict[str, dict[str, int]]:
    """{algo: {task: seeds}} of the main table's records (D_E share 1)."""
    found: dict[str, dict[str, set[int]]] = defaultdict(lambda: defaultdict(set))
    for record in records:
        if record["task"] in tasks:
            found[record["algo"]][record["task"]].add(int(record["seed"]))
    return {a: {t: len(s) for t, s in by.items()} for a, by in found.items()}


def walls(records: list[dict], algo: str, tasks: tuple[str, ...] = TASKS) -> list[float]:
    """Wall seconds of ``algo``'s whole runs on ``tasks``, sorted."""
    by = run_walls(records)
    return sorted(v for t in tasks for v in by.get((t, algo), []))


def bc_family_core_hours(records: list[dict]) -> tuple[float, float]:
    """(core-hours of the BC-family table of both tasks at the seeds it has, of them for the
    critics): per task and learner seeds × mean whole-run wall time, plus each critic once."""
    by = run_walls(records)
    counts = seeds(records)
    runs = sum(counts[a][t] * float(np.mean(by[t, a])) / 3600 for a in BC_FAMILY for t in TASKS)
    critics = sum(CRITIC_S.values()) * len(TASKS) / 3600
    return runs + critics, critics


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
