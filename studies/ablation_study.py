"""The paper's ablations (Table 5 left, the captioner tables) as paired runs against the full
critic, in the regime where the critique matters (issue 34 §3).

    python studies/ablation_study.py --root data/minari --out docs/results/ablations \
        --critics runs/critics --algos lc-bc-classifier --variants shuffled --seeds 5 --run
    python studies/ablation_study.py --out docs/results/ablations --algos lc-bc-classifier  # table

Each variant is one setting of the critic's ablation fields (``critic.components``,
``critic.shuffle_labels``, ``critic.train_on``, ``critic.finetune``; docs/algorithms.md), run
on BoxClose at a share ``--expert-fraction`` of D_E (10%: BC is weak there) at the learner's
``WEIGHTS`` λ, the weight of label_rule_study.py. The unablated runs and BC of the same seeds
are read from ``--base`` (the label-rule study's paper-rule records, same protocol, datasets,
D_E share and λ): the policy seed fixes the D_E subset, the initial weights and the batch
order, and the critic trains from its own stream, so a variant, the full critic and BC of one
seed form a paired design. Each variant's records lie in ``<out>/<variant>/records/``.

The table: success per (learner, variant) (mean ± population std over seeds, ddof = 0), the
critic's held-out report (<A> balanced accuracy, gradient cosine at σ = 0.1) from its record,
and the paired differences variant − full critic and variant − BC (95% paired-t interval,
ddof = 1; Holm over all rows).
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path
from typing import Any

from lcgym_algos.bench import make_jobs
from lcgym_algos.bench.report import (
    Paired,
    critic_cells,
    render_paired,
    success_cell,
    wall_time_line,
)
from lcgym_algos.bench.runner import load_protocol, run_critics_first

TASK = "boxclose"
WEIGHTS = {"lc-bc-reward": 0.1, "lc-bc-classifier": 0.1, "lc-bc": 0.1}
"""λ per learner: the label-rule study's (docs/results/label_quality.md), where issue 34 §2
found the critique to matter; the base records are at these weights."""

COMPONENTS = ("T", "A", "M", "TA", "TM", "AM")
VARIANTS: dict[str, dict[str, Any]] = {
    "shuffled": {"critic.shuffle_labels": True},
    "expert-only": {"critic.train_on": "expert"},
    "expert-only-equal": {"critic.train_on": "expert"},  # + the full critic's updates
    **{f"parts-{c}": {"critic.components": c} for c in COMPONENTS},
    "projector-only": {"critic.finetune": "projector"},
    "off-the-shelf": {"critic.finetune": "none"},
}
"""Variant name → critic overrides (each the paper's control or ablation; docs/algorithms.md,
"The paper's ablations as critic fields")."""

EQUAL_UPDATES = ("expert-only-equal",)
"""Variants that also train for the full critic's planned updates (``critic.steps``), so that
they differ from it in their data alone: by its epochs an expert-only critic trains on ~1% of
D_G's rows for ~1% of the full critic's updates."""


def records(folder: Path, protocol: str, algo: str, fraction: float) -> dict[int, dict]:
    """seed → record of one learner under ``folder`` at the D_E share ``fraction``."""
    base = folder / "records" / load_protocol(protocol).name / TASK / algo / f"expert{fraction:g}"
    runs = [json.loads(p.read_text()) for p in sorted(base.glob("seed*.json"))]
    return {r["seed"]: r for r in runs}


def _training(record: dict) -> dict:
    """The training summary of a record's critic (planned and stopped-at updates), or {}."""
    return ((record.get("critic") or {}).get("report") or {}).get("training") or {}


def updates_cell(runs: dict[int, dict]) -> str:
    """The updates the runs' critics trained (``stopped_at``): one number where they share
    it, ``min–max`` over per-seed critics, ``–`` where no record says."""
    stopped = sorted({_training(r)["stopped_at"] for r in runs.values() if _training(r)})
    if not stopped:
        return "–"
    return f"{stopped[0]:,}" if len(stopped) == 1 else f"{stopped[0]:,}–{stopped[-1]:,}"


def full_updates(full: dict[int, dict], algo: str) -> int:
    """The planned updates of the full critic behind ``full`` (its records' critic report;
    every seed reuses one cached critic)."""
    if not full:
        raise ValueError(f"--base has no full-critic records of {algo} to match the updates of")
    planned = {_training(r).get("planned_steps") for r in full.values()}
    if len(planned) != 1 or None in planned:
        raise ValueError(
            f"--base: {algo}'s full-critic records give {len(planned)} planned critic updates "
            f"({sorted(planned)}); an equal-updates variant needs exactly one"
        )
    return planned.pop()


