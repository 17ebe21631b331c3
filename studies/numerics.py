"""Does a reproducible-numerics mode make a run bit-identical across CPUs, and what does it cost?

    python studies/numerics.py [--root DIR] [--learners bc,dp] [--steps bc=600,dp=120] [--rounds 2]

"Another CPU" is *emulated* on this one by capping the instruction sets the kernels may use:
ATen's vectorised kernels (``ATEN_CPU_CAPABILITY=avx2`` instead of the native AVX-512), MKL's
GEMM (``MKL_ENABLE_INSTRUCTIONS=AVX2``) and oneDNN's convolutions (``ONEDNN_MAX_CPU_ISA=AVX2``);
a second machine without AVX (ATen ``default``, MKL ``SSE4_2``, oneDNN ``SSE41``). On this AMD
CPU the AVX2 cap leaves MKL's GEMM bits as they are (MKL takes its AVX-512 paths on Intel CPUs
only); the SSE4.2 machine is the one whose GEMM differs.
Every variant trains the same learner (the cpu-v2 protocol's network and batch, ``--steps``
updates, seed 0, one torch thread) in its own process, since the variables are read when
torch loads. Each of a mode's emulated machines is compared with the native one: final
weights bit for bit (``torch.equal``), the per-update loss curve (first update that differs,
largest difference) and updates/s (this process's CPU time, so that other processes on the
cores count less; median over ``--rounds`` interleaved rounds; ratio to the native mode on the
native machine). Modes: ``native`` (nothing set), ``aten-default + cbwr`` (the reproducible
mode's environment, oneDNN left on) and ``reproducible`` (that with oneDNN off: what
``--numerics reproducible`` does, :data:`lcgym.numerics.REPRODUCIBLE_ENV`).

Without ``--root`` the data are the tests' tiny BoxClose datasets (6 expert episodes), built
into a temporary folder (a few seconds). Prints Markdown.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from lcgym.numerics import REPRODUCIBLE_ENV

EMULATED_AVX2 = {
    "ATEN_CPU_CAPABILITY": "avx2",
    "MKL_ENABLE_INSTRUCTIONS": "AVX2",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
}
"""The emulated other machine: every kernel library capped at AVX2."""

EMULATED_SSE42 = {
    "ATEN_CPU_CAPABILITY": "default",
    "MKL_ENABLE_INSTRUCTIONS": "SSE4_2",
    "ONEDNN_MAX_CPU_ISA": "SSE41",
}
"""A second emulated machine, without AVX: ATen's generic kernels, MKL and oneDNN at SSE4."""

MACHINES = {"native": {}, "emulated AVX2": EMULATED_AVX2, "emulated SSE4.2": EMULATED_SSE42}
MODES = {
    # name: (environment, oneDNN enabled)
    "native": ({}, True),
    "aten-default + cbwr": (REPRODUCIBLE_ENV, True),
    "reproducible": (REPRODUCIBLE_ENV, False),
}
DEFAULT_STEPS = {"bc": 600, "dp": 120}
NUMERICS_VARIABLES = (
    "LCGYM_NUMERICS",
    "ATEN_CPU_CAPABILITY",
    "MKL_CBWR",
    "MKL_ENABLE_INSTRUCTIONS",
    "ONEDNN_MAX_CPU_ISA",
    "DNNL_MAX_CPU_ISA",
)
"""Cleared from the environment of every variant before its own are set."""


def child(args: argparse.Namespace) -> int:
    """One training run in this process; writes weights, loss curve and timing to ``--out``."""
    import torch

    from lcgym_algos import load_task_data, make_learner
    from lcgym_algos.bench.runner import load_protocol

    torch.set_num_threads(1)
    torch.backends.mkldnn.enabled = args.mkldnn == "on"
    overrides = load_protocol("cpu-v2").overrides(args.learner, "boxclose")
    overrides.update(
        steps=args.steps, warmup_steps=args.steps // 10, log_every=1, eval_every=0, seed=0
    )
    learner = make_learner(args.learner, task="boxclose", **overrides)
    expert = load_task_data("boxclose", "expert", args.root)
    general = load_task_data("boxclose", "general", args.root)
    spent = {"wall": 0.0, "cpu": 0.0}
    train_step = learner.train_step

    def timed_step(batches):  # the updates only, not the data preparation before them
        wall, cpu = time.perf_counter(), time.process_time()
        sums = train_step(batches)
        spent["wall"] += time.perf_counter() - wall
        spent["cpu"] += time.process_time() - cpu
        return sums

    learner.train_step = timed_step
    learner.fit(expert, general, progress=False)
    weights = {
        f"{name}.{key}": value
        for name, module in learner.modules().items()
        for key, value in module.state_dict().items()
    }
    torch.save(
        {
            "weights": weights,
            "loss": [row["loss"] for row in learner.history],
            "wall_s": spent["wall"],
            "cpu_s": spent["cpu"],
            "capability": torch.backends.cpu.get_cpu_capability(),
        },
        args.out,
    )
    return 0


