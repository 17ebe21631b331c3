"""Expert accuracy of the pseudo-expert partitions of stored D_G datasets, without writing them.

    python studies/pseudo_expert_accuracy.py --root data/minari \
        lcgym/boxclose/general-v2 lcgym/boxclose/general-strict-v2 lcgym/sweep/general-v2

One line per dataset: the share of expert steps in it (the base rate) and, per N, the expert
accuracy of the partition (`lcgym pseudo-expert SRC --n N` keeps the same runs; ``--span
stream``: runs across episodes, as `lcgym pseudo-expert --span stream`) and its steps.
With ``--by-behaviour``, a table per dataset of which behaviours fill each partition: their
share of its steps, their runs and how many of those runs come from an episode that succeeded;
then per N the mean run length, the RMS of a − π_E(s) over the kept steps (the stored
``expert_action``) and the share of DP's 4-action training windows that reach past a run's end
(edge-padded where the source episode went on). With ``--at-target R`` (Meta-World, whose
action is a hand target and obs[:3] the hand), the share of steps taken with the hand already
within R of π_E's target, per behaviour of D_G and per N: noisy experts that hover at a waypoint
whose tolerance (1 cm in x-y for BoxClose's pre-grasp point) their noise keeps them from meeting.
"""

from __future__ import annotations

import argparse

import numpy as np

from lcgym.core.task import get_task
from lcgym.data.collection import datasets_root
from lcgym.data.episodes import Episode
from lcgym.data.pseudo_expert import behaviour_composition, pseudo_expert_partition
from lcgym.data.verify import read_episodes, read_metadata


def behaviour_table(names: list[str], parts: dict[int, dict[int, tuple[int, int, int]]]) -> str:
    """Markdown of :func:`behaviour_composition` per N: each behaviour's share of the
    partition's steps, its runs and (in brackets) those cut from an episode that succeeded."""
    lines = [
        "| behaviour | " + " | ".join(f"N={n}: steps, runs (from successes)" for n in parts) + " |",
        "|---|" + "---:|" * len(parts),
    ]
    for index, name in enumerate(names):
        cells = []
        for table in parts.values():
            steps, runs, won = table.get(index, (0, 0, 0))
            share = steps / max(1, sum(row[0] for row in table.values()))
            cells.append(f"{100 * share:.1f}%, {runs} ({won})")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def run_facts(kept: list[Episode], horizon: int = 4) -> str:
    """Mean run length, RMS(a − π_E(s)) over the kept steps, and the share of ``horizon``-action
    windows that reach past their run's end."""
    lengths = np.array([e.steps for e in kept])
    gaps = np.concatenate([e.actions - np.asarray(e.infos["expert_action"])[:-1] for e in kept])
    padded = np.minimum(lengths, horizon - 1).sum() / lengths.sum()
    return (
        f"mean run {lengths.mean():.1f} steps, RMS(a - pi_E(s)) {np.sqrt((gaps**2).mean()):.3f}, "
        f"{100 * padded:.0f}% of {horizon}-action windows padded past a run's end"
    )


def at_target_share(episodes: list[Episode], radius: float) -> float:
    """Share of the steps taken with the hand (obs[:3]) within ``radius`` of π_E's target."""
    hand = np.concatenate([e.observations[:-1, :3] for e in episodes])
    target = np.concatenate([np.asarray(e.infos["expert_action"])[:-1, :3] for e in episodes])
    return float((np.linalg.norm(hand - target, axis=1) < radius).mean())


def at_target_lines(
    names: list[str], episodes: list[Episode], partitions: dict, radius: float
) -> list[str]:
    """:func:`at_target_share` of each behaviour of D_G (with its success and mean length),
    then of each partition."""
    lines = []
    for index, name in enumerate(names):
        own = [e for e in episodes if e.behaviour == index]
        if own:
            lines.append(
                f"{name}: {len(own)} episodes, {100 * np.mean([e.success for e in own]):.0f}% "
                f"succeed, mean length {np.mean([e.steps for e in own]):.1f}, "
                f"{100 * at_target_share(own, radius):.1f}% of steps within {radius} of "
                "pi_E's target"
            )
    for n, (kept, _, _) in partitions.items():
        lines.append(f"N={n}: {100 * at_target_share(kept, radius):.1f}% within {radius}")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("datasets", nargs="+", help="labelled lcgym/<task>/... dataset ids")
    parser.add_argument("--root", help="Minari datasets folder")
    parser.add_argument("--n", default="2,3,5,10", help="comma list of N")
    parser.add_argument("--by-behaviour", action="store_true", help="which behaviours fill them")
    parser.add_argument("--at-target", type=float, help="hovering radius (m), Meta-World")
    parser.add_argument(
        "--span", default="episode", help="runs within episodes, or 'stream': across them"
    )
    args = parser.parse_args()
    ns = [int(n) for n in args.n.split(",")]
    root = datasets_root(args.root)
    for dataset_id in args.datasets:
        task = get_task(dataset_id.split("/")[1])
        _, episodes, _ = read_episodes(dataset_id, root)
        partitions = {n: pseudo_expert_partition(task, episodes, n, args.span) for n in ns}
        stats = [stat for _, _, stat in partitions.values()]
        cells = "; ".join(
            f"N={s.n} {100 * s.expert_accuracy:.1f}% of {s.kept_steps} steps" for s in stats
        )
        print(f"{dataset_id}: base rate {100 * stats[0].base_rate:.1f}%; {cells}", flush=True)
        if args.by_behaviour or args.at_target:
            names = read_metadata(dataset_id, root)["lcgym"]["behaviours"]
        if args.by_behaviour:
            parts = {n: behaviour_composition(episodes, p[1]) for n, p in partitions.items()}
            print(behaviour_table(names, parts) + "\n", flush=True)
            for n, (kept, _, _) in partitions.items():
                print(f"N={n}: {run_facts(kept)}", flush=True)
        if args.at_target:
            print("\n".join(at_target_lines(names, episodes, partitions, args.at_target)))


if __name__ == "__main__":
    main()
