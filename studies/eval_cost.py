"""What an evaluation episode costs against the simulator's own cost (issue 37 §2).

Per task, the bench's evaluation (``lcgym_algos.evaluate``: envs in lockstep, the policy on
the batch, the base env under its horizon for a session that reads no labels) is timed on
fresh envs (as every evaluation was before :class:`EnvCache`) and on the envs a
:class:`RolloutPool` keeps (as a bench run's evaluations now are), and its actions are
recorded; the same episodes are then replayed action for action on a bare base env
(``task.make_base_env()``, one env, no policy, no wrapper): the simulator's own cost for the
same steps. The replay must reproduce every episode's length and success (checked), so both
sides step the same states.

Then a run's evaluations both ways, interleaved: ``--evaluations`` evaluations of
``--episodes`` episodes on fresh envs and as many on the envs one :class:`RolloutPool` keeps,
alternating; CPU seconds per evaluation and whether the records agree.

Policies: uniform random actions in the task's action box on every task (no data needed;
its episodes mostly run to the horizon), and BC trained ``--updates`` updates on the task's
D_E where its datasets are under ``--root``. CPU seconds are this process's
(``time.process_time``, one torch thread): what the work costs on an idle core.

    python studies/eval_cost.py --tasks boxclose,maze --episodes 20 --root data/minari
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np
import torch

import lcgym  # noqa: F401  (registers the tasks)
from lcgym.core.task import Task, get_task, list_tasks
from lcgym.data.collection import EVAL_SEED_OFFSET
from lcgym_algos.evaluation import (
    EpisodeRecord,
    Recording,
    RolloutPool,
    StatelessSession,
    evaluate,
)


class PolicyLearner:
    """A learner stand-in for :func:`evaluate`: ``policy(obs) -> actions`` on the batch."""

    def __init__(self, task: Task, policy: Any) -> None:
        self.task, self.policy = task, policy

    def session(self, n_envs: int) -> StatelessSession:
        return StatelessSession(self, n_envs)

    def predict(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(self.policy(obs), dtype=np.float32)


def recorder(task: Task, policy: Any) -> Recording:
    """``policy``'s evaluation, its episodes' steps kept."""
    return Recording(PolicyLearner(task, policy))


def random_policy(task: Task, seed: int = 0) -> Any:
    """Uniform random actions in the task's action box (seeded generator)."""
    rng = np.random.default_rng(seed)
    low, high = np.asarray(task.action_low), np.asarray(task.action_high)
    return lambda obs: rng.uniform(low, high, size=(len(obs), task.act_dim))


def bc_policy(task: Task, root: str, updates: int) -> Any | None:
    """BC (the task's recipe) after ``updates`` updates on D_E; None without its datasets."""
    from lcgym_algos.api import make_learner
    from lcgym_algos.data import load_task_data

    try:
        expert = load_task_data(task.name, "expert", root)
        general = load_task_data(task.name, "general", root)
    except FileNotFoundError:
        return None
    learner = make_learner("bc", task=task.name, device="cpu", log_every=10**9)
    learner.fit(expert, general, steps=updates, progress=False)
    return learner.predict


def replay(task: Task, steps: dict[int, list[tuple[np.ndarray, np.ndarray]]]):
    """CPU seconds of stepping the recorded episodes (:class:`Recording` steps) on one bare
    base env, and their records."""
    env = task.make_base_env()
    records = []
    start = time.process_time()
    for k in sorted(steps):
        env.reset(seed=EVAL_SEED_OFFSET + k)
        ret, info = 0.0, {}
        for _, action in steps[k]:
            _, reward, _, _, info = env.step(task.check_action(action))
            ret += float(reward)
        records.append(
            EpisodeRecord(EVAL_SEED_OFFSET + k, bool(info["success"]), len(steps[k]), ret)
        )
    seconds = time.process_time() - start
    env.close()
    return seconds, records


