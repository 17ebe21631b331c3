"""The PegInsert PPO expert on ManiSkill's CPU simulator over held-out seeds.

    python studies/peginsert_expert.py --episodes 100

Variants, each over the same seeds ``EVAL_SEED_OFFSET + i`` (100 steps, stop at success):

* ``mean``: the deterministic mean action (what the label generator used);
* ``sampled``: the trained Gaussian policy, mean + exp(log_std) · N(0, 1) drawn from the
  env's seeded generator (lcgym's expert);
* ``sorted-keys``: the mean action on the observation flattened in sorted key order
  (gymnasium's ``flatten`` of the ``state_dict`` space, which the label generator's code
  used), to check whether an input-order mismatch explains failures.

For failed episodes the table gives the furthest label stage reached (label-rules §6), which
says where the expert fails.
"""

from __future__ import annotations

import argparse
from collections import Counter

import numpy as np

from lcgym.core.task import Transition
from lcgym.data.collection import EVAL_SEED_OFFSET
from lcgym.tasks.peginsert import (
    HORIZON,
    PEGINSERT_SCHEMA,
    PegInsertLabeler,
    PegInsertTaskEnv,
    PpoExpert,
)

# natural "state" order → sorted-key order (extra: box_hole_pose, box_hole_radius,
# peg_half_size, peg_pose, tcp_pose)
SORTED = np.r_[0:18, 35:42, 42:43, 32:35, 25:32, 18:25]


def run(variant: str, episodes: int) -> str:
    env, expert, labeler = PegInsertTaskEnv(), PpoExpert(), PegInsertLabeler()
    steps, furthest = [], Counter()
    for i in range(episodes):
        obs, info = env.reset(seed=EVAL_SEED_OFFSET + i)
        best = 0
        for k in range(HORIZON):
            inputs = obs[SORTED] if variant == "sorted-keys" else obs
            action = expert.act(inputs, env.np_random if variant == "sampled" else None)
            next_obs, _, done, _, info = env.step(action)
            t = Transition(obs, action, next_obs, action, action, info)
            best = max(best, labeler.stage(t))
            obs = next_obs
            if done:
                steps.append(k + 1)
                break
        else:
            furthest[PEGINSERT_SCHEMA.stages[best].name] += 1
    env.close()
    fails = ", ".join(f"{name} {n}" for name, n in furthest.most_common())
    mean = f"{np.mean(steps):.1f} (median {np.median(steps):.0f})" if steps else "–"
    return f"| {variant} | {episodes} | {100 * len(steps) / episodes:.0f}% | {mean} | {fails} |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--variants", default="mean,sampled,sorted-keys")
    args = parser.parse_args()
    print("| variant | episodes | success | steps to success | failures: furthest stage |")
    print("|---|---:|---:|---:|---|")
    for variant in args.variants.split(","):
        print(run(variant, args.episodes), flush=True)


if __name__ == "__main__":
    main()
