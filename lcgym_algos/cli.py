"""``lcgym train`` and ``lcgym eval`` (also installed as ``lcgym-train`` and ``lcgym-eval``).

lcgym train --task boxclose --algo lc-bc --seed 0 [--protocol cpu] [--config f.toml] [k=v ...]
lcgym train --task boxclose --algo lc-bc --print-config
lcgym train --task boxclose --algo bc --numerics reproducible   # the same bits on any x86-64
lcgym eval --model runs/boxclose/lc-bc/seed0/model --episodes 50
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import sys
import tomllib
from collections.abc import Sequence
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any

from lcgym.cli import (
    Command,
    Parser,
    add_root_argument,
    check_at_least,
    parse_args,
    run_command,
    show_progress,
    task_names,
)
from lcgym.numerics import MODES, ensure_numerics, machine_info, numerics_mode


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
    from lcgym_algos.config import flatten

    return {} if path is None else flatten(tomllib.loads(Path(path).read_text()))


def config_layers(args: argparse.Namespace) -> list[tuple[str, dict[str, Any]]]:
    """The user's config layers in order: protocol, config file, command line."""
    layers: list[tuple[str, dict[str, Any]]] = []
    if args.protocol:
        from lcgym_algos.bench.runner import load_protocol

        protocol = load_protocol(args.protocol)
        layers.append(("protocol", protocol.overrides(args.algo, args.task or None)))
    layers.append(("config file", _config_file(args.config)))
    command_line = parse_overrides(args.overrides)
    if args.seed is not None:
        command_line = {"seed": args.seed, **command_line}
    layers.append(("command line", command_line))
    return layers


def add_train_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``lcgym train`` / ``lcgym-train``."""
    from lcgym_algos.bench.runner import packaged_protocols

    parser.add_argument("--task", help=f"task name: {task_names()} (required to train)")
    from lcgym_algos.registry import available_learners

    learners = ", ".join(available_learners())
    parser.add_argument(
        "--algo", required=True, help=f"learner: {learners}, or d3rlpy:<ConfigClass>"
    )
    parser.add_argument("--seed", type=int, help="learner seed (default: the config's, 0)")
    parser.add_argument(
        "--protocol",
        help=(
            "apply a bench protocol's overrides: "
            + ", ".join(packaged_protocols())
            + " or a TOML file (default: none, the paper's settings)"
        ),
    )
    parser.add_argument("--config", help="TOML file of config overrides")
    add_root_argument(parser)
    parser.add_argument("--out", help="run folder (default runs/<task>/<algo>/seed<seed>)")
    parser.add_argument("--episodes", type=int, default=50, help="evaluation episodes (0: none)")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    add_numerics_argument(parser)
    parser.add_argument(
        "--print-config",
        action="store_true",
        help="print the resolved config and the layer that set each value, then exit",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("overrides", nargs="*", help="config overrides key=value")
    parser.set_defaults(func=train)


def add_numerics_argument(parser: argparse.ArgumentParser) -> None:
    """``--numerics native|reproducible`` (:mod:`lcgym.numerics`)."""
    parser.add_argument(
        "--numerics",
        choices=MODES,
        help="reproducible: torch's generic CPU kernels, MKL_CBWR=COMPATIBLE, no oneDNN; the "
        "same bits on any x86-64 CPU, slower (docs/results/README.md, 'What reproduces "
        "where'); default: $LCGYM_NUMERICS, else native",
    )


def use_numerics(args: argparse.Namespace, command: str) -> int | None:
    """Run in ``--numerics``' mode: None to go on here, else the exit code of the same command
    re-run in a process that starts with the mode's environment (:func:`ensure_numerics`)."""
    mode = args.numerics or numerics_mode()
    argv = getattr(args, "argv", None)
    if argv is None:  # lcgym-train / lcgym-bench: the same command as ``lcgym <command>``
        argv = [command, *sys.argv[1:]]
    return ensure_numerics(mode, argv)


def train(args: argparse.Namespace) -> int:
    """Train (or, with ``--print-config``, show the config of) one learner."""
    check_at_least(args.threads, 1, "--threads")
    check_at_least(args.episodes, 0, "--episodes")
    layers = config_layers(args)
    if args.print_config:
        from lcgym_algos.config import format_config, resolve_config

        config, run, sources = resolve_config(args.algo, task=args.task, layers=layers)
        print(format_config(config, run, sources))
        return 0
    if not args.task:
        raise ValueError("--task is required to train (e.g. --task boxclose)")
    code = use_numerics(args, "train")
    if code is not None:
        return code
    import torch

    from lcgym_algos import TrainLogger, load_task_data, make_evaluator, make_learner

    torch.set_num_threads(args.threads)
    overrides = {k: v for _, layer in layers for k, v in layer.items()}
    learner = make_learner(args.algo, task=args.task, **overrides)
    expert = load_task_data(learner.task, "expert", args.root)
    general = load_task_data(learner.task, "general", args.root)
    out = Path(args.out or f"runs/{learner.task.name}/{args.algo}/seed{learner.config.seed}")
    writable_folder(out, "--out")
    with run_lock(out):
        logger = TrainLogger(out)
        evaluator = make_evaluator(args.episodes) if args.episodes > 0 else None
        learner.fit(
            expert,
            general,
            evaluator=evaluator,
            logger=logger,
            checkpoint_dir=out,
            progress=show_progress(args.quiet),
            announce=None if args.quiet else _announce,
        )
        logger.close()
        learner.save(out / "model")
        machine = machine_info()
        tmp = out / "machine.json.tmp"
        tmp.write_text(json.dumps(machine, indent=1))
        tmp.replace(out / "machine.json")
    numerics = {k: machine[k] for k in ("numerics", "cpu_capability")}
    print(json.dumps({"model": str(out / "model"), **numerics, **learner.history[-1]}))
    return 0


