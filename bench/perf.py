"""Performance benchmarks: ratios measured side by side (interleaved rounds) in one run.

    python bench/perf.py --root data/minari [--parts labelling,relabel,critique,loop,dp]

Parts:
* labelling: labelled env steps/s ÷ raw base-env steps/s (same actions, same seeds); goal ≥ 0.8
* relabel:   label generator applied to a stored dataset, labels/s
* critique:  LC-BC updates/s with the cached expert critic loss ÷ recomputed (goal ≥ 1.8) and
             LC-BC ÷ BC per update, tiny captioner (and smollm2-135m with --smollm2)
* loop:      BC ``fit`` steps/s ÷ a minimal hand-written torch loop (same MLP, batches); goal ≥ 0.9
* dp:        DP action latency, DDPM (100 steps) vs DDIM (10 steps), with each one's success
* parking-obs: Parking base env with lcgym's numpy observation ÷ highway-env's pandas path
Prints Markdown; one torch thread throughout.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import torch

import lcgym
from lcgym.data import load_episodes
from lcgym.data.collection import datasets_root, use_datasets_root
from lcgym.data.relabel import relabel
from lcgym_algos import evaluate, load_task_data, make_learner, success_rate
from lcgym_algos.loop import expert_batches


def timed(fn, *args) -> float:
    start = time.perf_counter()
    fn(*args)
    return time.perf_counter() - start


def _drive(env: gym.Env, actions: np.ndarray, horizon: int) -> None:
    """Step ``env`` through ``actions``, resetting at episode ends and every ``horizon`` steps."""
    env.reset(seed=0)
    for i, action in enumerate(actions):
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated or (i + 1) % horizon == 0:
            env.reset(seed=i)


def parking_observation(steps: int, rounds: int) -> list[str]:
    """Parking base-env steps/s, numpy observation vs highway-env's pandas path."""
    from lcgym.tasks.parking import ParkingTaskEnv

    envs = {flag: ParkingTaskEnv(numpy_observation=flag) for flag in (True, False)}
    actions = np.random.default_rng(0).uniform(-1, 1, size=(steps, 2)).astype(np.float32)
    seconds = {True: 0.0, False: 0.0}
    for _ in range(rounds):
        for flag, env in envs.items():
            seconds[flag] += timed(_drive, env, actions, 80)
    rate = {flag: steps * rounds / s for flag, s in seconds.items()}
    return [
        "| observation | steps/s |",
        "|---|---:|",
        f"| highway-env (pandas) | {rate[False]:.0f} |",
        f"| lcgym (numpy) | {rate[True]:.0f} |",
        f"| ratio | {rate[True] / rate[False]:.2f} |",
    ]


def labelling(tasks: list[str], steps: int, rounds: int) -> list[str]:
    rows = ["| task | raw steps/s | labelled steps/s | ratio |", "|---|---:|---:|---:|"]
    for name in tasks:
        task = lcgym.get_task(name)
        raw, labelled = task.make_base_env(), gym.make(task.env_id)
        space = raw.action_space
        rng = np.random.default_rng(0)
        actions = rng.uniform(space.low, space.high, size=(steps, task.act_dim)).astype(np.float32)

        t_raw = t_lab = 0.0
        for _ in range(rounds):
            t_raw += timed(_drive, raw, actions, task.horizon)
            t_lab += timed(_drive, labelled, actions, task.horizon)
        n = steps * rounds
        rows.append(f"| {name} | {n / t_raw:.0f} | {n / t_lab:.0f} | {t_raw / t_lab:.2f} |")
    return rows


def relabelling(tasks: list[str], root: str, episodes: int) -> list[str]:
    rows = ["| task | episodes | labels | labels/s |", "|---|---:|---:|---:|"]
    for name in tasks:
        task = lcgym.get_task(name)
        with use_datasets_root(datasets_root(root)):
            eps = load_episodes(task.dataset_id("general"))[:episodes]
        labels = sum(e.steps for e in eps)
        seconds = timed(relabel, name, eps)
        rows.append(f"| {name} | {len(eps)} | {labels} | {labels / seconds:.0f} |")
    return rows


def _updates_per_second(learner, expert, n: int, rounds: int) -> float:
    batches = expert_batches(learner, expert)
    optimizer = learner.optimizers()["policy"]

    def go() -> None:
        for _ in range(n):
            optimizer.zero_grad(set_to_none=True)
            learner.losses(next(batches))["loss"].backward()
            optimizer.step()

    go()  # warm-up
    return n * rounds / sum(timed(go) for _ in range(rounds))


