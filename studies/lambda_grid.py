"""λ sensitivity of the language-critique methods: success vs the L_LC weight (paper's grid).

    python studies/lambda_grid.py --tasks boxclose --algos lc-bc --seeds 1 \
        --root data/minari --critics docs/results/bench/critics --write docs/results/lambda.md

``--expert-fraction F`` runs the grid on a share F of the D_E episodes (the data-scarcity setting,
paired with the scarcity runs of the critic-free learner at the same F); ``--pseudo-expert N`` on
the pseudo-expert partition of N of D_G instead (the paper's Table 4 setting, paired with the
critic-free learner's runs of ``lcgym bench run --pseudo-expert N`` in ``--bench``).

Each weight's runs go to ``<out>/lc_weight=<w>/`` (one JSON record per run, resumable, as
``lcgym-bench run``); critics come from the shared ``--critics`` folder, so every weight of a
(task, seed) scores against the same trained critic. Records of the main benchmark
(``--bench``) whose ``lc_weight`` is on the grid are reused instead of rerun.

The critic has its own random stream, so for one seed every weight shares the policy's
initialisation and batch order with the critic-free learner (BC for LC-BC-*, DP for LC-DP-*):
that learner's record of the same seed is the λ = 0 column (a paired design).
"""

from __future__ import annotations

import argparse
import math
from collections import defaultdict
from itertools import pairwise
from pathlib import Path

import scipy.stats

from lcgym_algos.bench import load_records, make_jobs, run_local
from lcgym_algos.bench.report import Paired, holm, load_mixed_records, load_scarcity_records
from lcgym_algos.bench.runner import ensure_pseudo_expert
from lcgym_algos.registry import learner_spec

GRID = (1.0, 1e-1, 1e-2, 1e-3, 1e-4)


def weight_dir(out: Path, weight: float) -> Path:
    return out / f"lc_weight={weight:g}"


def run_key(record: dict) -> tuple[str, str, int, float]:
    """(task, algo, seed, λ) of a record."""
    return record["task"], record["algo"], record["seed"], record["config"]["lc_weight"]


def at_partition(folder: Path, protocol: str, fraction: float, pseudo: int = 0) -> list[dict]:
    """The records under ``folder`` trained on a share ``fraction`` of the D_E episodes, or
    (``pseudo`` = N > 0) on the pseudo-expert partition of N."""
    if pseudo:
        runs = load_mixed_records(folder, protocol)
        return [r for r in runs if r["pseudo_expert"]["n"] == pseudo]
    if fraction == 1.0:
        return load_records(folder, protocol)
    return [r for r in load_scarcity_records(folder, protocol) if r["expert_fraction"] == fraction]


def collect(
    out: Path,
    bench: Path,
    protocol: str,
    grid: tuple[float, ...],
    fraction: float = 1.0,
    pseudo: int = 0,
) -> list[dict]:
    """Every record on the grid at the partition, once per run: the grid's own folders plus
    matching main-benchmark (or scarcity, or pseudo-expert) runs."""
    records = [
        r for w in grid for r in at_partition(weight_dir(out, w), protocol, fraction, pseudo)
    ]
    records += [
        r
        for r in at_partition(bench, protocol, fraction, pseudo)
        if r["config"].get("lc_weight") in grid
    ]
    return list({run_key(r): r for r in records}.values())


def lc_share(record: dict) -> float:
    """Mean over logged updates of λ·L_LC ÷ the total loss (how much of the objective L_LC is)."""
    weight = record["config"]["lc_weight"]
    rows = [r for r in record["history"] if "lc" in r and r.get("loss")]
    return sum(weight * r["lc"] / r["loss"] for r in rows) / len(rows) if rows else float("nan")