def measure(task: Task, name: str, policy: Any, episodes: int, n_envs: int) -> str:
    """One table row: the evaluation on fresh envs and on a pool's kept envs (after one
    untimed evaluation made them) vs the replay, CPU seconds per 100 episodes."""
    recording = recorder(task, policy())
    start = time.process_time()
    records = evaluate(recording, episodes=episodes, n_envs=n_envs)
    fresh_s = time.process_time() - start
    with RolloutPool(1) as pool:
        evaluate(recorder(task, policy()), episodes=episodes, n_envs=n_envs, workers=pool)
        start = time.process_time()
        kept = evaluate(recorder(task, policy()), episodes=episodes, n_envs=n_envs, workers=pool)
        kept_s = time.process_time() - start
    raw_s, replayed = replay(task, recording.steps)
    same = [(r.success, r.length) for r in records] == [(r.success, r.length) for r in replayed]
    same = same and kept == records
    steps = sum(r.length for r in records)
    per100 = 100 / episodes
    return (
        f"| {task.name} | {name} | {episodes} | {steps / episodes:.1f} | "
        f"{np.mean([r.success for r in records]):.0%} | {steps / raw_s:.0f} | "
        f"{raw_s * per100:.1f} | {fresh_s * per100:.1f} | {kept_s * per100:.1f} | "
        f"{fresh_s / raw_s:.2f} | {kept_s / raw_s:.2f} | {'yes' if same else 'NO'} |"
    )


def kept_vs_fresh(task: Task, name: str, policy: Any, episodes: int, evaluations: int) -> str:
    """One row: CPU s per evaluation on fresh envs vs on a pool's kept envs, alternating one
    evaluation each way (``policy()``: a new policy per evaluation; the pool's envs made by an
    untimed first evaluation), and whether every evaluation's records agree."""
    seconds = {"fresh": 0.0, "kept": 0.0}
    same = True
    with RolloutPool(1) as pool:
        evaluate(recorder(task, policy()), episodes, workers=pool)
        for _ in range(evaluations):
            records = {}
            for way, workers in (("fresh", 1), ("kept", pool)):
                start = time.process_time()
                records[way] = evaluate(recorder(task, policy()), episodes, workers=workers)
                seconds[way] += time.process_time() - start
            same = same and records["fresh"] == records["kept"]
    fresh_s, kept_s = seconds["fresh"] / evaluations, seconds["kept"] / evaluations
    return (
        f"| {task.name} | {name} | {evaluations} x {episodes} | {fresh_s:.2f} | {kept_s:.2f} | "
        f"{kept_s / fresh_s:.2f} | {'yes' if same else 'NO'} |"
    )


KEPT_HEADER = (
    "| task | policy | evaluations x episodes | fresh envs CPU s / evaluation | kept envs | "
    "kept / fresh | records identical |\n|---|---|---|---:|---:|---:|---|"
)

HEADER = (
    "| task | policy | episodes | steps / episode | success | raw env steps / CPU s | "
    "CPU s / 100 ep.: raw | evaluation, fresh envs | kept envs | fresh ÷ raw | kept ÷ raw | "
    "records identical |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", default=",".join(t.name for t in list_tasks()))
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--n-envs", type=int, default=10, help="the bench's lockstep envs")
    parser.add_argument("--updates", type=int, default=1000, help="BC's updates")
    parser.add_argument("--evaluations", type=int, default=4, help="each way, kept vs fresh")
    parser.add_argument("--root", default=None, help="Minari datasets folder")
    args = parser.parse_args()
    known = {t.name for t in list_tasks()}
    if unknown := sorted(set(args.tasks.split(",")) - known):
        parser.error(f"--tasks: unknown {', '.join(unknown)} (known: {', '.join(sorted(known))})")
    if min(args.episodes, args.n_envs, args.evaluations) < 1:
        parser.error("--episodes, --n-envs and --evaluations must be at least 1")
    torch.set_num_threads(1)
    print(HEADER, flush=True)
    policies = {}
    for name in args.tasks.split(","):
        task = get_task(name)
        # factories: each evaluation gets its policy afresh (the random one re-seeded)
        policies[name] = {"random": lambda task=task: random_policy(task)}
        bc = bc_policy(task, args.root, args.updates)
        if bc is not None:
            policies[name][f"BC, {args.updates} updates"] = lambda bc=bc: bc
        for label, policy in policies[name].items():
            print(measure(task, label, policy, args.episodes, args.n_envs), flush=True)
    print("\n" + KEPT_HEADER, flush=True)
    for name, named in policies.items():
        for label, policy in named.items():
            row = kept_vs_fresh(get_task(name), label, policy, args.episodes, args.evaluations)
            print(row, flush=True)


if __name__ == "__main__":
    main()
