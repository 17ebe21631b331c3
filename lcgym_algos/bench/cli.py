"""``lcgym-bench run | table | plot``.

lcgym-bench run --tasks boxclose,sweep --algos bc,lc-bc --seeds 5 --protocol cpu
lcgym-bench table --protocol cpu --format md
lcgym-bench plot --protocol cpu --out docs/results
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from lcgym_algos.bench.report import load_records, plot, render, summarise
from lcgym_algos.bench.runner import (
    ensure_datasets,
    load_protocol,
    make_jobs,
    run_local,
    run_ray,
)

ALL = "bc,lc-bc,lc-bc-reward,lc-bc-classifier,dp,lc-dp,lc-dp-reward,lc-dp-classifier"


def _run(args: argparse.Namespace) -> int:
    from lcgym_algos.cli import parse_overrides

    protocol = load_protocol(args.protocol)
    tasks = args.tasks.split(",")
    extra = parse_overrides(args.overrides)
    for task in tasks:
        ensure_datasets(task, protocol.dataset_scale, args.root)
    jobs = make_jobs(
        tasks,
        args.algos.split(","),
        range(args.seeds),
        args.protocol,
        args.out,
        args.root,
        extra,
        critics=args.critics,
    )
    print(f"{len(jobs)} runs to do under protocol {protocol.name!r}", flush=True)
    if args.executor == "ray":
        run_ray(jobs, args.ray_address)
    else:
        run_local(jobs, args.workers)
    return 0


def _table(args: argparse.Namespace) -> int:
    records = load_records(args.out, args.protocol)
    if not records:
        raise ValueError(f"no records of protocol {args.protocol!r} under {args.out}")
    text = render(summarise(records), args.format)
    if args.write:
        Path(args.write).write_text(text)
    print(text, end="")
    return 0


def _plot(args: argparse.Namespace) -> int:
    records = load_records(args.out, args.protocol)
    for path in plot(records, args.dest):
        print(path)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="lcgym-bench",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("run", help="train + evaluate every (task, algo, seed); resumable")
    p.add_argument("--tasks", default="boxclose,sweep")
    p.add_argument("--algos", default=ALL)
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--episodes", type=int, help="(set in the protocol file)")
    p.add_argument("--protocol", default="cpu", help="cpu, paper or a protocol TOML")
    p.add_argument("--executor", choices=("local", "ray"), default="local")
    p.add_argument("--workers", type=int, help="local processes (default: CPU cores)")
    p.add_argument("--ray-address", help="existing Ray cluster (default: start a local one)")
    p.add_argument("--root", help="Minari datasets folder")
    p.add_argument("--out", default="runs/bench")
    p.add_argument("--critics", help="shared folder of trained critics (default <out>/critics)")
    p.add_argument("overrides", nargs="*", help="extra config overrides key=value for every run")
    p.set_defaults(func=_run)
    for name, func in (("table", _table), ("plot", _plot)):
        p = sub.add_parser(name)
        p.add_argument("--protocol", default="cpu")
        p.add_argument("--out", default="runs/bench")
        if name == "table":
            p.add_argument("--format", choices=("md", "csv", "tex"), default="md")
            p.add_argument("--write", help="also write the table to this file")
        else:
            p.add_argument("--dest", default="docs/results")
        p.set_defaults(func=func)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (KeyError, ValueError, FileNotFoundError, ImportError) as err:
        parser.exit(2, f"lcgym-bench: error: {err}\n")


if __name__ == "__main__":
    sys.exit(main())