def critique(task: str, root: str, updates: int, rounds: int, smollm2: bool) -> list[str]:
    """Per-update throughput; D_E is cut to 512 transitions (the one-off cache pass over D_E is
    not part of an update) and the captioner is barely trained (speed does not depend on it)."""
    expert = load_task_data(task, "expert", root)
    expert = expert.subset(torch.arange(len(expert)) < 512)
    general = load_task_data(task, "general", root)
    general = general.subset(torch.arange(len(general)) < 2048)
    rows = [
        "| captioner | BC upd/s | LC-BC cached upd/s | LC-BC recomputed upd/s | "
        "cached ÷ recomputed | LC-BC ÷ BC |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    backbones = ["tiny"] + (["smollm2-135m"] if smollm2 else [])
    bc = make_learner("bc", task=task, device="cpu", batch_size=128)
    bc.fit(expert, general, steps=1, progress=False)
    for backbone in backbones:
        small = backbone != "tiny"
        n = 2 if small else updates
        critic = {
            "critic.backbone": backbone,
            "critic.projector_steps": 2,
            "critic.steps": 2,
            "critic.batch_size": 16,
            "critic.projector_batch_size": 16,
        }
        cached = make_learner(
            "lc-bc",
            task=task,
            device="cpu",
            batch_size=16 if small else 128,
            grad_accum=1,
            **critic,
        )
        cached.fit(expert, general, steps=1, progress=False)
        recomputed = make_learner(
            "lc-bc",
            task=task,
            device="cpu",
            batch_size=16 if small else 128,
            grad_accum=1,
            recompute_expert_loss=True,
            **critic,
        )
        recomputed.critic = cached.critic
        recomputed.fit(expert, general, steps=1, progress=False)
        bc.config.batch_size = 16 if small else 128
        r_bc = _updates_per_second(bc, expert, n * 5, rounds)
        r_cached = _updates_per_second(cached, expert, n, rounds)
        r_recomputed = _updates_per_second(recomputed, expert, n, rounds)
        rows.append(
            f"| {backbone} (batch {bc.config.batch_size}) | {r_bc:.1f} | {r_cached:.2f} | "
            f"{r_recomputed:.2f} | {r_cached / r_recomputed:.2f} | {r_cached / r_bc:.3f} |"
        )
    return rows


def loop(task: str, root: str, steps: int, rounds: int) -> list[str]:
    expert = load_task_data(task, "expert", root)
    general = load_task_data(task, "general", root)
    ours = make_learner("bc", task=task, device="cpu", log_every=10**9)
    ours.fit(expert, general, steps=1, progress=False)
    normalizer = ours.normalizer
    obs, act = normalizer.obs(expert.obs), normalizer.action(expert.action)
    policy = make_learner("bc", task=task, device="cpu").create().policy
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-2)
    generator = torch.Generator().manual_seed(0)

    def minimal() -> None:
        done = 0
        while done < steps:
            order = torch.randperm(len(obs), generator=generator)
            for start in range(0, len(obs) - 127, 128):
                index = order[start : start + 128]
                optimizer.zero_grad(set_to_none=True)
                loss = ((policy(obs[index]) - act[index]) ** 2).sum(-1).mean()
                loss.backward()
                optimizer.step()
                done += 1
                if done == steps:
                    return

    def fit() -> None:
        ours.fit(expert, general, steps=ours.step + steps, progress=False)

    t_min = t_ours = 0.0
    for _ in range(rounds):
        t_min += timed(minimal)
        t_ours += timed(fit)
    n = steps * rounds
    return [
        "| loop | steps/s |",
        "|---|---:|",
        f"| minimal torch loop | {n / t_min:.0f} |",
        f"| lcgym_algos BC fit | {n / t_ours:.0f} |",
        f"| ratio | {t_min / t_ours:.2f} |",
    ]


def dp(task: str, root: str, steps: int, episodes: int) -> list[str]:
    expert = load_task_data(task, "expert", root)
    general = load_task_data(task, "general", root)
    learner = make_learner(
        "dp", task=task, device="cpu", dims=(32, 64, 128), batch_size=64, steps=steps
    )
    learner.fit(expert, general, progress=False)
    obs = expert.obs[:1].numpy()
    rows = ["| sampler | denoising steps | ms / action | success |", "|---|---:|---:|---:|"]
    for sampler, sample_steps in (("ddpm", learner.config.diffusion_steps), ("ddim", 10)):
        learner.config.sampler, learner.config.sample_steps = sampler, sample_steps
        learner.predict(obs)
        reps = 20
        start = time.perf_counter()
        for _ in range(reps):
            learner.predict(obs)
        ms = 1000 * (time.perf_counter() - start) / reps
        success = success_rate(evaluate(learner, episodes=episodes))
        rows.append(f"| {sampler} | {sample_steps} | {ms:.1f} | {100 * success:.0f}% |")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--root", default="data/minari")
    parser.add_argument("--tasks", default="sweep,boxclose")
    parser.add_argument("--parts", default="labelling,relabel,critique,loop,dp")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--smollm2", action="store_true", help="also time the 135M captioner")
    parser.add_argument("--dp-steps", type=int, default=3000)
    parser.add_argument("--episodes", type=int, default=50)
    args = parser.parse_args()
    torch.set_num_threads(1)
    tasks = args.tasks.split(",")
    parts = args.parts.split(",")
    sections = {
        "labelling": lambda: labelling(tasks, 300, args.rounds),
        "relabel": lambda: relabelling(tasks, args.root, 300),
        "critique": lambda: critique(tasks[-1], args.root, 20, args.rounds, args.smollm2),
        "loop": lambda: loop(tasks[-1], args.root, 500, args.rounds),
        "dp": lambda: dp(tasks[-1], args.root, args.dp_steps, args.episodes),
        "parking-obs": lambda: parking_observation(300, args.rounds),
    }
    for part in parts:
        print(f"\n### {part}\n")
        print("\n".join(sections[part]()), flush=True)


if __name__ == "__main__":
    main()
