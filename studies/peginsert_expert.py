"""The PegInsert PPO expert on ManiSkill's CPU simulator over held-out seeds, and its labels.

    python studies/peginsert_expert.py --episodes 100
    python studies/peginsert_expert.py labels --episodes 20

Variants of the first table, each over the same seeds ``EVAL_SEED_OFFSET + i`` (100 steps,
stop at success):

* ``mean``: the deterministic mean action (lcgym's expert since dataset v1, and what the label
  generator used);
* ``sampled``: the trained Gaussian policy, mean + exp(log_std) · N(0, 1) drawn from the
  env's seeded generator (lcgym's expert in dataset v0);
* ``sorted-keys``: the mean action on the observation flattened in sorted key order
  (gymnasium's ``flatten`` of the ``state_dict`` space, which the label generator's code
  used), to check whether an input-order mismatch explains failures.

For failed episodes the table gives the furthest label stage reached (label-rules §6), which
says where the expert fails.

``labels`` rolls out the labelled env (``lcgym/PegInsert-v0``, the installed label rules) with
the recipes' behaviours around ``info["expert_action"]`` (expert, noisy at std 0.05 / 0.1 /
0.3 of the half-range, uniform random) plus the sampled Gaussian policy, parses each step's
critique text back into codes (independently of the labeler) and reports per behaviour the
good-<A> share; and on the expert's and the sampled policy's episodes the share of steps with
<M> items, how often an item's direction matches the body's actual move over the next 1 and 5
steps of the episode (translation: the tcp while reaching and gripping, the peg after; rotation:
the peg turning the way the item names, i.e. ρ_i falling for a positive item), and the
episodes whose stage ever goes back (with the stage pairs).
"""

from __future__ import annotations

import argparse
import functools
from collections import Counter

import gymnasium as gym
import numpy as np

import lcgym
from lcgym.core.task import Transition
from lcgym.data.collection import EVAL_SEED_OFFSET
from lcgym.tasks.peginsert import (
    HORIZON,
    PEGINSERT_SCHEMA,
    PegInsertLabeler,
    PegInsertTaskEnv,
    PpoExpert,
    features,
)

# natural "state" order → sorted-key order (extra: box_hole_pose, box_hole_radius,
# peg_half_size, peg_pose, tcp_pose)
SORTED = np.r_[0:18, 35:42, 42:43, 32:35, 25:32, 18:25]
BEHAVIOURS = ("expert", "sampled", "noisy-0.05", "noisy-0.1", "noisy-0.3", "random")
LOOKAHEAD = (1, 5)
ROTATIONS = ("roll", "pitch", "yaw")


def run(variant: str, episodes: int) -> str:
    env, expert, labeler = PegInsertTaskEnv(), PpoExpert(), PegInsertLabeler()
    steps, furthest = [], Counter()
    for i in range(episodes):
        obs, info = env.reset(seed=EVAL_SEED_OFFSET + i)
        labeler.reset(obs, info)
        best = 0
        for k in range(HORIZON):
            inputs = obs[SORTED] if variant == "sorted-keys" else obs
            action = expert.act(inputs, env.np_random if variant == "sampled" else None)
            next_obs, _, done, _, info = env.step(action)
            t = Transition(obs, action, next_obs, action, action, info)
            best = max(best, int(labeler.label(t).stage))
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


def _action(
    behaviour: str, env: gym.Env, info: dict, rng: np.random.Generator, policy: PpoExpert
) -> np.ndarray:
    expert = np.asarray(info["expert_action"], dtype=np.float64)
    if behaviour == "sampled":
        action = policy.act(env.unwrapped.obs, rng)
    elif behaviour.startswith("noisy-"):
        action = expert + rng.normal(0.0, float(behaviour.split("-")[1]), expert.shape)
    elif behaviour == "random":
        action = rng.uniform(-1.0, 1.0, expert.shape)
    else:
        action = expert
    return np.clip(action, -1.0, 1.0).astype(np.float32)


def _episode(
    env: gym.Env, behaviour: str, seed: int, policy: PpoExpert
) -> tuple[np.ndarray, np.ndarray, bool]:
    """(observations (T+1, 43), parsed codes (T, heads), success) of one labelled episode."""
    rng = np.random.default_rng([seed, BEHAVIOURS.index(behaviour)])
    obs, info = env.reset(seed=seed)
    observations, codes, done = [obs], [], False
    while not done:
        action = _action(behaviour, env, info, rng, policy)
        obs, _, terminated, truncated, info = env.step(action)
        observations.append(obs)
        codes.append(PEGINSERT_SCHEMA.parse(info["critique"]))
        done = terminated or truncated
    return np.asarray(observations), np.asarray(codes), bool(info["success"])


