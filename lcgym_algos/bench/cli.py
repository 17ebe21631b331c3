"""``lcgym bench run | table | plot | scarcity`` (also installed as ``lcgym-bench``).

lcgym bench run --tasks boxclose,sweep --algos bc,lc-bc --num-seeds 5 --protocol cpu
lcgym bench table --protocol cpu --format md
lcgym bench plot --protocol cpu --dest docs/results
lcgym bench run --tasks boxclose --algos bc,lc-bc --expert-fractions 0.05,0.1,0.25,0.5 ...
lcgym bench run --tasks boxclose,sweep --pseudo-expert 2,3,5,10 ...  # D_E from D_G (Table 4)
lcgym bench table --kind mixed --protocol cpu-v2 --out runs/bench
lcgym bench run --tasks boxclose,sweep --num-seeds 5 --dry-run   # what is left, in core-hours
lcgym bench run --tasks boxclose --algos bc --numerics reproducible  # same bits on any x86-64
lcgym bench run --tasks boxclose --algos edp --seed-list 2 --out runs/ablation alpha=0
lcgym bench scarcity --protocol cpu-v2 --out docs/results/bench --dest docs/results
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lcgym.cli import (
    Command,
    Parser,
    add_root_argument,
    check_at_least,
    parse_args,
    run_command,
    task_names,
)
from lcgym_algos.cli import add_numerics_argument
from lcgym_algos.registry import TABLES

BENCH_COMMANDS = {
    "run": "train + evaluate every (task, algo, seed); resumable",
    "table": "summary table of the records",
    "plot": "plots of the records",
    "scarcity": "data-scarcity curve: table and plot",
}
"""The subcommands of ``lcgym bench`` (:func:`add_bench_commands` adds exactly these)."""
TABLE_TITLES = {
    "il": "the paper's Table 1",
    "offline-rl": "the paper's Table 3",
    "mixed": "the paper's Table 4 (runs of --pseudo-expert N)",
}
"""How ``--kind`` help names each table of :data:`lcgym_algos.registry.TABLES`."""

if TYPE_CHECKING:
    from lcgym_algos.bench.runner import Job, Protocol


class _DeprecatedSeeds(argparse.Action):
    """``--seeds N``: the old name of ``--num-seeds N`` (still accepted, with a warning)."""

    def __call__(self, parser: Any, namespace: Any, values: Any, option: Any = None) -> None:
        print(f"{parser.prog}: warning: --seeds is deprecated; use --num-seeds", file=sys.stderr)
        setattr(namespace, self.dest, values)


def _names(text: str | None, default: list[str], what: str) -> list[str]:
    if text is None:
        return default
    names = [name.strip() for name in text.split(",") if name.strip()]
    if not names:
        raise ValueError(f"--{what} is empty")
    return names


def _fractions(text: str) -> list[float]:
    names = _names(text, [], "expert-fractions")
    try:
        return [float(x) for x in names]
    except ValueError:
        raise ValueError(f"--expert-fractions: not a comma list of numbers: {text!r}") from None


def _pseudo_experts(text: str | None) -> list[int]:
    if text is None:
        return []
    try:
        return [int(x) for x in _names(text, [], "pseudo-expert")]
    except ValueError:
        raise ValueError(f"--pseudo-expert: not a comma list of whole numbers: {text!r}") from None


def _seeds(args: argparse.Namespace) -> list[int]:
    """``--seed-list 2,4`` if given, else ``0 .. --num-seeds - 1``."""
    if args.seed_list is None:
        if args.num_seeds < 1:
            raise ValueError(f"--num-seeds must be at least 1, got {args.num_seeds}")
        return list(range(args.num_seeds))
    try:
        seeds = [int(x) for x in _names(args.seed_list, [], "seed-list")]
    except ValueError:
        raise ValueError(f"--seed-list: not a comma list of seeds: {args.seed_list!r}") from None
    if min(seeds) < 0 or len(set(seeds)) < len(seeds):
        raise ValueError(f"--seed-list: seeds must be distinct and >= 0, got {args.seed_list!r}")
    return seeds


def _run(args: argparse.Namespace) -> int:
    from lcgym.core.task import list_tasks
    from lcgym_algos import available_learners
    from lcgym_algos.bench.runner import (
        ensure_datasets,
        ensure_pseudo_expert,
        ensure_relabelled,
        ensure_tagged,
        load_protocol,
        make_jobs,
        run_local,
    )
    from lcgym_algos.cli import parse_overrides, use_numerics

    seeds = _seeds(args)
    if args.workers is not None:
        check_at_least(args.workers, 1, "--workers")
    check_at_least(args.eval_workers, 1, "--eval-workers")
    protocol = load_protocol(args.protocol)
    tasks = _names(args.tasks, [t.name for t in list_tasks()], "tasks")
    algos = _names(args.algos, available_learners(), "algos")
    extra = parse_overrides(args.overrides)
    jobs = make_jobs(
        tasks,
        algos,
        seeds,
        args.protocol,
        args.out,
        args.root,
        extra,
        critics=args.critics,
        expert_fractions=_fractions(args.expert_fractions),
        pseudo_experts=_pseudo_experts(args.pseudo_expert),
        label_rule=args.label_rule,
        eval_workers=args.eval_workers,
        general_tag=args.general_tag or "",
        pseudo_expert_span=args.pseudo_expert_span,
    )
    if args.dry_run:
        print(_plan(jobs, protocol), end="")
        return 0
    code = use_numerics(args, "bench")
    if code is not None:
        return code
    for task in tasks:
        ensure_datasets(task, protocol.dataset_scale, args.root)
        general = ensure_relabelled(task, args.label_rule, args.root)["general"]
        if args.general_tag:
            general = ensure_tagged(task, args.general_tag, args.root)
        for n in sorted({job.pseudo_expert for job in jobs if job.task == task} - {0}):
            # once, before the runs share it
            ensure_pseudo_expert(task, n, args.root, general, args.pseudo_expert_span)
    print(f"{len(jobs)} runs to do under protocol {protocol.name!r}", flush=True)
    if args.executor == "ray":
        from lcgym_algos.bench.runner import run_ray

        run_ray(jobs, args.ray_address)
    else:
        run_local(jobs, args.workers)
    return 0


def _plan(jobs: Sequence[Job], protocol: Protocol) -> str:
    """The runs still to do per (task, learner, D_E share or pseudo-expert N) and their
    core-hours from the protocol's ``[budget]`` (critic training not counted: it is cached
    across runs)."""
    groups = Counter((job.task, job.algo, job.expert_fraction, job.pseudo_expert) for job in jobs)
    lines = [
        f"{len(jobs)} runs to do under protocol {protocol.name!r}",
        "| task | learner | D_E share | runs | s / run | core-h |",
        "|---|---|---:|---:|---:|---:|",
    ]
    per_task: Counter[str] = Counter()
    unknown = set()
    for (task, algo, fraction, n), runs in sorted(groups.items()):
        seconds = protocol.seconds_per_run(algo)
        if seconds is None:
            unknown.add(algo)
            cost = hours = "–"
        else:
            per_task[task] += runs * seconds / 3600
            cost, hours = f"{seconds:.0f}", f"{runs * seconds / 3600:.2f}"
        share = f"N={n} partition" if n else f"{fraction:g}"
        lines.append(f"| {task} | {algo} | {share} | {runs} | {cost} | {hours} |")
    if len({job.task for job in jobs}) > 1:
        lines += [f"{task}: {hours:.2f} core-hours" for task, hours in sorted(per_task.items())]
    total = sum(per_task.values())
    lines.append(f"total: {total:.2f} core-hours, critics not counted (trained once per task)")
    if unknown:
        lines.append(f"no [budget] entry, not counted: {', '.join(sorted(unknown))}")
    return "\n".join(lines) + "\n"


def _table(args: argparse.Namespace) -> int:
    from lcgym_algos.bench.report import (
        load_records,
        offline_rl_comparisons,
        paired,
        provenance,
        render,
        render_paired,
        select_kind,
        summarise,
    )

    if args.kind == "mixed":
        return _mixed_table(args)
    records = select_kind(load_records(args.out, args.protocol), args.kind)
    if not records:
        raise ValueError(
            f"no records of protocol {args.protocol!r} (table {args.kind!r}) under {args.out}"
        )
    # Table 3 ranks every row of a column together; the others rank within a family
    text = render(summarise(records), args.format, by_family=args.kind != "offline-rl")
    if args.kind == "offline-rl":
        pairs = paired(records, offline_rl_comparisons({r["algo"] for r in records}))
        heading = "against LC-BC, or LC-DP for the diffusion family"
    else:
        pairs = paired(records)
        heading = "against the critic-free learner, then language vs reward / classifier"
    if args.format == "md" and pairs:
        text += f"\nPaired differences (same seeds; {heading}):\n\n"
        text += render_paired(pairs)
    if args.format == "md":
        text += "\n" + provenance(records)
    if args.write:
        kind = "" if args.kind == "all" else f", table {args.kind!r}"
        title = f"Results, protocol `{args.protocol}`{kind}"
        option = "" if args.kind == "all" else f" --kind {args.kind}"
        command = f"table --protocol {args.protocol} --out {args.out}{option} --write {args.write}"
        _write_page(args.write, title, command, text, args.protocol)
    _superseded_note(args.protocol)
    print(text, end="")
    return 0


def _mixed_table(args: argparse.Namespace) -> int:
    """``table --kind mixed``: the runs of ``run --pseudo-expert N`` beside the paper's Table 4."""
    from lcgym_algos.bench.report import load_mixed_records, mixed_table, provenance, select_kind

    if args.format != "md":
        raise ValueError(f"--kind mixed renders Markdown only, not --format {args.format}")
    records = select_kind(load_mixed_records(args.out, args.protocol), "mixed")
    if not records:
        raise ValueError(
            f"no pseudo-expert records of protocol {args.protocol!r} under {args.out} "
            "(run `lcgym bench run --pseudo-expert 2,3,5,10` first)"
        )
    text = mixed_table(records) + "\n" + provenance(records)
    if args.write:
        command = f"table --protocol {args.protocol} --out {args.out} --kind mixed"
        title = f"Mixed-quality data (pseudo-expert D_E), protocol `{args.protocol}`"
        _write_page(args.write, title, f"{command} --write {args.write}", text, args.protocol)
    _superseded_note(args.protocol)
    print(text, end="")
    return 0


