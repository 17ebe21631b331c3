"""``lcgym-train`` and ``lcgym-eval``.

lcgym-train --task boxclose --algo lc-bc --seed 0 [--config file.toml] [key=value ...]
lcgym-eval --model runs/boxclose/lc-bc/seed0/model --episodes 50
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch


def _value(text: str) -> Any:
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    """``["steps=100", "critic.backbone=tiny"]`` → ``{"steps": 100, "critic.backbone": "tiny"}``."""
    overrides = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"override {item!r} is not key=value")
        overrides[key] = _value(value)
    return overrides


def _config_file(path: str | None) -> dict[str, Any]:
    if path is None:
        return {}
    from lcgym_algos.base import _flatten

    return _flatten(tomllib.loads(Path(path).read_text()))


def train_main(argv: Sequence[str] | None = None) -> int:
    from lcgym_algos import TrainLogger, load_task_data, make_evaluator, make_learner

    parser = argparse.ArgumentParser(prog="lcgym-train", description=__doc__)
    parser.add_argument("--task", required=True)
    parser.add_argument("--algo", required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--config", help="TOML file of config overrides")
    parser.add_argument("--root", help="Minari datasets folder")
    parser.add_argument("--out", help="run folder (default runs/<task>/<algo>/seed<seed>)")
    parser.add_argument("--episodes", type=int, default=50, help="evaluation episodes")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("overrides", nargs="*", help="config overrides key=value")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    try:
        overrides = {**_config_file(args.config), **parse_overrides(args.overrides)}
        learner = make_learner(args.algo, task=args.task, seed=args.seed, **overrides)
        expert = load_task_data(learner.task, "expert", args.root)
        general = load_task_data(learner.task, "general", args.root)
    except (KeyError, ValueError, FileNotFoundError, ImportError) as err:
        parser.exit(2, f"lcgym-train: error: {err}\n")
    out = Path(args.out or f"runs/{learner.task.name}/{args.algo}/seed{args.seed}")
    logger = TrainLogger(out)
    evaluator = make_evaluator(args.episodes) if args.episodes > 0 else None
    learner.fit(expert, general, evaluator=evaluator, logger=logger, checkpoint_dir=out)
    logger.close()
    learner.save(out / "model")
    print(json.dumps({"model": str(out / "model"), **learner.history[-1]}))
    return 0


def eval_main(argv: Sequence[str] | None = None) -> int:
    from lcgym_algos import evaluate, load_learner, success_rate

    parser = argparse.ArgumentParser(prog="lcgym-eval", description=__doc__)
    parser.add_argument("--model", required=True, help="folder written by Learner.save")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--envs", type=int, default=10, help="envs stepped in lockstep")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--records", help="write per-episode records (JSON) here")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    try:
        learner = load_learner(args.model)
    except (ValueError, FileNotFoundError, KeyError) as err:
        parser.exit(2, f"lcgym-eval: error: {err}\n")
    records = evaluate(learner, episodes=args.episodes, n_envs=args.envs)
    if args.records:
        Path(args.records).write_text(json.dumps([r.__dict__ for r in records], indent=1))
    print(
        json.dumps(
            {
                "algorithm": learner.name,
                "task": learner.task.name,
                "episodes": len(records),
                "success": success_rate(records),
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(train_main())