def share_table(records: list[dict]) -> str:
    """Markdown: per (task, algo, λ), the mean share of λ·L_LC in the objective over seeds."""
    shares: dict[tuple[str, str, float], list[float]] = defaultdict(list)
    for r in records:
        shares[(r["task"], r["algo"], r["config"]["lc_weight"])].append(lc_share(r))
    lines = ["| task | algo | λ | seeds | λ·L_LC ÷ loss |", "|---|---|---:|---:|---:|"]
    for (task, algo, weight), values in sorted(shares.items()):
        mean = sum(values) / len(values)
        lines.append(f"| {task} | {algo} | {weight:g} | {len(values)} | {100 * mean:.2f}% |")
    return "\n".join(lines) + "\n"


def paired_baseline(
    records: list[dict], bench: Path, protocol: str, fraction: float = 1.0, pseudo: int = 0
) -> list[dict]:
    """The critic-free learner's records of the same (task, seed, D_E partition), relabelled as
    λ = 0."""
    wanted = {(r["task"], r["algo"], r["seed"]) for r in records}
    runs = at_partition(bench, protocol, fraction, pseudo)
    base = {(r["task"], r["algo"], r["seed"]): r for r in runs}
    paired = []
    for task, algo, seed in sorted(wanted):
        record = base.get((task, learner_spec(algo).require("baseline"), seed))
        if record is not None:
            config = {**record["config"], "lc_weight": 0.0}
            paired.append({**record, "algo": algo, "config": config})
    return paired


def paired_table(records: list[dict], baseline: list[dict]) -> str:
    """Markdown: per (task, algo, λ), the per-seed success difference to λ = 0 (same seed), its
    paired-t interval, verdict and Holm-adjusted p over the table's rows of two seeds or more."""
    base = {(r["task"], r["algo"], r["seed"]): 100 * r["success"] for r in baseline}
    diffs: dict[tuple[str, str, float], list[float]] = defaultdict(list)
    for r in records:
        key = (r["task"], r["algo"], r["seed"])
        if key in base:
            diffs[(r["task"], r["algo"], r["config"]["lc_weight"])].append(
                100 * r["success"] - base[key]
            )
    rows = {key: Paired(key[0], key[1], "λ = 0", tuple(v)) for key, v in sorted(diffs.items())}
    testable = [key for key, row in rows.items() if len(row.differences) > 1]
    adjusted = dict(zip(testable, holm([rows[k].p_value for k in testable]), strict=True))
    lines = [
        "| task | algo | λ | seeds | mean Δ vs λ = 0 (points) | 95% CI (paired t) "
        "| seeds better / worse | verdict | p (Holm) |",
        "|---|---|---:|---:|---:|---:|---:|---|---:|",
    ]
    for (task, algo, weight), row in rows.items():
        values = row.differences
        better, worse = sum(v > 0 for v in values), sum(v < 0 for v in values)
        p = adjusted.get((task, algo, weight))
        lines.append(
            f"| {task} | {algo} | {weight:g} | {len(values)} | {row.mean:+.1f} | "
            f"{paired_interval(list(values))} | {better} / {worse} | {row.verdict} | "
            f"{'–' if p is None else f'{p:.3f}'} |"
        )
    return "\n".join(lines) + "\n"


def paired_interval(differences: list[float]) -> str:
    """95% t-interval of the mean paired difference; "–" below two seeds."""
    n = len(differences)
    if n < 2:
        return "–"
    mean = sum(differences) / n
    sd = math.sqrt(sum((d - mean) ** 2 for d in differences) / (n - 1))
    half = scipy.stats.t.ppf(0.975, n - 1) * sd / math.sqrt(n)
    return f"[{mean - half:+.1f}, {mean + half:+.1f}]"


def swing_table(records: list[dict]) -> str:
    """Markdown: mean |Δ success| between consecutive periodic evaluations of the same run."""
    swings: dict[tuple[str, str, float], list[float]] = defaultdict(list)
    for r in records:
        curve = [100 * h["success"] for h in r["history"] if "success" in h]
        key = (r["task"], r["algo"], r["config"]["lc_weight"])
        swings[key] += [abs(b - a) for a, b in pairwise(curve)]
    lines = [
        "| task | algo | λ | evaluation pairs | mean \\|Δ success\\| between evaluations |",
        "|---|---|---:|---:|---:|",
    ]
    for (task, algo, weight), values in sorted(swings.items()):
        if values:
            mean = sum(values) / len(values)
            lines.append(f"| {task} | {algo} | {weight:g} | {len(values)} | {mean:.1f} |")
    return "\n".join(lines) + "\n"


