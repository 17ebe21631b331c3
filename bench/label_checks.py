"""Measurements behind the label generator's documented deviations (docs/labels.md).

    python bench/label_checks.py --episodes 100

Prints, per MetaWorld task:
* the object height at MetaWorld's raw reset and after 11 no-op simulator steps (why the
  env settles the scene at reset);
* the expert's good-<A> share with the reference's strict rule and with the 1 cm reach
  tolerance;
* a uniform random policy's good-<A> share and the share of its steps with <M> guidance;
* the share of the expert's gripped (lift/place) steps on which MuJoCo's pad-contact test is
  False (why BoxClose keeps the command-based "gripped").
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import lcgym
from lcgym.data.collection import EVAL_SEED_OFFSET
from lcgym.tasks.metaworld import MetaWorldTaskEnv


def settle_drop(env_name: str) -> tuple[float, float]:
    raw = MetaWorldTaskEnv(env_name, settle_substeps=0)
    raw.reset(seed=0)
    before = raw.object_position[2]
    for _ in range(11):
        raw._simulate(np.zeros(3), -1.0)
    return float(before), float(raw.object_position[2])


def expert_shares(task: str, episodes: int) -> dict[str, float]:
    env = gym.make(lcgym.get_task(task).env_id)
    labeler = env.get_wrapper_attr("labeler")
    strict, tolerant, contact_off = [], [], []
    for i in range(episodes):
        obs, info = env.reset(seed=EVAL_SEED_OFFSET + i)
        done = False
        while not done:
            expert = info["expert_action"]
            next_obs, _, terminated, truncated, info = env.step(expert)
            target = expert[:3].astype(np.float64)
            before = np.linalg.norm(target - obs[:3])
            after = np.linalg.norm(target - next_obs[:3])
            strict.append(after <= before)
            tolerant.append(after <= before or after < labeler.reach_tolerance)
            if task == "boxclose" and info["critique_codes"][0] > 0:
                mw = env.unwrapped.mw
                contact_off.append(not mw.touching_object(mw.data.geom("BoxHandleGeom").id))
            obs, done = next_obs, terminated or truncated
    result = {"strict": float(np.mean(strict)), "tolerant": float(np.mean(tolerant))}
    if contact_off:
        result["contact_off"] = float(np.mean(contact_off))
    return result


def random_shares(task: str, episodes: int) -> tuple[float, float]:
    env = gym.make(lcgym.get_task(task).env_id)
    env.action_space.seed(0)
    good, guided = [], []
    for i in range(episodes):
        env.reset(seed=EVAL_SEED_OFFSET + i)
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(env.action_space.sample())
            good.append(info["critique_codes"][1] == 1)
            guided.append(np.any(info["critique_codes"][2:] > 0))
            done = terminated or truncated
    return float(np.mean(good)), float(np.mean(guided))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--episodes", type=int, default=100)
    args = parser.parse_args()
    for task, env_name in (("sweep", "sweep-v3"), ("boxclose", "box-close-v3")):
        z0, z11 = settle_drop(env_name)
        shares = expert_shares(task, args.episodes)
        good, guided = random_shares(task, args.episodes)
        print(f"## {task} ({args.episodes} episodes)")
        print(f"object z at raw reset {z0:.3f} -> after 11 no-op steps {z11:.3f}")
        print(
            f"expert good <A>: strict rule {100 * shares['strict']:.1f}%, "
            f"with 1 cm reach tolerance {100 * shares['tolerant']:.1f}%"
        )
        if "contact_off" in shares:
            print(f"expert gripped steps with no pad contact: {100 * shares['contact_off']:.1f}%")
        print(
            f"random policy: good <A> {100 * good:.1f}%, "
            f"steps with <M> guidance {100 * guided:.1f}%"
        )


if __name__ == "__main__":
    main()
