"""Critic reports: is each critic worth its name? (issue 11; lcgym_algos.critics.report)

    python studies/critic_report.py --task boxclose --root /work/data/minari --protocol cpu \\
        --kinds reward,classifier critic.holdout=0.1 --write docs/results/x.md

For each critic kind, the critic of the protocol's LC-BC variant (``lc-bc``,
``lc-bc-reward``, ``lc-bc-classifier``) with the given ``key=value`` overrides of its critic
config (``critic.epochs=1000``, ``critic.features=true``, ...) is loaded from the shared critic
cache (``--critics``, keyed by config, D_G content and normaliser, see
``lcgym_algos.bench.runner.critic_path``) or trained once there, and its report (computed
after training, stored beside the critic as JSON) is printed as Markdown with the training
and report wall times.
"""

from __future__ import annotations

import argparse
import ast
import time
from pathlib import Path

import torch

KIND_ALGO = {"captioner": "lc-bc", "reward": "lc-bc-reward", "classifier": "lc-bc-classifier"}


def parse_overrides(items: list[str]) -> dict[str, object]:
    """``key=value`` pairs, values as Python literals where they parse (else strings)."""
    out: dict[str, object] = {}
    for item in items:
        key, _, raw = item.partition("=")
        lowered = {"true": "True", "false": "False"}.get(raw.lower(), raw)
        try:
            out[key] = ast.literal_eval(lowered)
        except (ValueError, SyntaxError):
            out[key] = raw
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--task", default="boxclose")
    parser.add_argument("--root", default="data/minari")
    parser.add_argument("--protocol", default="cpu")
    parser.add_argument("--kinds", default="reward,classifier")
    parser.add_argument("--critics", default="runs/critics", help="shared critic cache")
    parser.add_argument("--write", default=None, help="also write the Markdown to this file")
    parser.add_argument(
        "--fresh",
        action="store_true",
        help="recompute the report of a cached critic (printed, not stored: records keep theirs)",
    )
    parser.add_argument(
        "--general-tag", default="", help="D_G is the task's general-TAG-vN (`lcgym subset`)"
    )
    parser.add_argument("overrides", nargs="*", help="critic.<field>=<value> overrides")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    from lcgym.core.task import get_task
    from lcgym_algos import load_task_data, make_config
    from lcgym_algos.bench.runner import (
        CRITIC_SEED,
        REPORT_STREAM,
        Job,
        load_protocol,
        shared_critic,
    )
    from lcgym_algos.critics.report import critic_report, format_report
    from lcgym_algos.data import Normalizer
    from lcgym_algos.sampling import stream_seed

    task = get_task(args.task)
    protocol = load_protocol(args.protocol)
    extra = parse_overrides(args.overrides)
    expert = load_task_data(task, "expert", args.root)
    job_of = {"general_tag": args.general_tag}
    general_id = Job(task.name, "bc", 0, args.protocol, "unused", **job_of).dataset_id("general")
    general = load_task_data(task, root=args.root, dataset_id=general_id)
    sections = []
    for kind in args.kinds.split(","):
        algo = KIND_ALGO[kind]
        overrides = {**protocol.overrides(algo, task.name), **extra}
        config = make_config(algo, task=task.name, **overrides).critic
        job = Job(
            task.name, algo, 0, args.protocol, "unused", args.root, (), args.critics, **job_of
        )
        started = time.perf_counter()
        critic, path, reused, report = shared_critic(job, config, expert, general, "cpu")
        if args.fresh:  # the same generator as the stored report's
            generator = torch.Generator().manual_seed(stream_seed(CRITIC_SEED, REPORT_STREAM))
            report = critic_report(
                critic, general, expert, Normalizer.fit(general), task, generator
            )
        wall = time.perf_counter() - started
        shown = " ".join(f"{k}={v}" for k, v in extra.items()) or "(protocol values)"
        head = (
            f"`{path.name}` ({'loaded from the cache' if reused else 'trained'}; "
            f"{wall:.0f} s with the report, report alone {report.get('wall_time_s', 0):.0f} s); "
            f"overrides: {shown}\n"
        )
        sections.append(format_report(report) + "\n" + head)
        print(sections[-1], flush=True)
    if args.write:
        Path(args.write).parent.mkdir(parents=True, exist_ok=True)
        Path(args.write).write_text("\n".join(sections))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