def table(records: list[dict], grid: tuple[float, ...]) -> str:
    """Markdown: one row per (task, algo), success mean ± std (n seeds) per λ."""
    cells: dict[tuple[str, str], dict[float, list[float]]] = defaultdict(lambda: defaultdict(list))
    for r in records:
        cells[(r["task"], r["algo"])][r["config"]["lc_weight"]].append(100 * r["success"])
    lines = [
        "| task | algo | "
        + " | ".join("λ = 0 (no critic)" if w == 0 else f"λ = {w:g}" for w in grid)
        + " |",
        "|---|---|" + "---:|" * len(grid),
    ]
    for (task, algo), by_weight in sorted(cells.items()):
        row = []
        for w in grid:
            values = by_weight.get(w, [])
            if not values:
                row.append("–")
                continue
            mean = sum(values) / len(values)
            std = math.sqrt(sum((v - mean) ** 2 for v in values) / len(values))
            row.append(f"{mean:.0f} ± {std:.0f} (n={len(values)})")
        lines.append(f"| {task} | {algo} | " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", default="boxclose")
    parser.add_argument("--algos", default="lc-bc")
    parser.add_argument("--weights", default=",".join(f"{w:g}" for w in GRID))
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--protocol", default="cpu")
    parser.add_argument("--root", help="Minari datasets folder")
    parser.add_argument("--out", type=Path, default=Path("docs/results/lambda"))
    parser.add_argument("--bench", type=Path, default=Path("docs/results/bench"))
    parser.add_argument("--critics", default="docs/results/bench/critics")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument(
        "--expert-fraction", type=float, default=1.0, help="share of the D_E episodes (default 1)"
    )
    parser.add_argument(
        "--pseudo-expert",
        type=int,
        default=0,
        help="N: D_E is the pseudo-expert partition of N of D_G (built under --root if missing)",
    )
    parser.add_argument("--table-only", action="store_true")
    parser.add_argument("--write", type=Path, help="also write the Markdown table here")
    args = parser.parse_args()
    grid = tuple(float(w) for w in args.weights.split(","))
    tasks, algos = args.tasks.split(","), args.algos.split(",")
    fraction, pseudo = args.expert_fraction, args.pseudo_expert
    if not args.table_only:
        done = collect(args.out, args.bench, args.protocol, grid, fraction, pseudo)
        done = {run_key(r) for r in done}
        for task in tasks if pseudo else ():
            ensure_pseudo_expert(task, pseudo, args.root)  # once, before the runs share it
        for weight in grid:
            jobs = make_jobs(
                tasks,
                algos,
                range(args.seeds),
                args.protocol,
                str(weight_dir(args.out, weight)),
                args.root,
                {"lc_weight": weight},
                critics=args.critics,
                expert_fractions=(fraction,),
                pseudo_experts=(pseudo,) if pseudo else (),
            )
            jobs = [j for j in jobs if (j.task, j.algo, j.seed, weight) not in done]
            print(f"λ = {weight:g}: {len(jobs)} runs to do", flush=True)
            run_local(jobs, args.workers)
    records = [
        r
        for r in collect(args.out, args.bench, args.protocol, grid, fraction, pseudo)
        if r["task"] in tasks and r["algo"] in algos
    ]
    baseline = paired_baseline(records, args.bench, args.protocol, fraction, pseudo)
    text = "\n".join(
        [
            table(baseline + records, (0.0, *grid)),
            paired_table(records, baseline),
            share_table(records),
            swing_table(baseline + records),
        ]
    )
    if args.write:
        args.write.write_text(text)
    print(text, end="")


if __name__ == "__main__":
    main()
