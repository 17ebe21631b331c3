"""The measured cost of a protocol's runs, from its records: the budget line of a protocol file.

    python studies/budget.py --protocol cpu-v2 --out docs/results/bench --seeds bc=10,lc-bc=5
    python studies/budget.py --protocol cpu-v2 --out docs/results/mixed --kind mixed --since ef42427

Per (task, learner): runs, mean wall seconds per run (``record["wall_time_s"]``: training +
evaluations; runs with a cached critic and not resumed from a checkpoint, since a resumed
run's wall time is only the part after the resume), plus the critics' training seconds given with
``--critic-s`` (measured by ``studies/critic_report.py``; once per task and critic). The total
is the core-hours of the full table at the given seeds per learner (learners not listed:
``--default-seeds``), each run on one core. ``--kind mixed`` reads the pseudo-expert runs
(``bench run --pseudo-expert``); ``--since COMMIT`` keeps the records of that commit and its
descendants (the cost of today's code).
"""

from __future__ import annotations

import argparse

import numpy as np

from lcgym_algos.bench.budget import run_walls, since
from lcgym_algos.bench.report import load_mixed_records, load_records


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--protocol", default="cpu-v2")
    parser.add_argument("--out", default="docs/results/bench")
    parser.add_argument("--seeds", default="", help="seeds per learner, e.g. bc=10,lc-bc=5")
    parser.add_argument("--default-seeds", type=int, default=5)
    parser.add_argument("--critic-s", default="", help="critic training s, e.g. reward=335")
    parser.add_argument("--kind", choices=("main", "mixed"), default="main", help="which runs")
    parser.add_argument("--since", help="only records of this commit and its descendants")
    args = parser.parse_args()
    seeds = {k: int(v) for k, v in (x.split("=") for x in args.seeds.split(",") if x)}
    critic_s = {k: float(v) for k, v in (x.split("=") for x in args.critic_s.split(",") if x)}
    load = load_mixed_records if args.kind == "mixed" else load_records
    records = load(args.out, args.protocol)
    if args.since:
        try:
            records = since(records, args.since)
        except ValueError as err:
            parser.error(str(err))
    if not records:
        raise SystemExit(f"no records of {args.protocol!r} under {args.out}")
    walls = run_walls(records)
    total = 0.0
    print("| task | learner | runs | s / run (mean) | seeds planned | core-h |")
    print("|---|---|---:|---:|---:|---:|")
    for (task, algo), values in sorted(walls.items()):
        n = seeds.get(algo, args.default_seeds)
        hours = n * float(np.mean(values)) / 3600
        total += hours
        print(f"| {task} | {algo} | {len(values)} | {np.mean(values):.0f} | {n} | {hours:.2f} |")
    tasks = {task for task, _ in walls}
    critics = sum(critic_s.values()) * len(tasks) / 3600
    print(f"\ncritics (once per task): {critics:.2f} core-h; total {total + critics:.2f} core-h")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
