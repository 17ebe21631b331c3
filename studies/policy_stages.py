"""Where a learned policy fails: per stage of the task, how far its episodes get and how close
its actions are to the expert's, beside the same facts of the data it was trained on.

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
The report (JSON) is written to ``--out``/report.json. The endpoint is the final model only,
not the bench's mean over its last evaluations.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from lcgym.cli import run_command
from lcgym.core.task import Task, get_task
from lcgym.data.collection import EVAL_SEED_OFFSET, datasets_root
from lcgym.data.episodes import Episode
from lcgym.data.pseudo_expert import cut
from lcgym.data.verify import read_episodes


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


def stage_facts(stages: np.ndarray, gaps: np.ndarray, good: np.ndarray, n: int) -> list[dict]:
    """Per stage: steps, RMS of the action gaps and good-<A> share of the steps labelled with it."""
    rows = []
    for k in range(n):
        mask = stages == k
        count = int(mask.sum())
        rows.append(
            {
                "steps": count,
                "rms_gap": float(np.sqrt((gaps[mask] ** 2).sum(1).mean())) if count else None,
                "good_share": float(good[mask].mean()) if count else None,
            }
        )
    return rows


def data_facts(task: Task, episodes: list[Episode]) -> dict[str, Any]:
    """The training data's stage mix, action gaps to π_E and good-<A> share per stage."""
    codes = np.concatenate([e.codes for e in episodes])
    actions = np.concatenate([e.actions for e in episodes])
    expert = np.concatenate([np.asarray(e.infos["expert_action"])[:-1] for e in episodes])
    good = codes[:, 1] == task.schema.heads[1].classes.index("good")
    rows = stage_facts(codes[:, 0], actions - expert, good, len(task.schema.stages))
    return {"episodes": len(episodes), "steps": len(actions), "stages": rows}


def rollout_facts(task: Task, learner: Any, episodes: int) -> dict[str, Any]:
    """The learner's episodes on the labelled env: success, stages reached, per-stage facts."""
    from lcgym_algos.evaluation import make_eval_env

    env = make_eval_env(task, labels=True)
    session = learner.session(1)
    n_stages = len(task.schema.stages)
    good_class = task.schema.heads[1].classes.index("good")
    stages, gaps, good, reached, wins, lengths = [], [], [], [], [], []
    for i in range(episodes):
        obs, info = env.reset(seed=EVAL_SEED_OFFSET + i)
        session.reset(0, obs.copy())
        expert, top, length, done, success = info["expert_action"], -1, 0, False, False
        while not done:
            action = session.act(obs[None].astype(np.float32), [0])[0]
            obs, _, terminated, truncated, info = env.step(action)
            session.observe(0, info)
            stage, optimal = int(info["critique_codes"][0]), int(info["critique_codes"][1])
            stages.append(stage)
            gaps.append(np.asarray(action, dtype=np.float64) - expert)
            good.append(optimal == good_class)
            top, length = max(top, stage), length + 1
            expert, done, success = info["expert_action"], terminated or truncated, info["success"]
        reached.append(top)
        wins.append(bool(success))
        lengths.append(length)
    env.close()
    rows = stage_facts(np.array(stages), np.array(gaps), np.array(good), n_stages)
    top = np.array(reached)
    for k, row in enumerate(rows):
        row["episodes_reaching"] = float((top >= k).mean())
        row["mean_steps_per_episode"] = row["steps"] / episodes
    return {
        "episodes": episodes,
        "success": float(np.mean(wins)),
        "mean_length": float(np.mean(lengths)),
        "stages": rows,
    }


def train(args: argparse.Namespace, task: Task, expert_eps: list[Episode]) -> Any:
    """The learner trained on ``expert_eps`` (and the task's D_G), or the one saved in --out."""
    import torch

    from lcgym_algos import load_learner, load_task_data, make_learner
    from lcgym_algos.bench.runner import load_protocol
    from lcgym_algos.cli import parse_overrides
    from lcgym_algos.data import TransitionData

    torch.set_num_threads(1)
    model_dir = Path(args.out) / "model"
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


def table(report: dict[str, Any], names: list[str]) -> str:
    """Markdown: one row per stage, the data's facts beside the policy's."""
    data, policy = report["data"]["stages"], report["policy"]["stages"]
    lines = [
        "| stage | data: share of steps | data: RMS gap | data: good <A> | policy: episodes "
        "reaching | policy: steps / episode | policy: RMS gap | policy: good <A> |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    total = max(1, report["data"]["steps"])

    def fmt(x: float | None, pct: bool = False) -> str:
        return "–" if x is None else (f"{100 * x:.1f}%" if pct else f"{x:.3f}")

    for name, d, p in zip(names, data, policy, strict=True):
        lines.append(
            f"| {name} | {100 * d['steps'] / total:.1f}% | {fmt(d['rms_gap'])} | "
            f"{fmt(d['good_share'], True)} | {fmt(p['episodes_reaching'], True)} | "
            f"{p['mean_steps_per_episode']:.1f} | {fmt(p['rms_gap'])} | "
            f"{fmt(p['good_share'], True)} |"
        )
    return "\n".join(lines)


def _run(args: argparse.Namespace) -> int:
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
        "task": task.name,
        "algo": args.algo,
        "seed": args.seed,
        "protocol": args.protocol,
        "dataset": dataset,
        "cut_prob": args.cut_prob,
        "drop_at_target": args.drop_at_target,
        "overrides": args.overrides,
        "data": data_facts(task, episodes),
        "policy": rollout_facts(task, learner, args.episodes),
    }
    out = Path(args.out) / "report.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps(report, indent=1))
    tmp.replace(out)
    policy = report["policy"]
    print(
        f"{args.algo} seed {args.seed} on {dataset} (cut {args.cut_prob}, drop at target "
        f"{args.drop_at_target}): success "
        f"{100 * policy['success']:.1f}% of {args.episodes}, mean length "
        f"{policy['mean_length']:.1f}; data {report['data']['episodes']} episodes / "
        f"{report['data']['steps']} steps"
    )
    print(table(report, [s.name for s in task.schema.stages]))
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", required=True)
    parser.add_argument("--algo", required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--protocol", default="cpu-v2")
    parser.add_argument("--dataset", help="the expert data (default: the task's D_E)")
    parser.add_argument("--cut-prob", type=float, default=0.0, help="cut runs at random")
    parser.add_argument("--drop-at-target", type=float, default=0.0, help="drop hovering (m)")
    parser.add_argument("--root", help="Minari datasets folder")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--out", required=True, help="run folder (model, report.json)")
    parser.add_argument("overrides", nargs="*", help="config overrides key=value")
    parser.set_defaults(func=_run)
    return run_command(parser, parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
