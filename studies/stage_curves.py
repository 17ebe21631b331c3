"""Two learners' evaluation curves seed by seed, and their paired endpoint difference.

    python studies/stage_curves.py edp dp --task boxclose --protocol cpu-v2 --out docs/results/bench

A thin command line over :func:`lcgym_algos.bench.curves.curves`, which says what the table
shows.
"""

from __future__ import annotations

import argparse

from lcgym.cli import run_command
from lcgym_algos.bench.curves import curves
from lcgym_algos.bench.report import load_records


def _report(args: argparse.Namespace) -> int:
    records = load_records(args.out, args.protocol)
    print(curves(records, args.task, (args.method, args.baseline)), end="")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("method", help="a learner, e.g. edp")
    parser.add_argument("baseline", help="the learner it is paired with, e.g. dp")
    parser.add_argument("--task", required=True)
    parser.add_argument("--protocol", default="cpu-v2")
    parser.add_argument("--out", default="docs/results/bench", help="bench folder")
    parser.set_defaults(func=_report)
    return run_command(parser, parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
