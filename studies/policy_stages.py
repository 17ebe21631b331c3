"""Where a learned policy fails: per stage of the task, how far its episodes get and how close
its actions are to the expert's, beside the same facts of the data it was trained on
(:mod:`lcgym_algos.bench.stages`).

    python studies/policy_stages.py --task boxclose --algo dp --seed 0 --root <root> \
        --dataset lcgym/boxclose/pseudo-expert-n10-v2 --out runs/stages/dp-n10-s0

Trains ``--algo`` with a bench protocol's settings (cpu-v2 by default) on ``--dataset`` (default:
the task's D_E) as its expert data and the task's D_G as its general data, saves the model under
``--out`` (a killed run resumes from its last checkpoint; a saved model is reused), then rolls it
out for ``--episodes`` held-out episodes (the evaluation seeds) on the labelled env and reports,
per <T> stage (the label of each step): the share of episodes whose labels reached the stage, the
mean steps spent in it, RMS(a − π_E(s)) of the policy's actions and their good-<A> share. The
training data's lines give, per stage, its share of steps, its RMS(a − π_E(s)) and good-<A> share.
``--cut-prob p`` cuts every training episode after each step with probability p (a seeded
``numpy.random.Generator``): runs that end where the episode went on, as a partition's do.
``--drop-at-target r`` (tasks whose action is a hand target, obs[:3] the hand: Meta-World) drops
the training steps taken with the hand already within r of π_E's target, keeping the rest as
runs: the hovering of noisy experts that never meet π_E's tolerance to move on.
The report (JSON) is written to ``--out``/report.json; ``--show REPORT ...`` prints saved ones.
``--trace K`` prints the first K held-out episodes step by step (hand, action, π_E, codes).
The endpoint is the final model only, not the bench's mean over its last evaluations.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from lcgym.cli import run_command
from lcgym.core.task import Task, get_task
from lcgym.data.collection import datasets_root
from lcgym.data.episodes import Episode
from lcgym.data.pseudo_expert import cut
from lcgym.data.verify import read_episodes
from lcgym_algos.bench.stages import data_stages, labelled_steps, rollout_stages, stage_table


def cut_at_random(episodes: list[Episode], prob: float, seed: int) -> list[Episode]:
    """Every episode cut after each step with probability ``prob`` into runs of their own."""
    rng = np.random.default_rng(seed)
    runs = []
    for episode in episodes:
        ends = [t + 1 for t in range(episode.steps - 1) if rng.random() < prob] + [episode.steps]
        start = 0
        for end in ends:
            runs.append(cut(episode, start, end - start))
            start = end
    return runs


def drop_at_target(episodes: list[Episode], radius: float) -> list[Episode]:
    """The runs of steps whose hand (obs[:3]) is at least ``radius`` from π_E's target."""
    runs = []
    for episode in episodes:
        target = np.asarray(episode.infos["expert_action"])[:-1, :3]
        keep = np.linalg.norm(episode.observations[:-1, :3] - target, axis=1) >= radius
        edges = np.flatnonzero(np.diff(np.concatenate([[0], keep.astype(int), [0]])))
        runs += [
            cut(episode, int(a), int(b - a)) for a, b in zip(edges[::2], edges[1::2], strict=True)
        ]
    return runs


RUN_KEYS = (
    "task",
    "algo",
    "seed",
    "protocol",
    "dataset",
    "cut_prob",
    "drop_at_target",
    "overrides",
)
"""The settings a run folder's model was trained with: reusing it under others is refused."""


def train(args: argparse.Namespace, task: Task, expert_eps: list[Episode]) -> Any:
    """The learner trained on ``expert_eps`` (and the task's D_G), or the one saved in --out."""
    import torch

    from lcgym_algos import load_learner, load_task_data, make_learner
    from lcgym_algos.bench.runner import load_protocol
    from lcgym_algos.cli import parse_overrides
    from lcgym_algos.data import TransitionData

    torch.set_num_threads(1)
    model_dir, spec_file = Path(args.out) / "model", Path(args.out) / "run.json"
    spec = {key: getattr(args, key) for key in RUN_KEYS}
    if spec_file.exists() and json.loads(spec_file.read_text()) != spec:
        raise ValueError(f"{args.out} holds a run of other settings ({spec_file}): another --out")
    spec_file.parent.mkdir(parents=True, exist_ok=True)
    spec_file.write_text(json.dumps(spec, indent=1))
    if (model_dir / "config.json").exists():
        return load_learner(model_dir)
    overrides = load_protocol(args.protocol).overrides(args.algo, task.name)
    overrides.update({"eval_every": 0, "checkpoint_every": 500})
    overrides.update(parse_overrides(args.overrides))
    learner = make_learner(args.algo, task=task.name, seed=args.seed, **overrides)
    general = load_task_data(task, root=args.root)
    learner.fit(
        TransitionData.from_episodes(task, expert_eps),
        general,
        checkpoint_dir=Path(args.out) / "ckpt",
        progress=False,
    )
    learner.save(model_dir)
    return learner