def run_lock(folder: Path) -> AbstractContextManager[None]:
    """The run folder's lock, as a dataset build's (a ``flock``, so a killed training leaves
    none held): a second training into ``folder`` is refused, naming the first one's pid."""
    from lcgym.data.collection import LOCKS, file_lock

    what = f"a training into {folder}"
    return file_lock(folder / LOCKS / "train.lock", blocking=False, what=what)


def writable_folder(folder: Path, flag: str) -> None:
    """Create ``folder`` if needed; a folder that cannot be written: ValueError naming ``flag``."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValueError(f"{flag}: cannot create {folder} ({err.strerror})") from None
    if not os.access(folder, os.W_OK):
        raise ValueError(f"{flag}: {folder} is not writable")


def _announce(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def add_eval_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``lcgym eval`` / ``lcgym-eval``."""
    parser.add_argument("--model", required=True, help="folder written by Learner.save")
    parser.add_argument("--episodes", type=int, default=50, help="held-out episodes")
    parser.add_argument("--envs", type=int, default=10, help="envs stepped in lockstep")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--records", help="write per-episode records (JSON) here")
    parser.set_defaults(func=evaluate_model)


def evaluate_model(args: argparse.Namespace) -> int:
    """Evaluate a saved learner; prints one JSON line."""
    import torch

    from lcgym_algos import evaluate, load_learner, success_rate

    if args.episodes < 1 or args.envs < 1:
        raise ValueError("--episodes and --envs must be at least 1")
    check_at_least(args.threads, 1, "--threads")
    if args.records:
        writable_folder(Path(args.records).resolve().parent, "--records")
    torch.set_num_threads(args.threads)
    learner = load_learner(args.model)
    records = evaluate(learner, episodes=args.episodes, n_envs=args.envs)
    if args.records:
        Path(args.records).write_text(json.dumps([r.__dict__ for r in records], indent=1))
    summary = {
        "algorithm": learner.name,
        "task": learner.task.name,
        "episodes": len(records),
        "success": success_rate(records),
    }
    print(json.dumps(summary))
    return 0


TRAIN = Command("train a learner on a task's datasets (or --print-config)", add_train_arguments)
"""``lcgym train``, a plugin command (entry point ``lcgym.commands``: ``train``)."""
EVAL = Command("evaluate a saved learner on held-out episodes", add_eval_arguments)
"""``lcgym eval``, a plugin command (entry point ``lcgym.commands``: ``eval``)."""


class LearnerPolicy:
    """A saved learner as ``lcgym play --model`` rolls it out (:class:`lcgym.cli.Policy`)."""

    def __init__(self, path: str) -> None:
        import torch

        from lcgym_algos import load_learner

        torch.set_num_threads(1)
        self.learner = load_learner(path, device="cpu")
        self.task, self.name = self.learner.task, self.learner.name

    def reset(self, seed: int) -> None:
        """Seed torch per episode: a diffusion policy samples its actions."""
        import torch

        torch.manual_seed(seed)

    def act(self, obs: Any) -> Any:
        return self.learner.predict(obs)


def read_model(path: str) -> LearnerPolicy | None:
    """The ``lcgym.models`` reader: the learner saved in ``path``; None for a folder that
    :meth:`Learner.save` did not write (no ``config.json``), which another reader may read."""
    if not (Path(path) / "config.json").exists():
        return None
    return LearnerPolicy(path)


def _alias(prog: str, add: Any, argv: Sequence[str] | None) -> int:
    parser = Parser(prog=prog, description=__doc__)
    add(parser)
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parse_args(parser, argv)
    args.argv = [prog.removeprefix("lcgym-"), *argv]  # the same as ``lcgym <command> ...``
    return run_command(parser, args)


def train_main(argv: Sequence[str] | None = None) -> int:
    """``lcgym-train``: the same as ``lcgym train``."""
    return _alias("lcgym-train", add_train_arguments, argv)


def eval_main(argv: Sequence[str] | None = None) -> int:
    """``lcgym-eval``: the same as ``lcgym eval``."""
    return _alias("lcgym-eval", add_eval_arguments, argv)


if __name__ == "__main__":
    sys.exit(train_main())
