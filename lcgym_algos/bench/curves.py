"""Two learners' evaluation curves seed by seed, and their paired endpoint difference
(``studies/stage_curves.py`` prints it).

Says where a staged learner's endpoint sits on its curve (EDP's D_E stage against DP's whole
run, docs/results/offline_rl.md): one row per seed and learner, success (%) at every
evaluation, then the endpoint difference method − baseline with its paired-t interval.
"""

from __future__ import annotations

from lcgym_algos.bench.report import paired


def curves(records: list[dict], task: str, algos: tuple[str, str]) -> str:
    """Markdown: success (%) at each evaluation step per (seed, learner); the paired Δ."""
    runs = {(r["algo"], r["seed"]): r for r in records if r["task"] == task and r["algo"] in algos}
    seeds = sorted({s for a, s in runs if a == algos[0]} & {s for a, s in runs if a == algos[1]})
    if not seeds:
        raise ValueError(f"no seed of {task} has records of both {algos[0]} and {algos[1]}")
    steps = sorted({h["step"] for r in runs.values() for h in r["history"] if "success" in h})
    lines = [
        "| seed | learner | " + " | ".join(map(str, steps)) + " | endpoint |",
        "|---|---|" + "---:|" * (len(steps) + 1),
    ]
    for seed in seeds:
        for algo in algos:
            record = runs[algo, seed]
            at = {h["step"]: h["success"] for h in record["history"] if "success" in h}
            cells = [f"{100 * at[s]:.0f}" if s in at else "–" for s in steps]
            lines.append(
                f"| {seed} | {algo} | {' | '.join(cells)} | {100 * record['success']:.1f} |"
            )
    (pair,) = paired([runs[a, s] for a in algos for s in seeds], [algos])
    lines.append(
        f"\n{algos[0]} − {algos[1]} ({len(seeds)} seeds): {pair.mean:+.1f} points "
        f"{pair.interval_text()}, {pair.verdict}, p = {pair.p_value:.3f} (paired t, uncorrected)"
    )
    return "\n".join(lines) + "\n"