def run_variant(
    script: Path, learner: str, steps: int, root: str, env: dict[str, str], mkldnn: bool, out: Path
) -> dict:
    import torch

    base = {k: v for k, v in os.environ.items() if k not in NUMERICS_VARIABLES}
    command = [
        sys.executable,
        str(script),
        "--child",
        "--learner",
        learner,
        "--steps",
        str(steps),
        "--root",
        root,
        "--mkldnn",
        "on" if mkldnn else "off",
        "--out",
        str(out),
    ]
    subprocess.run(command, env={**base, **env}, check=True)
    return torch.load(out, weights_only=False)


def compare(a: dict, b: dict) -> tuple[bool, str, str]:
    """(final weights bit-identical, first differing update, largest loss difference)."""
    import torch

    same = a["weights"].keys() == b["weights"].keys() and all(
        torch.equal(a["weights"][k], b["weights"][k]) for k in a["weights"]
    )
    diffs = [abs(x - y) for x, y in zip(a["loss"], b["loss"], strict=True)]
    first = next((i + 1 for i, d in enumerate(diffs) if d != 0), None)
    return same, "–" if first is None else str(first), f"{max(diffs):.1e}"


def build_tiny(root: Path) -> None:
    from lcgym.data import build, tiny_recipe

    build(tiny_recipe("boxclose"), root=root, progress=False)


def parse_steps(text: str) -> dict[str, int]:
    steps = dict(DEFAULT_STEPS)
    for item in filter(None, text.split(",")):
        name, _, value = item.partition("=")
        steps[name.strip()] = int(value)
    return steps


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("\n\n", 2)[2],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--root", help="Minari folder with BoxClose data (default: tiny data)")
    parser.add_argument("--learners", default="bc,dp", help="comma list (default bc,dp)")
    parser.add_argument("--steps", default="", help="updates per learner, e.g. bc=600,dp=120")
    parser.add_argument("--rounds", type=int, default=2, help="interleaved timing rounds")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--learner", help=argparse.SUPPRESS)
    parser.add_argument("--mkldnn", choices=("on", "off"), help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        args.steps = int(args.steps)
        return child(args)
    steps = parse_steps(args.steps)
    learners = [name.strip() for name in args.learners.split(",") if name.strip()]
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        root = args.root
        if root is None:
            root = str(Path(tmp) / "minari")
            build_tiny(Path(root))
        results: dict[tuple[str, str, str], list[dict]] = {}
        for _ in range(args.rounds):
            for learner in learners:
                for mode, (env, mkldnn) in MODES.items():
                    for machine, machine_env in MACHINES.items():
                        out = Path(tmp) / "run.pt"
                        merged = {**machine_env, **env}  # the mode's settings win
                        result = run_variant(
                            Path(__file__).resolve(), learner, steps[learner], root, merged,
                            mkldnn, out,
                        )  # fmt: skip
                        results.setdefault((learner, mode, machine), []).append(result)
                        print(
                            f"{learner} | {mode} | {machine}: {result['cpu_s']:.1f} s CPU",
                            file=sys.stderr,
                            flush=True,
                        )
    print(
        "| learner | mode | machine | ATen kernels | bit-identical to native machine "
        "| first differing update | max loss diff | updates/s (CPU) | ratio |"
    )
    print("|---|---|---|---|---|---:|---:|---:|---:|")
    for learner in learners:
        rate = {
            key: statistics.median(steps[learner] / r["cpu_s"] for r in runs)
            for key, runs in results.items()
            if key[0] == learner
        }
        reference = rate[(learner, "native", "native")]
        for mode in MODES:
            native = results[(learner, mode, "native")]
            for machine in MACHINES:
                runs = results[(learner, mode, machine)]
                repeat_same, _, _ = compare(runs[0], runs[-1])
                if machine == "native":
                    same, first, diff = repeat_same, "–", "–"
                    same_text = f"{'yes' if same else 'NO'} (rerun)"
                else:
                    same, first, diff = compare(native[0], runs[0])
                    same_text = "yes" if same else "no"
                key = (learner, mode, machine)
                print(
                    f"| {learner} ({steps[learner]} updates) | {mode} | {machine} "
                    f"| {runs[0]['capability']} | {same_text} | {first} | {diff} "
                    f"| {rate[key]:.1f} | {rate[key] / reference:.2f} |"
                )
    print(f"\nwall time {time.perf_counter() - started:.0f} s, {args.rounds} rounds")
    return 0


if __name__ == "__main__":
    sys.exit(main())
