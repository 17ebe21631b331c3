"""BC's policies on BlockPush's dims, side by side: CPU seconds per update and per action.

    python studies/bc_policy_speed.py [--rounds 3] [--batch 256]

One torch thread. The data are synthetic (BlockPush's 16-D observations and 2-D actions, seeded
normal observations and uniform actions in the action box, episodes of 100 steps): the cost of
an update does not depend on the values. Each policy's updates are the run loop's
(``Learner.train_step`` on :class:`~lcgym_algos.loop.Batches`), rounds interleaved; CPU time
(``time.process_time``) is what the work cost even when other processes share the core. An
action is one ``act`` call for 10 envs (evaluation's batch), the cost of every executed step at
``action_horizon`` 1. Prints Markdown.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from lcgym.core.task import get_task
from lcgym_algos import make_learner
from lcgym_algos.data import Normalizer, TransitionData
from lcgym_algos.loop import Batches

POLICIES = {
    "MLP [256, 256] (BlockPush's former BC)": {"policy": "mlp", "hidden": (256, 256)},
    "UNet [256, 512, 1024] (the paper's)": {"policy": "unet", "dims": (256, 512, 1024)},
    "UNet [32, 64, 128] (cpu-v2's DP channels)": {"policy": "unet", "dims": (32, 64, 128)},
}


def synthetic_data(task: str, episodes: int, steps: int, seed: int) -> TransitionData:
    """``episodes`` × ``steps`` transitions of ``task``'s shapes from a seeded generator."""
    spec = get_task(task)
    rng = np.random.default_rng(seed)
    n = episodes * steps
    obs = torch.as_tensor(rng.normal(size=(n, spec.obs_dim)), dtype=torch.float32)
    low, high = spec.action_space.low, spec.action_space.high
    action = torch.as_tensor(rng.uniform(low, high, size=(n, spec.act_dim)), dtype=torch.float32)
    return TransitionData(
        task=spec.name,
        obs=obs,
        action=action,
        next_obs=obs.roll(-1, dims=0),
        labels=[""] * n,
        codes=torch.zeros(n, 1, dtype=torch.int64),
        label_reward=torch.zeros(n),
        terminals=torch.zeros(n, dtype=torch.bool),
        timeouts=torch.zeros(n, dtype=torch.bool),
        is_expert=torch.ones(n, dtype=torch.bool),
        episode=torch.arange(episodes).repeat_interleave(steps),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="blockpush")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--seconds", type=float, default=20.0, help="CPU seconds per round")
    args = parser.parse_args()
    torch.set_num_threads(1)
    data = synthetic_data(args.task, episodes=50, steps=100, seed=0)
    learners, batches = {}, {}
    for name, fields in POLICIES.items():
        learner = make_learner("bc", task=args.task, device="cpu", batch_size=args.batch, **fields)
        learner.normalizer = Normalizer.fit(data)
        learner.create()
        learners[name], batches[name] = learner, Batches(learner, {"expert": data})
        learner.train_step(batches[name])  # warm-up
    update_s: dict[str, list[float]] = {name: [] for name in POLICIES}
    act_s: dict[str, list[float]] = {name: [] for name in POLICIES}
    obs = data.obs[:10]
    for _ in range(args.rounds):
        for name, learner in learners.items():
            start, count = time.process_time(), 0
            while time.process_time() - start < args.seconds or count < 2:
                learner.train_step(batches[name])
                count += 1
            update_s[name].append((time.process_time() - start) / count)
            with torch.no_grad():
                start = time.process_time()
                for _ in range(20):
                    learner.act(obs)
                act_s[name].append((time.process_time() - start) / 20)
    print(f"{args.task} dims, batch {args.batch}, {args.rounds} rounds, one torch thread\n")
    print("| policy | parameters | s / update | updates / s | ms / action (10 envs) |")
    print("|---|---:|---:|---:|---:|")
    for name, learner in learners.items():
        params = sum(p.numel() for p in learner.policy.parameters())
        s = float(np.median(update_s[name]))
        ms = 1000 * float(np.median(act_s[name]))
        print(f"| {name} | {params:,} | {s:.4f} | {1 / s:.1f} | {ms:.2f} |")


if __name__ == "__main__":
    main()