READING = (
    "How to read this table (bold, n, †, ± std, the paired interval, Holm): "
    "[reading_tables.md](reading_tables.md)."
)
"""The line of every generated table page that links the page explaining its marks."""


def superseded_banner(protocol: str) -> str:
    """A Markdown banner for pages of a superseded protocol ('' for a current one)."""
    from lcgym_algos.bench.runner import load_protocol

    newer = load_protocol(protocol).superseded_by
    if not newer:
        return ""
    return (
        f"> **Superseded by protocol `{newer}`.** These are the records of protocol "
        f"`{protocol}`, kept for reference; the current results are under `{newer}` "
        f"([table_{newer}.md](table_{newer}.md), [README.md](README.md)).\n\n"
    )


def _superseded_note(protocol: str) -> None:
    from lcgym_algos.bench.runner import load_protocol

    newer = load_protocol(protocol).superseded_by
    if newer:
        print(f"note: protocol {protocol!r} is superseded by {newer!r}", file=sys.stderr)


def _write_page(path: str, title: str, command: str, text: str, protocol: str) -> None:
    """A generated table as a Markdown page: its title, a banner if its protocol is
    superseded, the command that wrote it and the link to how to read it."""
    Path(path).write_text(
        f"# {title}\n\n{superseded_banner(protocol)}Generated by `lcgym bench {command}`.\n\n"
        f"{READING}\n\n{text}"
    )


