"""Performance benchmarks: ratios measured side by side (interleaved rounds) in one run.

    python studies/perf.py --root data/minari [--parts labelling,relabel,critique,loop,dp]

Parts:
* labelling: labelled env steps/s ÷ raw base-env steps/s (same actions, same seeds); goal ≥ 0.8
* relabel:   label generator applied to a stored dataset, labels/s
* critique:  LC-BC updates/s of the captioner's paths side by side: the old full pass with one
             hinge, the new frozen fast path (cached instruction keys/values, label-position
             logits, length groups; goal ≥ 2× the old), the hinge per 16 with m = all / 4 / 2
             micro-batches, the recomputed expert loss, and BC; with each path's L_LC and
             ∂L_LC/∂â against the old path's on one batch (tiny; smollm2-135m with --smollm2)
* loop:      BC ``fit`` steps/s ÷ a minimal hand-written torch loop (same MLP, batches); goal ≥ 0.9
* dp:        DP action latency, DDPM (100 steps) vs DDIM (10 steps), with each one's success
* dp-unet:   a UNet learner of --protocol (``--learner``, default dp) with the UNet's
             convolutions as im2col matrix products (lcgym_algos.dp.UnfoldConv1d) vs torch's
             (oneDNN), from one state, side by side: CPU s per update, ms per planned action
             at the evaluation's 10 envs, evaluation s per 10 episodes, max |Δloss|
* parking-obs: Parking base env with lcgym's numpy observation ÷ highway-env's pandas path
* critique-profile: torch.profiler breakdown of an LC-BC update (batch 128), old path vs new
* budget:    per-run cost (critic, policy updates, evaluations) of every learner of --protocol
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
from lcgym_algos.config import critic_of
from lcgym_algos.loop import expert_batches, policy_bounds


def timed(fn, *args) -> float:
    start = time.perf_counter()
    fn(*args)
    return time.perf_counter() - start


def timed_both(fn, *args) -> tuple[float, float]:
    """(wall seconds, this process's CPU seconds) of ``fn(*args)``; with one torch thread the
    CPU time is what the work cost, even when other processes share the core."""
    wall, cpu = time.perf_counter(), time.process_time()
    fn(*args)
    return time.perf_counter() - wall, time.process_time() - cpu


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


def task_data(task: str, kind: str, root: str, version: int | None = None):
    """D_E / D_G of ``task``; ``version`` reads ``lcgym/<task>/<kind>-v<version>`` instead of
    the task's current dataset version (e.g. an older full-size build)."""
    if version is None:
        return load_task_data(task, kind, root)
    import minari

    from lcgym.data.episodes import load_episodes as episodes_of
    from lcgym_algos.data import TransitionData

    spec = lcgym.get_task(task)
    with use_datasets_root(datasets_root(root)):
        dataset = minari.load_dataset(f"lcgym/{spec.name}/{kind}-v{version}")
    return TransitionData.from_episodes(spec, episodes_of(dataset))


def _update(learner, batches, optimizer) -> None:
    optimizer.zero_grad(set_to_none=True)
    learner.losses(next(batches))["loss"].backward()
    optimizer.step()


def _run(learner, batches, optimizer, n: int) -> None:
    for _ in range(n):
        _update(learner, batches, optimizer)


CRITIQUE_PATHS = {
    # name: (captioner fast path, lc_group, lc_microbatches, recompute expert loss)
    "old: full pass, one hinge": (False, 0, 0, False),
    "new: one hinge": (True, 0, 0, False),
    "new: hinge per 16, m = all": (True, 16, 0, False),
    "new: m = 4": (True, 16, 4, False),
    "new: m = 2": (True, 16, 2, False),
    "new: m = all, expert loss recomputed": (True, 16, 0, True),
}


def _set_path(learner, path: tuple[bool, int, int, bool]) -> None:
    fast, group, microbatches, recompute = path
    learner.critic.prefix_cache = fast
    learner.config.lc_group, learner.config.lc_microbatches = group, microbatches
    learner.critique.recompute = recompute


def _critique_loss(learner, batch: dict, path: tuple[bool, int, int, bool]):
    """(L_LC, ∂L_LC/∂â) of ``batch`` at the policy's actions under ``path``."""
    _set_path(learner, path)
    action = learner.policy(batch["obs"]).detach().requires_grad_(True)
    config = learner.config
    lc = learner.critique.loss(
        batch["index"], batch["obs"], action, None, config.lc_group, config.lc_microbatches
    )
    (grad,) = torch.autograd.grad(lc, action)
    return lc.detach(), grad


def critique(
    task: str, root: str, updates: int, rounds: int, smollm2: bool, version: int | None
) -> list[str]:
    """LC-BC updates/s, old captioner path vs new, side by side (interleaved rounds, one
    learner and one captioner; every path's setting applied before its timed segment).

    D_E is cut to 512 transitions (the one-off cache pass over D_E is not part of an update) and
    the captioner is barely trained (speed does not depend on its weights). The loss columns
    compare each path's L_LC and ∂L_LC/∂â on one batch with the old path's (same grouping)."""
    expert = task_data(task, "expert", root, version)
    expert = expert.subset(torch.arange(len(expert)) < 512)
    general = task_data(task, "general", root, version)
    general = general.subset(torch.arange(len(general)) < 2048)
    rows = [
        "| captioner | path | upd/s | ÷ old | upd/CPU-s | ÷ old | ÷ BC | max |ΔL_LC| | "
        "max |Δ∂L_LC/∂â| |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    backbones = ["tiny"] + (["smollm2-135m"] if smollm2 else [])
    for backbone in backbones:
        small = backbone != "tiny"
        batch_size = 16 if small else 128
        n = 2 if small else updates
        critic = {
            "critic.backbone": backbone,
            "critic.projector_steps": 2,
            "critic.steps": 2,
            "critic.batch_size": 16,
            "critic.projector_batch_size": 16,
        }
        learner = make_learner(
            "lc-bc", task=task, device="cpu", batch_size=batch_size, grad_accum=1, **critic
        )
        learner.fit(expert, general, steps=1, progress=False)
        bc = make_learner("bc", task=task, device="cpu", batch_size=batch_size)
        bc.fit(expert, general, steps=1, progress=False)
        paths = dict(CRITIQUE_PATHS)
        if small:  # batch 16 is one group: m and the grouping do not apply
            paths = {k: v for k, v in paths.items() if not v[0] or (v[1], v[2]) == (16, 0)}
        batch = next(expert_batches(learner, expert))
        diffs = {}
        for name, path in paths.items():
            lc, grad = _critique_loss(learner, batch, path)
            ref_lc, ref_grad = _critique_loss(learner, batch, (False, *path[1:3], False))
            diffs[name] = (float((lc - ref_lc).abs()), float((grad - ref_grad).abs().max()))
        streams = {name: expert_batches(learner, expert) for name in paths}
        optimizer = learner.optimizers()["policy"]
        bc_stream, bc_optimizer = expert_batches(bc, expert), bc.optimizers()["policy"]
        _run(bc, bc_stream, bc_optimizer, 1)  # warm-up
        for name, path in paths.items():
            _set_path(learner, path)
            _run(learner, streams[name], optimizer, 1)
        seconds = {name: [0.0, 0.0] for name in ["BC", *paths]}
        for _ in range(rounds):
            wall, cpu = timed_both(_run, bc, bc_stream, bc_optimizer, n * 5)
            seconds["BC"][0] += wall / 5
            seconds["BC"][1] += cpu / 5
            for name, path in paths.items():
                _set_path(learner, path)
                wall, cpu = timed_both(_run, learner, streams[name], optimizer, n)
                seconds[name][0] += wall
                seconds[name][1] += cpu
        rate = {name: (n * rounds / w, n * rounds / c) for name, (w, c) in seconds.items()}
        old = rate["old: full pass, one hinge"]
        bc_rate = rate["BC"]
        rows.append(
            f"| {backbone} (batch {batch_size}) | BC | {bc_rate[0]:.1f} | | {bc_rate[1]:.1f} "
            "| | | | |"
        )
        for name in paths:
            wall, cpu = rate[name]
            d_lc, d_grad = diffs[name]
            rows.append(
                f"| | {name} | {wall:.2f} | {wall / old[0]:.2f} | {cpu:.2f} | {cpu / old[1]:.2f} "
                f"| {wall / bc_rate[0]:.3f} | {d_lc:.1e} | {d_grad:.1e} |"
            )
    return rows


PROFILE_GROUPS = {
    "matmul (linear layers, lm_head)": ("aten::mm", "aten::addmm", "aten::bmm", "aten::matmul"),
    "attention kernel": ("scaled_dot_product",),
    "log-softmax / cross-entropy": ("log_softmax", "nll_loss", "cross_entropy"),
    "elementwise (RoPE, RMSNorm, SiLU, residuals)": (
        "aten::mul", "aten::add", "aten::neg", "aten::pow", "aten::rsqrt", "aten::mean",
        "aten::div", "aten::silu", "aten::gelu", "aten::sub", "aten::sum", "aten::where",
        "aten::clamp", "aten::cos", "aten::sin", "aten::exp", "aten::masked_fill",
    ),
    "copies, zero-fills, concatenation, indexing": (
        "aten::copy_", "aten::fill_", "aten::zero_", "aten::cat", "aten::index", "aten::nonzero",
        "aten::index_add", "aten::repeat_interleave", "aten::sort", "aten::argsort",
        "aten::embedding", "aten::gather", "aten::scatter", "aten::_to_copy",
    ),
    "optimizer (Adam)": (
        "Optimizer.step", "_foreach", "aten::lerp", "aten::addcmul", "aten::addcdiv",
    ),
}  # fmt: skip


def _profile_groups(fn) -> dict[str, float]:
    """Self CPU milliseconds of ``fn()`` per group of :data:`PROFILE_GROUPS` (+ ``other``)."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        fn()
    totals = dict.fromkeys([*PROFILE_GROUPS, "other ops"], 0.0)
    for event in prof.key_averages():
        group = next(
            (g for g, keys in PROFILE_GROUPS.items() if any(k in event.key for k in keys)),
            "other ops",
        )
        totals[group] += event.self_cpu_time_total / 1000
    return totals


def _small_lc_bc(task: str, root: str, version: int | None = None):
    """(LC-BC at batch 128 with a barely trained tiny captioner, its D_E cut to 512 rows): what
    the profiles time (speed does not depend on the captioner's weights)."""
    expert = task_data(task, "expert", root, version)
    expert = expert.subset(torch.arange(len(expert)) < 512)
    general = task_data(task, "general", root, version)
    general = general.subset(torch.arange(len(general)) < 2048)
    critic = {"critic.projector_steps": 2, "critic.steps": 2}
    learner = make_learner("lc-bc", task=task, device="cpu", batch_size=128, grad_accum=1, **critic)
    learner.fit(expert, general, steps=1, progress=False)
    return learner, expert


def critique_profile(task: str, root: str, updates: int, version: int | None) -> list[str]:
    """torch.profiler breakdown of LC-BC updates (batch 128, tiny captioner of the CPU
    protocol), old path vs new, in ms per update (self CPU time; wall time per update too)."""
    learner, expert = _small_lc_bc(task, root, version)
    lengths = learner.critique.targets["mask"].sum(dim=1).float()
    optimizer = learner.optimizers()["policy"]
    paths = {"old": CRITIQUE_PATHS["old: full pass, one hinge"]}
    paths["new"] = CRITIQUE_PATHS["new: hinge per 16, m = all"]
    columns = {}
    for name, path in paths.items():
        _set_path(learner, path)
        stream = expert_batches(learner, expert)
        _run(learner, stream, optimizer, 2)
        wall = timed(_run, learner, stream, optimizer, updates)
        groups = _profile_groups(lambda s=stream: _run(learner, s, optimizer, updates))
        columns[name] = {
            **{g: t / updates for g, t in groups.items()},
            "wall": 1000 * wall / updates,
        }
    rows = [
        f"instruction: {len(learner.critic.instruction_ids)} tokens; label + <eos>: mean "
        f"{lengths.mean():.1f}, max {lengths.max():.0f} tokens; {updates} updates per path",
        "",
        "| ms per update | old | new |",
        "|---|---:|---:|",
    ]
    for group in [*PROFILE_GROUPS, "other ops"]:
        rows.append(f"| {group} | {columns['old'][group]:.1f} | {columns['new'][group]:.1f} |")
    total = {name: sum(v for k, v in col.items() if k != "wall") for name, col in columns.items()}
    rows.append(f"| total self CPU (profiled) | {total['old']:.1f} | {total['new']:.1f} |")
    wall = {name: col["wall"] for name, col in columns.items()}
    rows.append(f"| wall time (not profiled) | {wall['old']:.1f} | {wall['new']:.1f} |")
    return rows


def critique_compile(task: str, root: str, updates: int, rounds: int) -> list[str]:
    """L_LC and ∂L_LC/∂â of the new captioner path (one hinge, batch 128, tiny captioner),
    eager vs ``torch.compile``d suffix (dynamic shapes: the label groups' widths vary),
    interleaved rounds of the same batches, CPU time; the first compiled call's compile time
    and the largest differences in loss and action gradient."""
    learner, expert = _small_lc_bc(task, root)
    path = CRITIQUE_PATHS["new: one hinge"]
    stream = expert_batches(learner, expert)
    batches = [next(stream) for _ in range(updates)]
    captioner = learner.critic
    suffix = {"eager": captioner._llama_suffix}
    suffix["compiled"] = torch.compile(suffix["eager"], dynamic=True)

    def losses(name: str) -> list:
        captioner._llama_suffix = suffix[name]
        return [_critique_loss(learner, batch, path) for batch in batches]

    reference = losses("eager")
    started = time.perf_counter()
    compiled = losses("compiled")
    compile_s = time.perf_counter() - started
    d_lc = max(float((a - b).abs()) for (a, _), (b, _) in zip(reference, compiled, strict=True))
    d_grad = max(
        float((a - b).abs().max()) for (_, a), (_, b) in zip(reference, compiled, strict=True)
    )
    seconds = {"eager": 0.0, "compiled": 0.0}
    for _ in range(rounds):
        for name in seconds:
            seconds[name] += timed_both(losses, name)[1]
    captioner._llama_suffix = suffix["eager"]
    ms = {name: 1000 * t / (rounds * updates) for name, t in seconds.items()}
    return [
        f"{updates} batches × {rounds} rounds; first compiled pass (compiling) {compile_s:.0f} s",
        "",
        "| suffix | ms per L_LC + ∂/∂â (CPU) | eager ÷ this | max |ΔL_LC| | max |Δ∂L_LC/∂â| |",
        "|---|---:|---:|---:|---:|",
        f"| eager | {ms['eager']:.1f} | 1.00 | | |",
        f"| torch.compile | {ms['compiled']:.1f} | {ms['eager'] / ms['compiled']:.2f} "
        f"| {d_lc:.1e} | {d_grad:.1e} |",
    ]


MATMUL_OPS = ("aten::mm", "aten::addmm", "aten::bmm")


def _matmul_ceiling(size: int = 1024, repeats: int = 10) -> float:
    """GFLOP/s of a large square float32 matmul on this core (the BLAS kernel's best case)."""
    a, b = torch.randn(size, size), torch.randn(size, size)
    a @ b
    start = time.process_time()
    for _ in range(repeats):
        a @ b
    return 2 * size**3 * repeats / (time.process_time() - start) / 1e9


def dt_profile(task: str, root: str, protocol: str, updates: int) -> list[str]:
    """Where a DT update's time goes (torch.profiler, self CPU ms per update by group), the
    FLOPs of its matrix products and their rate against :func:`_matmul_ceiling`: the bound on
    any speed-up that does the same arithmetic."""
    from torch.profiler import ProfilerActivity, profile

    from lcgym_algos.bench.runner import load_protocol
    from lcgym_algos.loop import Batches

    overrides = {**load_protocol(protocol).overrides("dt"), "device": "cpu", "log_every": 10**9}
    expert, general = task_data(task, "expert", root), task_data(task, "general", root)
    learner = make_learner("dt", task=task, **overrides)
    learner.fit(expert, general, steps=1, progress=False)
    batches = Batches(learner, {"expert": expert, "general": general, "dataset": general})
    learner.train_step(batches)
    start = time.process_time()
    for _ in range(updates):
        learner.train_step(batches)
    per_update = (time.process_time() - start) / updates
    with profile(activities=[ProfilerActivity.CPU], with_flops=True) as prof:
        for _ in range(updates):
            learner.train_step(batches)
    groups: dict[str, float] = {}
    flops = matmul_ms = 0.0
    for event in prof.key_averages():
        ms = event.self_cpu_time_total / 1000 / updates
        groups[event.key] = groups.get(event.key, 0.0) + ms
        if event.key in MATMUL_OPS:
            flops += event.flops / updates
            matmul_ms += ms
    total = sum(groups.values())
    ceiling = _matmul_ceiling()
    rate = flops / (matmul_ms / 1000) / 1e9
    floor_ms = flops / (ceiling * 1e9) * 1000
    rows = [
        f"DT ({protocol}: batch {learner.config.batch_size}, context "
        f"{learner.config.context_size}, {learner.config.num_layers} layers), {updates} updates; "
        f"{per_update * 1000:.0f} ms per update unprofiled (CPU time)",
        "",
        "| op (self CPU, profiled) | ms / update | share |",
        "|---|---:|---:|",
    ]
    for key, ms in sorted(groups.items(), key=lambda kv: -kv[1])[:10]:
        rows.append(f"| {key} | {ms:.1f} | {ms / total:.0%} |")
    rows += [
        f"| all ops | {total:.1f} | 100% |",
        "",
        f"matrix products: {flops / 1e9:.2f} GFLOP per update in {matmul_ms:.1f} ms = "
        f"{rate:.1f} GFLOP/s (profiled); a 1024² matmul on this core: {ceiling:.1f} GFLOP/s. The "
        f"same products at that rate take {floor_ms:.1f} ms: with every other op free, at most "
        f"{per_update * 1000 / floor_ms:.2f}× the unprofiled update.",
    ]
    return rows


BUDGET_EXTRA = {
    "lc-bc m = 4": ("lc-bc", 4),
    "lc-bc m = 2": ("lc-bc", 2),
    "lc-dp m = 2": ("lc-dp", 2),
}
"""Rows beyond the protocol's learners: LC-BC / LC-DP with the critique on m micro-batches."""


def _fit_seconds(learner, expert, general, steps: int) -> float:
    """CPU seconds of ``learner.fit`` up to ``steps`` (critic training, D_E cache, updates)."""
    start = time.process_time()
    learner.fit(expert, general, steps=steps, progress=False)
    return time.process_time() - start


def _update_seconds(learner, expert, general, updates: int) -> float:
    """CPU seconds per ``train_step`` (the loop's update, gradient accumulation included)."""
    from lcgym_algos.loop import Batches

    batches = Batches(learner, {"expert": expert, "general": general, "dataset": general})
    learner.train_step(batches)  # warm-up
    start = time.process_time()
    for _ in range(updates):
        learner.train_step(batches)
    return (time.process_time() - start) / updates


def budget(task: str, root: str, protocol: str, version: int | None) -> list[str]:
    """Per-run CPU seconds of every learner of ``protocol`` (seed 0), from short timed pieces
    (process CPU time, one torch thread: what a run costs on an idle core):

    critic = fixed part + stage steps × measured seconds per step (captioner: both stages);
    policy = measured seconds per update (the loop's ``fit``, after one warm-up update) ×
    the protocol's updates; evaluation = 10 timed episodes × 5 per evaluation × (updates /
    eval_every + 1, the final one).
    """
    from lcgym_algos.bench.runner import load_protocol
    from lcgym_algos.sampling import epochs_to_steps

    spec = load_protocol(protocol)
    expert = task_data(task, "expert", root, version)
    general = task_data(task, "general", root, version)
    rows = [
        "| learner | critic s | s / update | updates | policy s | evaluation s | run s |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    names = {name: (name, None) for name in spec.algos} | BUDGET_EXTRA
    for label, (name, microbatches) in names.items():
        overrides = {**spec.overrides(name), "device": "cpu", "log_every": 10**9}
        if microbatches is not None:
            overrides["lc_microbatches"] = microbatches

        def make(overrides=overrides, name=name, **extra):
            return make_learner(name, task=task, **{**overrides, **extra})

        def critic_fit(**steps) -> float:
            return _fit_seconds(make(**steps), expert, general, 1)

        critic, critic_s = critic_of(make().config), 0.0
        short = {}
        if critic is not None and critic.kind == "captioner":
            n1 = epochs_to_steps(
                critic.projector_epochs,
                len(general),
                critic.projector_batch_size * critic.projector_grad_accum,
            )
            n2 = epochs_to_steps(critic.epochs, len(general), critic.batch_size * critic.grad_accum)
            short = {"critic.projector_steps": 1, "critic.steps": 1}
            base = critic_fit(**short)
            one = critic_fit(**{**short, "critic.projector_steps": 11})
            two = critic_fit(**{**short, "critic.steps": 11})
            critic_s = base + (n1 - 1) * (one - base) / 10 + (n2 - 1) * (two - base) / 10
        elif critic is not None:
            n = critic.total_steps(len(general))
            short = {"critic.steps": 1}
            base = critic_fit(**short)
            critic_s = base + (n - 1) * (critic_fit(**{"critic.steps": 51}) - base) / 50
        learner = make(**short)
        learner.fit(expert, general, steps=1, progress=False)
        k = 20 if getattr(critic, "kind", "") == "captioner" else 30 if "dp" in name else 300
        per_update = _update_seconds(learner, expert, general, k)
        updates = policy_bounds(learner, len(expert), len(general))[0]
        start = time.process_time()
        evaluate(learner, episodes=10)
        evaluations = (updates // spec.eval_every if spec.eval_every else 0) + 1
        eval_s = (time.process_time() - start) * spec.episodes / 10 * evaluations
        policy_s = per_update * updates
        rows.append(
            f"| {label} | {critic_s:.0f} | {per_update:.4f} | {updates} | {policy_s:.0f} | "
            f"{eval_s:.0f} | {critic_s + policy_s + eval_s:.0f} |"
        )
        print(rows[-1], flush=True)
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
        ours.fit(expert, general, steps=steps, progress=False)  # `steps` more updates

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


def dp_unet(
    task: str,
    root: str,
    protocol: str,
    learner_name: str,
    updates: int,
    rounds: int,
    episodes: int,
    dims: tuple[int, ...] | None,
) -> list[str]:
    """Ours (im2col) vs torch's convolutions in ``learner_name``'s UNet under ``protocol``
    (``dims`` replacing its channels): two learners fitted one step from the same seed, the
    second's convolutions turned back (:func:`lcgym_algos.dp.torch_convolutions`), both at
    the protocol's full lr (not the first warm-up update's), then the same updates on both (the loss
    difference) and timed rounds of updates, planned actions and ``episodes`` evaluation
    episodes (0: none), CPU time, the two learners' order alternating per round."""
    from lcgym_algos.bench.runner import load_protocol
    from lcgym_algos.dp import torch_convolutions
    from lcgym_algos.loop import Batches

    expert, general = task_data(task, "expert", root), task_data(task, "general", root)
    overrides = {**load_protocol(protocol).overrides(learner_name), "log_every": 10**9}
    if dims:
        overrides["dims"] = dims
    learners = {}
    for name in ("torch", "im2col"):
        learner = make_learner(learner_name, task=task, device="cpu", **overrides)
        learner.fit(expert, general, steps=1, progress=False)
        for optimizer in learner.optimizers().values():
            for group in optimizer.param_groups:
                group["lr"] = learner.config.lr
        if name == "torch":
            turned = sum(torch_convolutions(m) for m in learner.modules().values())
            if not turned:
                raise ValueError(f"{learner_name} on {task} has no UNet convolutions to compare")
        batches = Batches(learner, {"expert": expert, "general": general, "dataset": general})
        learners[name] = (learner, batches)
    losses = {
        name: [learner.train_step(batches)["loss"] for _ in range(updates)]
        for name, (learner, batches) in learners.items()
    }
    d_loss = max(abs(a - b) for a, b in zip(losses["torch"], losses["im2col"], strict=True))
    obs = expert.obs[:10].numpy()

    def cpu(fn, *args) -> float:
        return timed_both(fn, *args)[1]

    def train(learner, batches) -> None:
        for _ in range(updates):
            learner.train_step(batches)

    def act(learner) -> None:
        for _ in range(10):
            learner.predict(obs)

    timings = {name: {"update": 0.0, "action": 0.0, "evaluation": 0.0} for name in learners}
    success = {name: [] for name in learners}
    for learner, _ in learners.values():
        learner.predict(obs)  # warm-up
    for round_ in range(rounds):
        order = list(learners.items())[:: 1 if round_ % 2 else -1]
        for name, (learner, batches) in order:
            timings[name]["update"] += cpu(train, learner, batches) / updates
            timings[name]["action"] += cpu(act, learner) / 10
            if episodes:
                start = time.process_time()
                success[name].append(success_rate(evaluate(learner, episodes=episodes)))
                timings[name]["evaluation"] += time.process_time() - start
    config = learners["im2col"][0].config
    rows = [
        f"{learner_name} on {task} ({protocol}: UNet {tuple(config.dims)}, batch "
        f"{config.batch_size}); {updates} updates, 10 planned actions (10 observations each) "
        f"and {episodes} evaluation episodes per round, {rounds} rounds; max |Δloss| over the "
        f"first {updates} updates from one state at lr {config.lr:g}: {d_loss:.1e}",
        "",
        f"| convolutions | s / update | ms / action (10 envs) | eval. s / {episodes} episodes "
        "| success |",
        "|---|---:|---:|---:|---:|",
    ]
    ratio = {k: timings["torch"][k] / timings["im2col"][k] for k in ("update", "action")}
    if episodes:
        ratio["evaluation"] = timings["torch"]["evaluation"] / timings["im2col"]["evaluation"]
    for name, t in timings.items():
        t = {k: v / rounds for k, v in t.items()}
        evaluation = "– | –"
        if episodes:
            evaluation = f"{t['evaluation']:.1f} | {100 * float(np.mean(success[name])):.0f}%"
        rows.append(f"| {name} | {t['update']:.4f} | {1000 * t['action']:.1f} | {evaluation} |")
    rows.append(
        f"| torch ÷ im2col | {ratio['update']:.2f} | {ratio['action']:.2f} | "
        + (f"{ratio['evaluation']:.2f}" if episodes else "–")
        + " | |"
    )
    return rows


def _check_unet_learner(
    parser: argparse.ArgumentParser, name: str, task: str, protocol: str
) -> None:
    """One error line unless ``name`` is a learner whose policy is a UNet on ``task``."""
    from lcgym_algos.bench.runner import load_protocol
    from lcgym_algos.dp import DPConfig
    from lcgym_algos.registry import UnknownLearnerError

    try:
        config = make_learner(name, task=task, **load_protocol(protocol).overrides(name)).config
    except UnknownLearnerError as error:
        parser.error(f"--learner: {error}")
    if not (isinstance(config, DPConfig) or getattr(config, "policy", "") == "unet"):
        parser.error(f"--learner {name!r}: no UNet on {task} (the dp-unet part times one)")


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
    parser.add_argument(
        "--dataset-version", type=int, default=None, help="read <kind>-vN datasets (critique)"
    )
    parser.add_argument("--updates", type=int, default=20, help="LC-BC updates per round")
    parser.add_argument("--protocol", default="cpu", help="protocol whose runs budget times")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--learner", default="dp", help="UNet learner of the dp-unet part")
    parser.add_argument(
        "--dims", help="dp-unet: UNet channels instead of the protocol's, e.g. 256,512,1024"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    tasks = args.tasks.split(",")
    parts = args.parts.split(",")
    dims = None
    if args.dims:
        try:
            dims = tuple(int(d) for d in args.dims.split(","))
        except ValueError:
            parser.error(f"--dims {args.dims!r}: a comma list of channel counts, e.g. 32,64,128")
    if "dp-unet" in parts:
        _check_unet_learner(parser, args.learner, tasks[-1], args.protocol)
    sections = {
        "labelling": lambda: labelling(tasks, 300, args.rounds),
        "relabel": lambda: relabelling(tasks, args.root, 300),
        "critique": lambda: critique(
            tasks[-1], args.root, args.updates, args.rounds, args.smollm2, args.dataset_version
        ),
        "loop": lambda: loop(tasks[-1], args.root, 500, args.rounds),
        "dp": lambda: dp(tasks[-1], args.root, args.dp_steps, args.episodes),
        "parking-obs": lambda: parking_observation(300, args.rounds),
        "critique-profile": lambda: critique_profile(
            tasks[-1], args.root, args.updates, args.dataset_version
        ),
        "critique-compile": lambda: critique_compile(
            tasks[-1], args.root, args.updates, args.rounds
        ),
        "budget": lambda: budget(tasks[-1], args.root, args.protocol, args.dataset_version),
        "dt-profile": lambda: dt_profile(tasks[-1], args.root, args.protocol, args.updates),
        "dp-unet": lambda: dp_unet(
            tasks[-1],
            args.root,
            args.protocol,
            args.learner,
            args.updates,
            args.rounds,
            args.episodes,
            dims,
        ),
    }
    if unknown := sorted(set(parts) - set(sections)):
        parser.error(f"--parts: unknown {', '.join(unknown)} (known: {', '.join(sections)})")
    for part in parts:
        print(f"\n### {part}\n")
        print("\n".join(sections[part]()), flush=True)


if __name__ == "__main__":
    main()
