"""What a BlockPush evaluation costs, today's way and the new way, side by side in one run.

Today (``old``): every episode on the labelled env ``lcgym/BlockPush-v0`` in this process, and
cpu-v2's evaluations of a BC-family run at 50 episodes before the endpoint (7 x 50 + 3 x 100 =
650 episodes). New: episodes on the base env under its horizon (the label wrapper only reads
the env: the same records) spread over ``--workers`` processes, and the evaluations before
the endpoint at the protocol's ``[tasks.blockpush] episodes``; the endpoint (3 x 100 episodes,
the same seeds) unchanged.

Per policy (the IBC oracle, uniform random absolute targets, and a saved learner with
``--model``) it prints seconds and CPU seconds per episode on both envs, actions per episode
and control steps (10 Hz, 24 PyBullet steps + one IK each) per action; for the learner it
also runs ``lcgym_algos.evaluate`` both ways and checks that the records agree. The
projection: a full cpu-v2 run's evaluation wall time, new / old, from the learner's seconds
per episode (training excluded: a BC run's 5000 updates take seconds).

    python studies/blockpush_eval_cost.py --model runs/blockpush/bc/seed0/model --episodes 4
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

import lcgym  # noqa: F401  (registers the tasks)
from lcgym.core.task import get_task
from lcgym.data.collection import EVAL_SEED_OFFSET
from lcgym_algos.bench.runner import load_protocol
from lcgym_algos.evaluation import RolloutPool, evaluate, make_eval_env

Policy = Callable[[np.ndarray], np.ndarray] | None
"""An action from the observation; None: the IBC oracle."""


def make_random(seed: int) -> Policy:
    """Uniform absolute targets in the workspace (seeded: the same actions on both envs)."""
    rng = np.random.default_rng(seed)
    task = get_task("blockpush")
    low, high = np.array(task.action_low), np.array(task.action_high)
    return lambda obs: rng.uniform(low, high)


def make_learned(learner: Any) -> Policy:
    return lambda obs: learner.predict(obs[None].astype(np.float32))[0]


def episodes_cost(
    policy: Policy, labels: bool, episodes: int, max_actions: int
) -> tuple[dict[str, float], list[bytes]]:
    """Seconds (wall, CPU) per episode, actions per episode, control steps per action; and
    each episode's observations (bytes, to compare the envs)."""
    task = get_task("blockpush")
    env = make_eval_env(task, labels)
    expert = task.make_expert()  # the oracle on the base env (the wrapper runs its own)
    wall = cpu = 0.0
    actions = control = 0
    trace = []
    for i in range(episodes):
        started, cpu_started = time.perf_counter(), time.process_time()
        obs, info = env.reset(seed=EVAL_SEED_OFFSET + i)
        if policy is None and not labels:  # it draws its order at reset, as the wrapper's
            expert.reset(env.unwrapped, EVAL_SEED_OFFSET + i)
        seen = [obs]
        for _ in range(max_actions):
            if policy is not None:
                action = policy(obs)
            else:
                action = info["expert_action"] if labels else expert(env.unwrapped)
            obs, _, terminated, truncated, info = env.step(action)
            seen.append(obs)
            actions += 1
            control += env.unwrapped.control_steps
            if terminated or truncated:
                break
        wall += time.perf_counter() - started
        cpu += time.process_time() - cpu_started
        trace.append(np.stack(seen).tobytes())
    env.close()
    cost = {
        "s": wall / episodes,
        "cpu_s": cpu / episodes,
        "actions": actions / episodes,
        "control": control / actions,
    }
    return cost, trace


