"""DemoDICE's cost, advantage and policy weight per behaviour of D_G, from a saved model.

    lcgym train --task sweep --algo demodice --protocol cpu-v2 --root data/minari \\
        --out runs/demodice_sweep --episodes 0
    python studies/demodice_weights.py runs/demodice_sweep/model --root data/minari

The weight of every D_G step is the policy's w = exp((A − max A)/(1 + α)) with A = −cost(s, a)
+ γ ν(s') − ν(s), normalised to mean 1 over all of D_G (the learner normalises per batch; the
same up to batch noise). It says how strongly DemoDICE prefers each behaviour's data: the
share of Σw per behaviour is the mixture its weighted BC imitates. Terminal steps' absorbing
loops are left out (they weight no data step).
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from lcgym.cli import add_root_argument, run_command
from lcgym.data.verify import read_episodes
from lcgym_algos.api import load_learner
from lcgym_algos.data import TransitionData
from lcgym_algos.demodice import DemoDICELearner


def weights_by_behaviour(learner: DemoDICELearner, root: str) -> list[dict[str, float | str]]:
    """One row per behaviour of the learner's task's D_G: steps, mean cost, A, w, Σw share."""
    task = learner.task
    dataset, episodes, _ = read_episodes(task.dataset_id("general"), root)
    names = dataset.storage.metadata["lcgym"]["behaviours"]
    data = TransitionData.from_episodes(task, episodes)
    behaviour = np.concatenate([np.full(ep.steps, ep.behaviour) for ep in episodes])
    norm = learner.normalizer
    with torch.no_grad():
        obs, next_obs = norm.obs(data.obs), norm.obs(data.next_obs)
        inputs = torch.cat([obs, norm.action(data.action)], -1)
        cost = learner._cost_of(learner.cost(inputs).squeeze(-1))
        nu_s, nu_next = learner.nu(obs).squeeze(-1), learner.nu(next_obs).squeeze(-1)
        advantage = learner.advantage(cost, nu_s, nu_next)
        weight = learner.policy_weight(advantage)
    rows = []
    for b in sorted(set(behaviour.tolist())):
        mask = torch.as_tensor(behaviour == b)
        rows.append(
            {
                "behaviour": names[b],
                "steps": int(mask.sum()),
                "cost": float(cost[mask].mean()),
                "advantage": float(advantage[mask].mean()),
                "weight": float(weight[mask].mean()),
                "share": float(weight[mask].sum() / weight.sum()),
            }
        )
    return rows


def _report(args: argparse.Namespace) -> int:
    learner = load_learner(args.model)
    if not isinstance(learner, DemoDICELearner):
        raise ValueError(f"{args.model} is not a DemoDICE learner")
    print("| behaviour | steps | cost | A | mean w | share of Σw |")
    print("|---|---:|---:|---:|---:|---:|")
    for row in weights_by_behaviour(learner, args.root):
        print(
            f"| {row['behaviour']} | {row['steps']} | {row['cost']:.2f} | {row['advantage']:.2f} "
            f"| {row['weight']:.2f} | {row['share']:.3f} |"
        )
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", help="a saved DemoDICE learner (lcgym train --out DIR: DIR/model)")
    add_root_argument(parser)
    parser.set_defaults(func=_report)
    return run_command(parser, parser.parse_args())


if __name__ == "__main__":
    raise SystemExit(main())