def _plot(args: argparse.Namespace) -> int:
    from lcgym_algos.bench.report import load_records, plot

    records = load_records(args.out, args.protocol)
    if not records:
        raise ValueError(f"no records of protocol {args.protocol!r} under {args.out}")
    for path in plot(records, args.dest):
        print(path)
    return 0


def _scarcity(args: argparse.Namespace) -> int:
    from lcgym_algos.bench.report import (
        load_scarcity_records,
        plot_scarcity,
        provenance,
        scarcity_table,
    )

    records = load_scarcity_records(args.out, args.protocol)
    if not any(r["expert_fraction"] < 1.0 for r in records):
        raise ValueError(
            f"no data-scarcity records of protocol {args.protocol!r} under {args.out} "
            "(run `lcgym bench run --expert-fractions 0.05,0.1,...` first)"
        )
    text = scarcity_table(records) + "\n" + provenance(records)
    if args.write:
        command = (
            f"scarcity --protocol {args.protocol} --out {args.out} --write {args.write} "
            f"--dest {args.dest}"
        )
        title = f"Data scarcity, protocol `{args.protocol}`"
        _write_page(args.write, title, command, text, args.protocol)
    _superseded_note(args.protocol)
    print(text, end="")
    print(plot_scarcity(records, args.dest))
    return 0


