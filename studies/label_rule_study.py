"""Does label quality change what the critique does? The paper rule vs a stricter <A> rule.

    python studies/label_rule_study.py --root data/minari --out docs/results/label_quality \
        --critics runs/critics --seeds 5 --run          # train what is missing (resumable)
    python studies/label_rule_study.py --out docs/results/label_quality --seeds 5   # table

Each LC learner trains on BoxClose at a share ``--expert-fraction`` of D_E (10%: BC is weak
there) once with the datasets as built (the paper's label rule) and once with the same
datasets relabelled by the task's ``strict`` rule (``lcgym bench run --label-rule strict``;
same observations and actions, so only the labels, hence the critic, differ). The policy seed
fixes the D_E subset, the initial weights and the batch order, and the critic has its own
stream: the two rules and BC of one seed form a paired design. λ is each critic's weight
where issue 34 §2 found the critique to matter (``WEIGHTS``), not the paper's, at which the
term is a 1-5% correction on this task.

The table: success per rule (mean ± population std over seeds, ddof = 0), the paired
difference strict − paper and each rule − BC (95% paired-t interval, ddof = 1; Holm over all
rows), and each critic's held-out report (<A> base rate, balanced accuracy, gradient cosine
at σ = 0.1) from its record.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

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
RULES = ("paper", "strict")
WEIGHTS = {"lc-bc-reward": 0.1, "lc-bc-classifier": 0.1, "lc-bc": 0.1}
"""λ per learner: 100× (reward), 1000× (classifier), 10× (captioner) the paper's λ, the
weights of issue 34 §2's best paired results (docs/results/lambda_scarce.md)."""


def record_files(out: Path, protocol: str, algo: str, fraction: float, rule: str) -> list[Path]:
    folder = Path(out) / "records" / load_protocol(protocol).name / TASK / algo
    folder = folder / f"expert{fraction:g}"
    if rule != "paper":
        folder = folder / f"rule-{rule}"
    return sorted(folder.glob("seed*.json"))


def load(out: Path, protocol: str, algo: str, fraction: float, rule: str) -> dict[int, dict]:
    """seed → record of one (learner, rule)."""
    records = [json.loads(p.read_text()) for p in record_files(out, protocol, algo, fraction, rule)]
    return {r["seed"]: r for r in records}


def run(args: argparse.Namespace, algos: list[str]) -> None:
    """The missing runs; first one seed of every (learner, rule), whose runs train the four
    critics side by side (each once: the other seeds wait for the cache, never train it)."""
    jobs = []
    for algo in algos:
        for rule in RULES:
            jobs += make_jobs(
                [TASK], [algo], range(args.seeds), args.protocol, args.out, args.root,
                {"lc_weight": WEIGHTS[algo]}, critics=args.critics,
                expert_fractions=[args.expert_fraction], label_rule=rule,
            )  # fmt: skip
    jobs += make_jobs([TASK], ["bc"], range(args.seeds), args.protocol, args.out, args.root,
                      critics=args.critics, expert_fractions=[args.expert_fraction])  # fmt: skip
    print(f"{len(jobs)} runs to do", flush=True)
    run_critics_first(jobs, args.workers)


def table(args: argparse.Namespace, algos: list[str]) -> str:
    bc = load(args.out, args.protocol, "bc", args.expert_fraction, "paper")
    lines = [
        f"BoxClose at {100 * args.expert_fraction:g}% of D_E, protocol {args.protocol}; "
        f"BC {success_cell(bc.values())} (n={len(bc)}).",
        "",
        "| learner | λ | rule | n | success (%) | held-out <A> base rate | <A> bal. acc. "
        "| cos @0.1 |",
        "|---|---:|---|---:|---:|---:|---:|---:|",
    ]
    rows: list[Paired] = []
    for algo in algos:
        by_rule = {rule: load(args.out, args.protocol, algo, args.expert_fraction, rule)
                   for rule in RULES}  # fmt: skip
        for rule, runs in by_rule.items():
            cells = critic_cells(runs.values(), ("a_base_rate", "a_balanced_accuracy", "cosine"))
            lines.append(
                f"| {algo} | {WEIGHTS[algo]:g} | {rule} | {len(runs)} | "
                f"{success_cell(runs.values())} | {cells} |"
            )
            seeds = sorted(set(runs) & set(bc))
            if seeds:
                diffs = tuple(100 * (runs[s]["success"] - bc[s]["success"]) for s in seeds)
                rows.append(Paired(TASK, f"{algo} ({rule})", "bc", diffs))
        seeds = sorted(set(by_rule["strict"]) & set(by_rule["paper"]))
        if seeds:
            strict, paper = by_rule["strict"], by_rule["paper"]
            diffs = tuple(100 * (strict[s]["success"] - paper[s]["success"]) for s in seeds)
            rows.append(Paired(TASK, f"{algo} (strict)", f"{algo} (paper)", diffs))
    lines += ["", render_paired(rows).rstrip("\n")]  # Holm over all of its rows
    return "\n".join(lines) + "\n"


def wall_times(args: argparse.Namespace, algos: list[str]) -> str:
    """Measured seconds per run and in all (critic training is inside the first run of each
    critic)."""
    seconds: dict[str, list[float]] = defaultdict(list)
    for algo in ["bc", *algos]:
        for rule in RULES if algo != "bc" else ("paper",):
            for r in load(args.out, args.protocol, algo, args.expert_fraction, rule).values():
                seconds[f"{algo} ({rule})"].append(r["wall_time_s"])
    return wall_time_line(seconds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--protocol", default="cpu-v2")
    parser.add_argument("--root", help="Minari datasets folder")
    parser.add_argument("--out", type=Path, default=Path("docs/results/label_quality"))
    parser.add_argument("--critics", help="shared critic cache (default <out>/critics)")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--expert-fraction", type=float, default=0.1)
    parser.add_argument("--algos", default=",".join(WEIGHTS), help="comma list of LC learners")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--run", action="store_true", help="train the missing runs first")
    args = parser.parse_args()
    algos = [a for a in args.algos.split(",") if a]
    unknown = sorted(set(algos) - set(WEIGHTS))
    if unknown:
        parser.error(f"--algos: no weight for {', '.join(unknown)}; known: {', '.join(WEIGHTS)}")
    if args.run:
        run(args, algos)
    print(table(args, algos) + "\n" + wall_times(args, algos), end="")


if __name__ == "__main__":
    main()
