"""How much does the critique term steer the policy? Gradient norms of λ·L_LC vs L_BC.

    python studies/lc_gradients.py --tasks boxclose,sweep --algos lc-bc-reward,lc-bc-classifier \
        --root data/minari --critics docs/results/bench/critics

Trains each (task, algo) under the CPU protocol with seed 0 (the benchmark's run: one fit, its
schedule intact) and, before it and every ``--every`` updates, measures on 8 fixed D_E batches
the policy-gradient norms ‖∇L_BC‖ and ‖λ ∇L_LC‖, their ratio, the cosine between the two
gradients and the share of batches where the hinge [L(π) − L(π_E)]_+ is active. The critic is
loaded from ``--critics`` when the benchmark already trained it (same file the benchmark would
use), otherwise trained here. ``--weights`` measures each λ on its own run (default: the
protocol's λ); ``--expert-fraction F`` trains on the share F of the D_E episodes that the
benchmark's data-scarcity run of seed 0 uses, ``--pseudo-expert N`` on the pseudo-expert
partition of N of D_G (``lcgym bench run --pseudo-expert N`` builds it).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from lcgym.core.task import get_task
from lcgym.data import pseudo_expert_id
from lcgym_algos import load_task_data, make_learner
from lcgym_algos.bench.runner import Job, critic_path, load_protocol
from lcgym_algos.critics import load_critic
from lcgym_algos.data import episode_fraction
from lcgym_algos.loop import PolicyFit
from lcgym_algos.sampling import EXPERT_SUBSET_STREAM, BatchSampler, stream_seed


def policy_grad(learner, loss: torch.Tensor) -> torch.Tensor:
    params = [p for p in learner.policy.parameters() if p.requires_grad]
    grads = torch.autograd.grad(loss, params, retain_graph=True, allow_unused=True)
    return torch.cat(
        [
            (g if g is not None else torch.zeros_like(p)).flatten()
            for g, p in zip(grads, params, strict=True)
        ]
    )


def measure(learner, batches: list[dict]) -> dict[str, float]:
    """Mean gradient statistics over fixed batches."""
    rows = []
    for batch in batches:
        losses = learner.losses(batch)
        g_bc = policy_grad(learner, losses["bc"])
        g_lc = policy_grad(learner, learner.config.lc_weight * losses["lc"])
        n_bc, n_lc = float(g_bc.norm()), float(g_lc.norm())
        cosine = float(g_bc @ g_lc) / (n_bc * n_lc) if n_lc > 0 else 0.0
        rows.append((n_bc, n_lc, cosine, float(losses["lc"] > 0)))
    n = len(rows)
    return {
        "bc_norm": sum(r[0] for r in rows) / n,
        "lc_norm": sum(r[1] for r in rows) / n,
        "ratio": sum(r[1] / r[0] for r in rows) / n,
        "cosine": sum(r[2] for r in rows) / n,
        "active": sum(r[3] for r in rows) / n,
    }


PROBE_STREAM = 97
"""Seed of the fixed D_E batches' own generator (the run's generator is not touched, so the
measured run is the benchmark's run of seed 0)."""


def fixed_batches(learner, expert, count: int = 8) -> list[dict]:
    """``count`` D_E batches drawn from their own generator."""
    sampler = BatchSampler(
        len(expert), learner.config.batch_size, torch.Generator().manual_seed(PROBE_STREAM)
    )
    batches = []
    for _ in range(count):
        index = sampler.next()
        batches.append({"index": index, **learner.batch_tensors(expert, index, "expert")})
    return batches


def run(task: str, algo: str, weight: float | None, args: argparse.Namespace) -> list[str]:
    """Rows of one (task, algo, λ) run: gradient statistics before training and every
    ``args.every`` updates of one uninterrupted run (its warm-up and cosine schedule intact)."""
    protocol = load_protocol(args.protocol)
    overrides = protocol.overrides(algo) | ({"steps": args.steps} if args.steps else {})
    if weight is not None:
        overrides["lc_weight"] = weight
    overrides["eval_every"] = args.every
    learner = make_learner(algo, task=task, seed=0, device="cpu", **overrides)
    general = load_task_data(task, "general", args.root)
    if args.pseudo_expert:
        partition = pseudo_expert_id(get_task(task).dataset_id("general"), args.pseudo_expert)
        expert = load_task_data(task, root=args.root, dataset_id=partition)
    else:
        expert = load_task_data(task, "expert", args.root)
        subset = stream_seed(0, EXPERT_SUBSET_STREAM)  # as the benchmark's scarcity run of seed 0
        expert = episode_fraction(expert, args.expert_fraction, subset)
    job = Job(task, algo, 0, args.protocol, "unused", args.root, (), args.critics)
    critic_file = critic_path(job, learner.config.critic)
    if critic_file.exists():
        learner.critic = load_critic(learner.config.critic, task, critic_file, learner.device)
    learner.fit(expert, general, steps=0, progress=False)  # networks (and critic), no update
    PolicyFit(learner, expert, general, None).prepare()  # the critique term, for update 0
    fixed = fixed_batches(learner, expert)
    rows = []

    def probe(learner) -> dict[str, float]:
        stats = measure(learner, fixed)
        rows.append(
            f"| {task} | {algo} | {learner.config.lc_weight:g} | {learner.step} | "
            f"{stats['bc_norm']:.3g} | {stats['lc_norm']:.3g} | {stats['ratio']:.2e} | "
            f"{stats['cosine']:+.2f} | {100 * stats['active']:.0f}% |"
        )
        print(rows[-1], flush=True)
        return {}

    probe(learner)
    learner.fit(expert, general, evaluator=probe, progress=False)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", default="boxclose,sweep")
    parser.add_argument("--algos", default="lc-bc-reward,lc-bc-classifier")
    parser.add_argument("--protocol", default="cpu")
    parser.add_argument("--root", default="data/minari")
    parser.add_argument("--critics", default="docs/results/bench/critics")
    parser.add_argument("--every", type=int, default=1000)
    parser.add_argument("--steps", type=int, help="train this long (default: the protocol's)")
    parser.add_argument("--weights", help="λ values, one run each (default: the protocol's λ)")
    parser.add_argument(
        "--expert-fraction", type=float, default=1.0, help="share of the D_E episodes (default 1)"
    )
    parser.add_argument(
        "--pseudo-expert", type=int, default=0, help="N: D_E is the pseudo-expert partition of N"
    )
    parser.add_argument("--write", type=Path)
    args = parser.parse_args()
    torch.set_num_threads(1)
    header = [
        "| task | algo | λ | update | ‖∇L_BC‖ | ‖λ∇L_LC‖ | ratio | cosine | hinge active |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    print("\n".join(header), flush=True)
    weights = [float(w) for w in args.weights.split(",")] if args.weights else [None]
    rows = [
        r
        for t in args.tasks.split(",")
        for a in args.algos.split(",")
        for w in weights
        for r in run(t, a, w, args)
    ]
    if args.write:
        title = [
            "# Critique-term gradients against BC's",
            "",
            "Generated by `python studies/lc_gradients.py` (the runs: docs/results/README.md).",
            "",
        ]
        protocol = load_protocol(args.protocol)
        if protocol.superseded_by:
            title[2:2] = [
                f"> **Superseded by protocol `{protocol.superseded_by}`.** This page measures "
                f"protocol `{protocol.name}`, kept for reference.",
                "",
            ]
        args.write.write_text("\n".join(title + header + rows) + "\n")


if __name__ == "__main__":
    main()