def overrides(args: argparse.Namespace, algo: str, name: str) -> dict[str, Any]:
    """The config overrides of ``algo``'s ``name`` runs: its λ and the variant's critic fields,
    for :data:`EQUAL_UPDATES` also ``critic.steps`` of the full critic (from ``--base``)."""
    fields = {"lc_weight": WEIGHTS[algo], **VARIANTS[name]}
    if name in EQUAL_UPDATES:
        full = records(args.base, args.protocol, algo, args.expert_fraction)
        fields["critic.steps"] = full_updates(full, algo)
    return fields


def run(args: argparse.Namespace, algos: list[str], variants: list[str]) -> None:
    """The missing runs; first one seed of every (learner, variant), so that two workers train
    two different critics side by side (the other seeds then reuse the cache)."""
    jobs = []
    for algo in algos:
        for name in variants:
            jobs += make_jobs(
                [TASK], [algo], range(args.seeds), args.protocol, str(args.out / name),
                args.root, overrides(args, algo, name), critics=args.critics,
                expert_fractions=[args.expert_fraction],
            )  # fmt: skip
    print(f"{len(jobs)} runs to do", flush=True)
    run_critics_first(jobs, args.workers)


def _row(algo: str, name: str, runs: dict[int, dict]) -> str:
    cells = critic_cells(runs.values(), ("a_balanced_accuracy", "cosine"))
    return (
        f"| {algo} | {name} | {len(runs)} | {success_cell(runs.values())} | {cells} "
        f"| {updates_cell(runs)} |"
    )


def _paired(a: dict[int, dict], b: dict[int, dict], method: str, baseline: str) -> list[Paired]:
    seeds = sorted(set(a) & set(b))
    diffs = tuple(100 * (a[s]["success"] - b[s]["success"]) for s in seeds)
    return [Paired(TASK, method, baseline, diffs)] if seeds else []


def table(args: argparse.Namespace, algos: list[str], variants: list[str]) -> str:
    """Markdown: success and critic report per (learner, variant), then the paired rows."""
    bc = records(args.base, args.protocol, "bc", args.expert_fraction)
    lines = [
        f"BoxClose at {100 * args.expert_fraction:g}% of D_E, protocol {args.protocol}; "
        f"BC {success_cell(bc.values())} (n={len(bc)}).",
        "",
        "| learner | critic | n | success (%) | <A> bal. acc. | cos @0.1 | critic updates |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    rows: list[Paired] = []
    for algo in algos:
        full = records(args.base, args.protocol, algo, args.expert_fraction)
        lines.append(_row(algo, "full", full))
        rows += _paired(full, bc, f"{algo} (full)", "bc")
        for name in variants:
            runs = records(args.out / name, args.protocol, algo, args.expert_fraction)
            if not runs:
                continue
            lines.append(_row(algo, name, runs))
            rows += _paired(runs, full, f"{algo} ({name})", f"{algo} (full)")
            rows += _paired(runs, bc, f"{algo} ({name})", "bc")
    lines += ["", render_paired(rows).rstrip("\n")]  # Holm over all of its rows
    return "\n".join(lines) + "\n"


def wall_times(args: argparse.Namespace, algos: list[str], variants: list[str]) -> str:
    """Measured seconds of the variants' runs (a critic trains inside its first run)."""
    seconds: dict[str, list[float]] = defaultdict(list)
    for algo in algos:
        for name in variants:
            runs = records(args.out / name, args.protocol, algo, args.expert_fraction)
            seconds[f"{algo} ({name})"] += [r["wall_time_s"] for r in runs.values()]
    return wall_time_line(seconds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--protocol", default="cpu-v2")
    parser.add_argument("--root", help="Minari datasets folder")
    parser.add_argument("--out", type=Path, default=Path("docs/results/ablations"))
    parser.add_argument(
        "--base",
        type=Path,
        default=Path("docs/results/label_quality"),
        help="folder of the unablated runs and BC (the label-rule study's)",
    )
    parser.add_argument("--critics", help="shared critic cache (default <out>/<variant>/critics)")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--expert-fraction", type=float, default=0.1)
    parser.add_argument("--algos", default="lc-bc-classifier", help="comma list of LC learners")
    parser.add_argument("--variants", default=",".join(VARIANTS), help="comma list")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--run", action="store_true", help="train the missing runs first")
    args = parser.parse_args()
    algos = [a for a in args.algos.split(",") if a]
    variants = [v for v in args.variants.split(",") if v]
    for given, known, what in ((algos, WEIGHTS, "algos"), (variants, VARIANTS, "variants")):
        unknown = sorted(set(given) - set(known))
        if unknown:
            parser.error(f"--{what}: unknown {', '.join(unknown)}; known: {', '.join(known)}")
    if args.run:
        try:
            run(args, algos, variants)
        except ValueError as error:  # a variant the learner's critic has no such field for
            parser.error(str(error))
    print(table(args, algos, variants) + "\n" + wall_times(args, algos, variants), end="")


if __name__ == "__main__":
    main()