def run_schedule(protocol_name: str, algo: str) -> tuple[int, int, int, int, int]:
    """(evaluations before the endpoint, endpoint evaluations, old / new episodes before the
    endpoint, endpoint episodes) of one ``algo`` run on BlockPush under the protocol."""
    protocol = load_protocol(protocol_name)
    overrides = protocol.overrides(algo, "blockpush")
    every = int(overrides.get("eval_every", protocol.eval_every))
    total = int(overrides["steps"]) + int(overrides.get("finetune_steps", 0))
    evaluations = len({*range(every, total + 1, every), total})
    before = evaluations - protocol.endpoint_evals
    final = protocol.final_episodes or protocol.episodes
    return (
        before,
        protocol.endpoint_evals,
        protocol.episodes,
        protocol.episodes_for("blockpush"),
        final,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model", help="a saved learner (Learner.save) to evaluate")
    parser.add_argument("--episodes", type=int, default=4, help="episodes per measurement")
    parser.add_argument("--workers", type=int, default=2, help="processes of the new evaluation")
    parser.add_argument(
        "--random-actions",
        type=int,
        default=30,
        help="actions per random episode (~19 control steps each)",
    )
    parser.add_argument("--protocol", default="cpu-v2")
    parser.add_argument("--algo", default="bc", help="the learner whose run schedule is projected")
    args = parser.parse_args()
    if args.episodes < 1 or args.workers < 1 or args.random_actions < 1:
        parser.error("--episodes, --workers and --random-actions must be at least 1")
    torch.set_num_threads(1)
    horizon = get_task("blockpush").horizon
    policies: list[tuple[str, Callable[[], Policy], int]] = [
        ("oracle", lambda: None, horizon),
        ("random", lambda: make_random(0), args.random_actions),
    ]
    learner = None
    if args.model:
        from lcgym_algos import load_learner

        learner = load_learner(args.model)
        policies.append((f"learner ({learner.name})", lambda: make_learned(learner), horizon))
    print(f"load average at start: {os.getloadavg()[0]:.1f} (this machine: {os.cpu_count()} cores)")
    print(
        "| policy | env | s / episode | CPU s / episode | actions / episode "
        "| control steps / action |"
    )
    print("|---|---|---:|---:|---:|---:|")
    identical = []
    for name, make_policy, max_actions in policies:
        traces = []
        for labels in (True, False):  # old, new: one after the other, under the same load
            cost, trace = episodes_cost(make_policy(), labels, args.episodes, max_actions)
            traces.append(trace)
            env = "labelled (old)" if labels else "base (new)"
            print(
                f"| {name} | {env} | {cost['s']:.2f} | {cost['cpu_s']:.2f} | "
                f"{cost['actions']:.0f} | {cost['control']:.2f} |",
                flush=True,
            )
        identical.append(f"{name} {traces[0] == traces[1]}")
    print(f"observations bit-identical on both envs: {', '.join(identical)}")
    if learner is None:
        return
    timings, records = {}, {}
    started = time.perf_counter()
    records["old"] = evaluate(learner, episodes=args.episodes, labels=True)
    timings["old"] = (time.perf_counter() - started) / args.episodes
    started = time.perf_counter()
    records["new, 1 process"] = evaluate(learner, episodes=args.episodes)
    timings["new, 1 process"] = (time.perf_counter() - started) / args.episodes
    workers = f"new, {args.workers} processes"
    with RolloutPool(args.workers) as pool:  # as a bench run: one pool for its evaluations
        started = time.perf_counter()
        evaluate(learner, episodes=args.episodes, workers=pool)
        cold = time.perf_counter() - started
        started = time.perf_counter()
        records[workers] = evaluate(learner, episodes=args.episodes, workers=pool)
        timings[workers] = (time.perf_counter() - started) / args.episodes
    pool_start = max(0.0, cold - timings[workers] * args.episodes)
    same = all(r == records["old"] for r in records.values())
    print(f"\nlcgym_algos.evaluate, {args.episodes} episodes each, records identical: {same}")
    for way, seconds in timings.items():
        print(f"  {way}: {seconds:.2f} s / episode (wall)")
    print(f"  starting the {args.workers} processes (once per run): {pool_start:.1f} s")
    before, endpoint, old_eps, new_eps, final = run_schedule(args.protocol, args.algo)
    old_total = before * old_eps + endpoint * final
    new_total = before * new_eps + endpoint * final
    old_s = old_total * timings["old"]
    print(
        f"\n{args.protocol} {args.algo} run on BlockPush: {before} evaluations of {old_eps} "
        f"(new: {new_eps}) episodes before the endpoint + {endpoint} of {final}; episodes old "
        f"{old_total}, new {new_total}"
    )
    print(f"  old: {old_s / 60:.1f} min of evaluation")
    for way in list(timings)[1:]:
        new_s = new_total * timings[way] + (pool_start if way == workers else 0.0)
        print(f"  {way}: {new_s / 60:.1f} min, ratio new / old {new_s / old_s:.2f}")
    print(f"load average at the end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