def add_bench_commands(parser: argparse.ArgumentParser) -> None:
    """The subcommands of ``lcgym bench`` / ``lcgym-bench``: :data:`BENCH_COMMANDS`."""
    from lcgym_algos.bench.runner import packaged_protocols

    protocols = packaged_protocols()
    protocol_help = (
        f"a packaged protocol ({', '.join(protocols)}) or a TOML file (cpu: superseded by cpu-v2)"
    )
    sub = parser.add_subparsers(dest="bench_command", required=True)
    p = sub.add_parser("run", help=BENCH_COMMANDS["run"], description=BENCH_COMMANDS["run"])
    p.add_argument("--tasks", help=f"comma list of {task_names()} (default: every one)")
    p.add_argument("--algos", help="comma list (default: every registered learner)")
    p.add_argument("--num-seeds", type=int, default=5, help="seeds 0 .. N-1")
    p.add_argument(
        "--seeds",
        dest="num_seeds",
        type=int,
        action=_DeprecatedSeeds,
        help="deprecated alias of --num-seeds",
    )
    p.add_argument("--seed-list", help="only these seeds, e.g. 2,4 (instead of --num-seeds)")
    p.add_argument("--protocol", default="cpu-v2", help=protocol_help)
    p.add_argument("--executor", choices=("local", "ray"), default="local", help="where runs run")
    p.add_argument("--workers", type=int, help="local processes (default: CPU cores)")
    p.add_argument("--ray-address", help="existing Ray cluster (default: start a local one)")
    p.add_argument(
        "--eval-workers",
        type=int,
        default=1,
        help="processes each run's evaluations spread over (the same records; default 1)",
    )
    add_numerics_argument(p)
    add_root_argument(p)
    p.add_argument("--out", default="runs/bench", help="bench folder (records, critics)")
    p.add_argument("--critics", help="shared folder of trained critics (default <out>/critics)")
    p.add_argument(
        "--expert-fractions",
        default="1",
        help="shares of the D_E episodes, e.g. 0.05,0.1,0.25,0.5,1 (data-scarcity curve)",
    )
    p.add_argument(
        "--pseudo-expert",
        help="comma list of N, e.g. 2,3,5,10: D_E is the pseudo-expert partition of N of D_G "
        "(runs of ≥ N good <A>; the paper's Table 4), built under --root if missing",
    )
    p.add_argument(
        "--pseudo-expert-span",
        default="episode",
        help="'episode': a partition's runs stay within an episode (default); 'stream': they "
        "go on across episodes in D_G's stored order",
    )
    p.add_argument(
        "--general-tag",
        help="D_G is the task's general-TAG-vN under --root (e.g. `lcgym subset "
        "lcgym/boxclose/general-v2 --behaviours ... --tag TAG`); D_E unchanged",
    )
    p.add_argument(
        "--label-rule",
        default="paper",
        help="label rule of the datasets (a task's rules: `lcgym list`); other than paper, "
        "D_E and D_G are relabelled into <kind>-<rule>-vN under --root if missing",
    )
    p.add_argument(
        "--dry-run",
        action="store_true",
        help="list the runs still to do and their core-hours from the protocol's [budget]",
    )
    p.add_argument("overrides", nargs="*", help="extra config overrides key=value for every run")
    p.set_defaults(func=_run)
    for name, func in (("table", _table), ("plot", _plot), ("scarcity", _scarcity)):
        text = BENCH_COMMANDS[name]
        p = sub.add_parser(name, help=text, description=text)
        p.add_argument("--protocol", default="cpu-v2", help=protocol_help)
        p.add_argument("--out", default="runs/bench", help="bench folder to read")
        if name == "table":
            p.add_argument(
                "--format", choices=("md", "csv", "tex"), default="md", help="table format"
            )
            p.add_argument(
                "--kind",
                choices=("all", *TABLES),
                default="all",
                help="all: every record; "
                + "; ".join(f"{kind}: {TABLE_TITLES.get(kind, kind)}" for kind in TABLES),
            )
        if name != "plot":
            p.add_argument("--write", help="also write the table to this file")
        if name != "table":
            p.add_argument("--dest", default="docs/results", help="folder for the plots")
        p.set_defaults(func=func)


BENCH = Command("benchmark harness: " + " | ".join(BENCH_COMMANDS), add_bench_commands)
"""``lcgym bench``, a plugin command (entry point ``lcgym.commands``: ``bench``)."""


def main(argv: Sequence[str] | None = None) -> int:
    """``lcgym-bench``: the same as ``lcgym bench``."""
    parser = Parser(prog="lcgym-bench", description=__doc__)
    add_bench_commands(parser)
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parse_args(parser, argv)
    args.argv = ["bench", *argv]  # the same as ``lcgym bench ...``
    return run_command(parser, args)


if __name__ == "__main__":
    sys.exit(main())