def _run(args: argparse.Namespace) -> int:
    from lcgym_algos.bench.runner import git_commit

    commit = git_commit()  # the code that trains, asked before it does
    task = get_task(args.task)
    root = datasets_root(args.root)
    dataset = args.dataset or task.dataset_id("expert")
    _, episodes, _ = read_episodes(dataset, root)
    if args.cut_prob:
        episodes = cut_at_random(episodes, args.cut_prob, args.seed)
    if args.drop_at_target:
        episodes = drop_at_target(episodes, args.drop_at_target)
    learner = train(args, task, episodes)
    report = {
        "git_commit": commit,
        "task": task.name,
        "algo": args.algo,
        "seed": args.seed,
        "protocol": args.protocol,
        "dataset": dataset,
        "cut_prob": args.cut_prob,
        "drop_at_target": args.drop_at_target,
        "overrides": args.overrides,
        "data": data_stages(task, episodes),
        "policy": rollout_stages(task, learner, args.episodes),
    }
    out = Path(args.out) / "report.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps(report, indent=1))
    tmp.replace(out)
    print(summary(report))
    if args.trace:
        print(trace(task, learner, args.trace))
    return 0


def trace(task: Task, learner: Any, episodes: int) -> str:
    """Step by step, the first held-out episodes: hand (obs[:3]), action, π_E(s), <T>/<A> codes."""
    lines, steps = [], [0] * episodes
    with np.printoptions(precision=3, suppress=True):
        for i, obs, action, expert, info in labelled_steps(task, learner, episodes):
            t, steps[i] = steps[i], steps[i] + 1
            lines.append(
                f"episode {i} step {t}: hand {obs[:3]} action {action} pi_E {expert} "
                f"codes {info['critique_codes'][:2]}{' success' if info['success'] else ''}"
            )
    return "\n".join(lines)


def summary(report: dict[str, Any]) -> str:
    """A report's headline and its per-stage table."""
    policy, data = report["policy"], report["data"]
    head = (
        f"{report['algo']} seed {report['seed']} on {report['dataset']} (cut "
        f"{report['cut_prob']}, drop at target {report.get('drop_at_target', 0.0)}): success "
        f"{100 * policy['success']:.1f}% of {policy['episodes']}, mean length "
        f"{policy['mean_length']:.1f}; data {data['episodes']} episodes / {data['steps']} steps"
    )
    return head + "\n" + stage_table(get_task(report["task"]), data, policy)


def _show(args: argparse.Namespace) -> int:
    for path in args.show:
        print(summary(json.loads(Path(path).read_text())) + "\n")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task")
    parser.add_argument("--algo")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--protocol", default="cpu-v2")
    parser.add_argument("--dataset", help="the expert data (default: the task's D_E)")
    parser.add_argument("--cut-prob", type=float, default=0.0, help="cut runs at random")
    parser.add_argument("--drop-at-target", type=float, default=0.0, help="drop hovering (m)")
    parser.add_argument("--root", help="Minari datasets folder")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--out", help="run folder (model, report.json)")
    parser.add_argument("--trace", type=int, default=0, help="print K episodes step by step")
    parser.add_argument("--show", nargs="+", help="print saved reports, train nothing")
    parser.add_argument("overrides", nargs="*", help="config overrides key=value")
    args = parser.parse_args(argv)
    if not args.show and not (args.task and args.algo and args.out):
        parser.error("--task, --algo and --out are required (or --show REPORT ...)")
    args.func = _show if args.show else _run
    return run_command(parser, args)


if __name__ == "__main__":
    raise SystemExit(main())