Rollout = tuple[np.ndarray, np.ndarray, bool]


def _agreement(episodes: list[Rollout]) -> dict[tuple[str, int], list[bool]]:
    slots = [s.name for s in PEGINSERT_SCHEMA.head_slots]
    agree: dict[tuple[str, int], list[bool]] = {
        (b, k): [] for b in ("tcp", "peg", "rot") for k in LOOKAHEAD
    }
    for observations, codes, _ in episodes:
        for t, code in enumerate(codes):
            body = "tcp" if code[0] <= 1 else "peg"
            point = slice(18, 21) if body == "tcp" else slice(25, 28)
            for k in LOOKAHEAD:
                if t + 1 + k >= len(observations):
                    continue
                now, later = observations[t + 1], observations[t + 1 + k]
                moved = later[point] - now[point]
                turned = features(later)["rho"] - features(now)["rho"]
                for column, slot in enumerate(slots, start=2):
                    value = int(code[column])
                    if value == 0 or slot == "gripper":
                        continue
                    if slot in "xyz":
                        agree[body, k].append(bool(moved["xyz".index(slot)] > 0) == (value == 1))
                    else:
                        turn = turned[ROTATIONS.index(slot)]
                        agree["rot", k].append(bool(turn < 0) == (value == 1))
    return agree


def _regressions(episodes: list[Rollout]) -> tuple[int, Counter]:
    progress = np.array([s.progress for s in PEGINSERT_SCHEMA.stages])
    names = [s.name for s in PEGINSERT_SCHEMA.stages]
    count, pairs = 0, Counter()
    for _, codes, _ in episodes:
        stages = codes[:, 0]
        back = np.flatnonzero(np.diff(progress[stages]) < 0)
        count += bool(len(back))
        pairs.update(f"{names[stages[j]]} → {names[stages[j + 1]]}" for j in back)
    return count, pairs


def _share(agree: dict[tuple[str, int], list[bool]], body: str) -> str:
    """ "a% / b% (n)": agreement after each lookahead, n items at the first."""
    shares = (f"{100 * np.mean(agree[body, k]):.0f}%" if agree[body, k] else "–" for k in LOOKAHEAD)
    return " / ".join(shares) + f" ({len(agree[body, LOOKAHEAD[0]])})"


def labels(episodes: int) -> None:
    """Print the label table (see the module docstring), a row per behaviour as it finishes."""
    env, policy = gym.make(lcgym.get_task("peginsert").env_id), PpoExpert(deterministic=False)
    print(
        "| behaviour | episodes | success | good <A> | steps with <M> | tcp @1 / @5 | "
        "peg @1 / @5 | rotation @1 / @5 | episodes going back |\n"
        "|---|---:|---:|---:|---:|---:|---:|---:|---|",
        flush=True,
    )
    for behaviour in BEHAVIOURS:
        rolled = [_episode(env, behaviour, EVAL_SEED_OFFSET + i, policy) for i in range(episodes)]
        codes = np.concatenate([c for _, c, _ in rolled])
        success = np.mean([s for _, _, s in rolled])
        good = np.mean(codes[:, 1] == 1)
        row = f"| {behaviour} | {episodes} | {100 * success:.0f}% | {100 * good:.1f}% |"
        if behaviour in ("expert", "sampled"):
            share = functools.partial(_share, _agreement(rolled))
            count, pairs = _regressions(rolled)
            back = ", ".join(f"{p} {n}" for p, n in pairs.most_common())
            with_m = np.mean(np.any(codes[:, 3:] > 0, axis=1))
            row += (
                f" {100 * with_m:.1f}% | {share('tcp')} | {share('peg')} | {share('rot')} | "
                f"{count} ({back or 'none'}) |"
            )
        else:
            row += " | | | | |"
        print(row, flush=True)
    env.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mode", nargs="?", choices=("expert", "labels"), default="expert")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--variants", default="mean,sampled,sorted-keys")
    args = parser.parse_args()
    if args.mode == "labels":
        labels(args.episodes)
        return
    print("| variant | episodes | success | steps to success | failures: furthest stage |")
    print("|---|---:|---:|---:|---|")
    for variant in args.variants.split(","):
        print(run(variant, args.episodes), flush=True)


if __name__ == "__main__":
    main()
