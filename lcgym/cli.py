"""``lcgym``: one command line for tasks, datasets and, through plugins, learners.

  lcgym list                                     registered tasks, local datasets
  lcgym build --task boxclose [--scale 0.05]     collect lcgym/<task>/{expert,general}-vN
              [--seed 1 --tag seed1]             ... or {expert,general}-seed1-vN beside them
  lcgym show lcgym/boxclose/general-v2           summarise a dataset
  lcgym relabel SRC --components TA --to DST     re-label a dataset into a new id
  lcgym combine SRC SRC ... --to DST             combine datasets of one task (lcgym metadata kept)
  lcgym pseudo-expert SRC --n 5 [--to DST]       runs of ≥ N good <A> of a D_G as a new dataset
  lcgym play --task boxclose --seed 3            roll out the expert (or --model) with critiques

Learner commands are plugins: a package lists each in the entry-point group ``lcgym.commands``
(name → a :class:`Command`) and its saved-model reader in ``lcgym.models`` (for ``play
--model``); ``lcgym_algos`` adds train, eval, bench and demo. This package never imports one:
it reads the entry points' names and loads a plugin only to run it or to list it in ``--help``
(one that fails to import is listed as unavailable, and running it says why).

Datasets folder (--root): the flag, else $MINARI_DATASETS_PATH, else Minari's own default
~/.minari/datasets, so plain `minari.load_dataset(id)` finds what `lcgym build` wrote.
Bad input exits with one error line and code 2.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path
from typing import Any, Protocol

from lcgym.core.task import Task, get_task, list_tasks
from lcgym.numerics import prepare_numerics

DEFAULT_ROOT = "~/.minari/datasets"
"""Minari's own default datasets folder (``minari.storage.get_dataset_path``), expanded."""
ROOT_HELP = (
    "Minari datasets folder (default: $MINARI_DATASETS_PATH if set, else ~/.minari/datasets)"
)
COMPONENTS = "TAM"
COMMAND_GROUP = "lcgym.commands"
"""Entry-point group of plugin subcommands: name → :class:`Command`."""
MODEL_GROUP = "lcgym.models"
"""Entry-point group of ``play --model`` readers: name → ``(path) -> Policy | None``."""
BAD_INPUT = (KeyError, ValueError, OSError, ImportError)
"""Exceptions that mean bad input: reported as one line with exit code 2."""


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Descriptions as written, and every option's default in its help, unless the help
    already says it or there is none (``None``, a flag's ``False``)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        default = action.default
        if (
            default is None
            or default is False
            or default == argparse.SUPPRESS
            or "default" in text
            or not action.option_strings
        ):
            return action.help
        return f"{text} (default: %(default)s)"


class Parser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` with :class:`HelpFormatter`; its subparsers inherit it."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)


@dataclass(frozen=True)
class Command:
    """A subcommand a plugin adds to ``lcgym``: its one-line help, and what adds its arguments
    and its ``func`` (``args -> exit code``) to its parser."""

    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]


class Policy(Protocol):
    """What ``play --model`` rolls out: a saved model a :data:`MODEL_GROUP` reader loaded."""

    task: Task
    name: str

    def reset(self, seed: int) -> None:
        """Seed the policy's own randomness for the episode of env seed ``seed``."""

    def act(self, obs: Any) -> Any:
        """The action for one observation."""


def plugin_commands() -> dict[str, EntryPoint]:
    """The :data:`COMMAND_GROUP` entry points by name, not loaded."""
    return {entry.name: entry for entry in entry_points(group=COMMAND_GROUP)}


def load_model(path: str) -> Policy:
    """The saved model in ``path``, by the first :data:`MODEL_GROUP` reader (in name order)
    that reads it (a reader returns None for a folder it did not write)."""
    tried = []
    for reader in sorted(entry_points(group=MODEL_GROUP), key=lambda entry: entry.name):
        try:
            read = reader.load()
        except ImportError as err:
            tried.append(f"{reader.name}: unavailable, {err}")
            continue
        policy = read(path)
        if policy is not None:
            return policy
        tried.append(reader.name)
    if not tried:
        raise ValueError(
            f"--model {path}: no model reader installed (entry-point group {MODEL_GROUP!r}; "
            "lcgym_algos provides one)"
        )
    raise ValueError(
        f"--model {path}: no saved model there that a reader reads ({'; '.join(tried)})"
    )


def task_names() -> str:
    """The registered tasks as a comma list, for help texts (the registry, not a copy)."""
    return ", ".join(task.name for task in list_tasks())


def resolve_root(root: str | None) -> str:
    """The one ``--root`` rule: the flag, else ``$MINARI_DATASETS_PATH``, else Minari's own
    default ``~/.minari/datasets`` (the folder ``minari.load_dataset`` reads)."""
    return root or os.environ.get("MINARI_DATASETS_PATH") or os.path.expanduser(DEFAULT_ROOT)


def add_root_argument(parser: argparse.ArgumentParser) -> None:
    """``--root`` with the shared default (resolved by :func:`run_command`)."""
    parser.add_argument("--root", help=ROOT_HELP)


def show_progress(quiet: bool = False) -> bool:
    """Progress bars only on a terminal (a log file gets none) and unless ``--quiet``."""
    return not quiet and sys.stderr.isatty()


def run_command(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    """Resolve ``--root``, run ``args.func``; bad input → one error line, exit code 2."""
    if hasattr(args, "root"):
        args.root = resolve_root(args.root)
    try:
        code = int(args.func(args))
        sys.stdout.flush()
        return code
    except BrokenPipeError:  # `lcgym list | head`: the reader left; stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except BAD_INPUT as err:
        message = err.args[0] if isinstance(err, KeyError) and err.args else err
        parser.exit(2, f"{parser.prog}: error: {message}\n")


def check_at_least(value: int, low: int, flag: str) -> None:
    """``value`` of ``flag`` is at least ``low``, else ValueError naming the flag."""
    if value < low:
        raise ValueError(f"{flag} must be ≥ {low}, got {value}")


def parse_args(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> argparse.Namespace:
    """``parser.parse_args``, with ``key=value`` overrides accepted anywhere on the line
    (also after a flag) by a command with an ``overrides`` positional; other arguments it does
    not know: one error line, exit code 2."""
    args, extra = parser.parse_known_args(argv)
    if extra and hasattr(args, "overrides") and not any(a.startswith("-") for a in extra):
        args.overrides = [*args.overrides, *extra]
    elif extra:
        parser.exit(2, f"{parser.prog}: error: unrecognized arguments: {' '.join(extra)}\n")
    return args


def _task_argument(args: argparse.Namespace) -> str:
    """The task from a positional ``task`` or ``--task`` (one of them, not two different)."""
    positional, flag = getattr(args, "task_positional", None), args.task
    if positional and flag and get_task(positional).name != get_task(flag).name:
        raise ValueError(f"two tasks given: {positional!r} and --task {flag!r}")
    task = flag or positional
    if not task:
        raise ValueError("no task given (e.g. --task boxclose)")
    return get_task(task).name


def _cmd_list(args: argparse.Namespace) -> int:
    root = Path(args.root)
    print(
        f"{'task':<10} {'env id':<22} {'obs':>4} {'act':>4} {'horizon':>7}  "
        f"{'label rules':<14} local datasets"
    )
    for task in list_tasks():
        local = [k for k in ("expert", "general") if (root / task.dataset_id(k)).exists()]
        print(
            f"{task.name:<10} {task.env_id:<22} {task.obs_dim:>4} {task.act_dim:>4} "
            f"{task.horizon:>7}  {','.join(task.rule_names):<14} {', '.join(local) or '-'}"
        )
    return 0


def _cmd_build(args: argparse.Namespace) -> int:
    from lcgym.data.card import render_card
    from lcgym.data.collection import build
    from lcgym.data.label_quality import label_quality
    from lcgym.data.recipe import load_recipe

    task = _task_argument(args)
    recipe = load_recipe(args.recipe or task)
    if recipe.task != task:
        raise ValueError(f"recipe {args.recipe} is for task {recipe.task!r}, not {task!r}")
    if args.seed is not None:
        recipe = recipe.with_seed(args.seed)
    if args.scale != 1.0:
        recipe = recipe.scaled(args.scale)
    started = time.perf_counter()
    ids, episodes = build(
        recipe,
        root=args.root,
        overwrite=args.overwrite,
        progress=show_progress(args.quiet),
        tag=args.tag,
        workers=args.workers,
    )
    command = "lcgym " + " ".join(shlex.quote(a) for a in args.argv)
    # held-out rollouts of 5 behaviours: only for a card that is written or printed
    quality = label_quality(task) if args.card or not args.quiet else None
    card = render_card(
        recipe,
        episodes,
        command,
        seconds=time.perf_counter() - started,
        quality=quality,
        card_path=args.card,
        workers=args.workers,
    )
    if args.card:
        Path(args.card).parent.mkdir(parents=True, exist_ok=True)
        Path(args.card).write_text(card)
    if not args.quiet:
        print(card)
    print("wrote " + ", ".join(ids.values()))
    return 0


def _cmd_label_quality(args: argparse.Namespace) -> int:
    from lcgym.data.label_quality import (
        EPISODES,
        NOISES,
        label_quality,
        render_section,
        replace_section,
    )

    task = get_task(args.task)
    card = Path(args.card) if args.card else None
    if card is not None and not card.is_file():
        raise ValueError(f"--card {card}: no such card; write one with `lcgym build {task.name}`")
    if card is not None and not card.read_text().startswith(f"# lcgym {task.title} datasets"):
        raise ValueError(f"--card {card} is not the card of task {task.name!r}")
    noises = NOISES
    if args.noises is not None:
        try:
            noises = tuple(float(n) for n in args.noises.split(","))
        except ValueError:
            raise ValueError(f"--noises {args.noises!r}: give numbers, e.g. 0.05,0.3") from None
    rules = args.rules.split(",") if args.rules else None
    episodes = EPISODES if args.episodes is None else args.episodes
    quality = label_quality(task, rules=rules, noises=noises, episodes=episodes)
    section = render_section(quality, args.card)
    print(section, end="")
    if card is not None:
        card.write_text(replace_section(card.read_text(), section))
        print(f"wrote the label-quality section of {card}")
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    import json

    from lcgym.data.card import LabelStats
    from lcgym.data.verify import CHECKSUM_KEY, read_episodes

    check_at_least(args.labels, 0, "--labels")
    root = Path(args.root).resolve()
    dataset, episodes, checksum = read_episodes(args.dataset, root)
    meta = dataset.storage.metadata
    task = get_task(meta["lcgym"]["task"]) if "lcgym" in meta else None
    print(f"{args.dataset}: {dataset.total_episodes} episodes, {dataset.total_steps} steps")
    print(
        json.dumps(
            {k: v for k, v in meta.items() if k in ("description", "requirements")}, indent=1
        )
    )
    if task is not None:
        stats = LabelStats.of(task, episodes)
        print(f"good <A>: {100 * stats.good_share:.1f}%  stages: {stats.stage_shares}")
    for text in episodes[0].labels[: args.labels]:
        print("  ", text)
    if args.verify:
        recorded = meta.get("lcgym", {}).get(CHECKSUM_KEY)
        state = "matches the build's" if recorded else "none recorded at build time to compare"
        print(f"content sha256 {checksum} ({state}; every file read)")
    return 0


def _cmd_relabel(args: argparse.Namespace) -> int:
    from lcgym.data.relabel import relabel_dataset

    if not args.components or set(args.components) - set(COMPONENTS):
        raise ValueError(
            f"--components {args.components!r}: use a non-empty subset of {COMPONENTS!r}"
        )
    if args.to == args.dataset:
        raise ValueError(f"--to {args.to!r} is the source dataset; choose a new id")
    written = relabel_dataset(
        args.dataset,
        args.to,
        components=args.components,
        verbose=args.verbose,
        root=args.root,
        rule=args.rule,
    )
    print(f"wrote {written}")
    return 0


def _cmd_combine(args: argparse.Namespace) -> int:
    from lcgym.data.combine import combine_datasets

    print(f"wrote {combine_datasets(args.datasets, args.to, root=args.root)}")
    return 0


def _cmd_subset(args: argparse.Namespace) -> int:
    from lcgym.data.subset import subset_dataset, tagged_id

    behaviours = [b.strip() for b in args.behaviours.split(",") if b.strip()]
    target, block = subset_dataset(
        args.dataset, behaviours, args.to or tagged_id(args.dataset, args.tag), root=args.root
    )
    print(f"wrote {target}: {block['episodes']} episodes of {', '.join(block['kept_behaviours'])}")
    return 0


def _cmd_pseudo_expert(args: argparse.Namespace) -> int:
    from lcgym.data.pseudo_expert import pseudo_expert_dataset, render_partition_card

    target, block = pseudo_expert_dataset(
        args.dataset, args.n, args.to, root=args.root, span=args.span
    )
    card = render_partition_card(block, target)
    if args.card:
        Path(args.card).parent.mkdir(parents=True, exist_ok=True)
        Path(args.card).write_text(card)
    print(card)
    print(f"wrote {target}")
    return 0


def _format_action(action: Sequence[float]) -> str:
    return "[" + " ".join(f"{float(a):+.2f}" for a in action) + "]"


def _cmd_play(args: argparse.Namespace) -> int:
    import gymnasium as gym
    import numpy as np

    import lcgym  # noqa: F401  (registers the env ids)

    if args.episodes < 1:
        raise ValueError(f"--episodes must be at least 1, got {args.episodes}")
    check_at_least(args.seed, 0, "--seed")
    if args.stride < 1 or not args.fps > 0:
        raise ValueError(f"--stride must be ≥ 1 and --fps > 0, got {args.stride} / {args.fps}")
    act: Callable[[np.ndarray, dict], np.ndarray]
    reset: Callable[[int], None]
    if args.model:
        policy = load_model(args.model)
        if args.task and get_task(args.task).name != policy.task.name:
            raise ValueError(f"{args.model} is a {policy.task.name} model, not {args.task}")
        task, who, reset = policy.task, f"{policy.name} ({args.model})", policy.reset

        def act(obs: np.ndarray, info: dict) -> np.ndarray:
            return policy.act(obs)
    else:
        task, who = get_task(_task_argument(args)), "expert"

        def reset(seed: int) -> None:
            """The expert is deterministic."""

        def act(obs: np.ndarray, info: dict) -> np.ndarray:
            return np.asarray(info["expert_action"])

    env = gym.make(task.env_id, render_mode="rgb_array") if args.record else gym.make(task.env_id)
    frames: list[Any] = []
    try:
        for episode in range(args.episodes):
            seed = args.seed + episode
            reset(seed)
            obs, info = env.reset(seed=seed)
            print(f"{task.title} episode {episode} (seed {seed}), actions by {who}")
            print(f"{'t':>3}  {'action':<{8 * task.act_dim}} {'<A>':<4}  critique")
            t, done = 0, False
            while not done:
                action = act(obs, info)
                obs, _, terminated, truncated, info = env.step(action)
                if args.record and t % args.stride == 0:
                    frames.append(captioned_frame(env.render(), info["critique"], t))
                good = "good" if int(info["critique_codes"][1]) == 1 else "bad"
                print(
                    f"{t:>3}  {_format_action(action):<{8 * task.act_dim}} {good:<4}  "
                    f"{info['critique']}"
                )
                t, done = t + 1, terminated or truncated
            print(f"success: {bool(info['success'])} after {t} steps")
    finally:
        env.close()
    if args.record:
        write_gif(frames, args.record, args.fps)
        print(f"wrote {args.record} ({len(frames)} frames)")
    return 0


def captioned_frame(frame: Any, critique: str, step: int, width: int = 320) -> Any:
    """A rendered frame scaled to ``width`` px with the step's critique drawn under it."""
    import textwrap

    from PIL import Image, ImageDraw, ImageFont

    image = Image.fromarray(frame)
    image = image.resize((width, round(image.height * width / image.width)))
    font = ImageFont.load_default(size=11)
    lines = textwrap.wrap(f"t={step}: {critique}", width=58)
    band = 14 * len(lines) + 6
    canvas = Image.new("RGB", (width, image.height + band), "white")
    canvas.paste(image, (0, 0))
    draw = ImageDraw.Draw(canvas)
    for i, line in enumerate(lines):
        draw.text((4, image.height + 3 + 14 * i), line, fill="black", font=font)
    return canvas


def write_gif(frames: list[Any], path: str, fps: float) -> None:
    """Frames of :func:`captioned_frame` as a looping GIF (written atomically)."""
    from PIL import Image

    if not frames:
        raise ValueError("no frames to record")
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    height = max(f.height for f in frames)
    padded = []
    for frame in frames:  # GIF frames share one size: pad captions of fewer lines
        canvas = Image.new("RGB", (frame.width, height), "white")
        canvas.paste(frame, (0, 0))
        padded.append(canvas.convert("P", palette=1, colors=128))
    tmp = target.with_suffix(".tmp.gif")
    padded[0].save(tmp, save_all=True, append_images=padded[1:], duration=round(1000 / fps), loop=0)
    tmp.replace(target)


def _add_plugin(
    parser: argparse.ArgumentParser, sub: argparse._SubParsersAction, entry: EntryPoint, run: bool
) -> None:
    """The plugin subcommand of ``entry``, loaded (its package is imported). One that fails to
    import is listed as unavailable, and exits with code 2 saying why when ``run``."""
    name = entry.name
    try:
        command = entry.load()
    except ImportError as err:
        if run:
            parser.exit(2, f"{parser.prog}: error: {name} is unavailable: {entry.value} ({err})\n")
        sub.add_parser(name, help=f"unavailable ({err})", add_help=False)
        return
    if not isinstance(command, Command):
        raise TypeError(f"entry point {name} = {entry.value} is not an lcgym.cli.Command")
    p = sub.add_parser(name, help=command.help, description=command.help)
    command.add_arguments(p)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``lcgym`` parser; ``command`` names the subcommand that is run. Plugins are loaded
    for it, and all of them without one (the listing of ``--help``); otherwise a plugin
    subcommand is a placeholder, so that a core command imports no plugin."""
    parser = Parser(prog="lcgym", description=f"{__doc__}\nTasks: {task_names()}.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("list", help="registered tasks and which datasets exist locally")
    add_root_argument(p)
    p.set_defaults(func=_cmd_list)

    p = sub.add_parser("build", help="collect and write lcgym/<task>/{expert,general}-vN")
    p.add_argument(
        "task_positional", nargs="?", metavar="task", help=f"task (or --task): {task_names()}"
    )
    p.add_argument("--task", help=f"task name: {task_names()}")
    p.add_argument("--recipe", help="recipe TOML (default: the task's packaged recipe)")
    p.add_argument("--scale", type=float, default=1.0, help="multiply every episode/step budget")
    p.add_argument("--seed", type=int, help="override the recipe's seed")
    p.add_argument(
        "--tag",
        help="write lcgym/<task>/{expert,general}-TAG-vN instead (a second build beside the "
        "first, e.g. --seed 1 --tag seed1, to combine)",
    )
    add_root_argument(p)
    p.add_argument("--overwrite", action="store_true", help="replace existing datasets")
    p.add_argument("--card", help="also write the dataset card (Markdown) to this path")
    p.add_argument("--quiet", action="store_true", help="no progress bars, no card on stdout")
    p.add_argument(
        "--workers",
        type=int,
        default=1,
        help="processes collecting episodes (the same datasets as one; default: 1)",
    )
    p.set_defaults(func=_cmd_build)

    p = sub.add_parser(
        "label-quality",
        help="good-<A> share of expert, noisy and random behaviours per label rule (held out)",
    )
    p.add_argument("task", help=f"task: {task_names()}")
    p.add_argument(
        "--episodes", type=int, help="episodes per behaviour (default: the cards' number)"
    )
    p.add_argument(
        "--noises", help="comma list of the noisy rows' noise levels (default: the cards')"
    )
    p.add_argument("--rules", help="comma list of label rules (default: all of the task's)")
    p.add_argument("--card", help="rewrite the label-quality section of this dataset card")
    p.set_defaults(func=_cmd_label_quality)

    p = sub.add_parser("show", help="summarise a labelled Minari dataset")
    p.add_argument("dataset", help="e.g. lcgym/boxclose/general-v2")
    add_root_argument(p)
    p.add_argument("--labels", type=int, default=5, help="labels of the first episode to print")
    p.add_argument(
        "--verify", action="store_true", help="print the content checksum (checked on every load)"
    )
    p.set_defaults(func=_cmd_show)

    p = sub.add_parser("relabel", help="re-label a dataset with other label settings, new id")
    p.add_argument("dataset", help="source dataset, e.g. lcgym/boxclose/general-v2")
    p.add_argument("--to", required=True, help="new dataset id, e.g. lcgym/boxclose/general-TA-v2")
    p.add_argument("--components", default=COMPONENTS, help="label components kept")
    p.add_argument("--verbose", action="store_true", help="paraphrased (verbose) label text")
    p.add_argument(
        "--rule", default="paper", help="label rule: paper or one of the task's (lcgym list)"
    )
    add_root_argument(p)
    p.set_defaults(func=_cmd_relabel)

    p = sub.add_parser("combine", help="combine lcgym datasets of one task (keeps lcgym metadata)")
    p.add_argument("datasets", nargs="+", help="source datasets, e.g. lcgym/sweep/general-v2 ...")
    p.add_argument("--to", required=True, help="new dataset id, e.g. lcgym/sweep/combined-v2")
    add_root_argument(p)
    p.set_defaults(func=_cmd_combine)

    p = sub.add_parser("subset", help="the episodes of some behaviours of a dataset, new id")
    p.add_argument("dataset", help="source dataset, e.g. lcgym/boxclose/general-v2")
    p.add_argument(
        "--behaviours", required=True, help="comma list of the source's behaviours to keep"
    )
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--to", help="new dataset id")
    where.add_argument(
        "--tag", help="new id: -TAG before the version (general-v2 -> general-TAG-v2)"
    )
    add_root_argument(p)
    p.set_defaults(func=_cmd_subset)

    p = sub.add_parser(
        "pseudo-expert",
        help="pseudo-expert partition of a labelled D_G: its runs of ≥ N consecutive good <A>",
    )
    p.add_argument("dataset", help="source dataset, e.g. lcgym/boxclose/general-v2")
    p.add_argument("--n", type=int, required=True, help="least run length N (≥ 1), e.g. 5")
    p.add_argument(
        "--to",
        help="new dataset id (default: 'general' in the source's name becomes "
        "'pseudo-expert-n<N>', e.g. lcgym/boxclose/pseudo-expert-n5-v2)",
    )
    p.add_argument(
        "--span",
        default="episode",
        help="'episode': a run stays within an episode (default); 'stream': it goes on across "
        "episodes as stored",
    )
    p.add_argument("--card", help="also write the partition's card (Markdown) to this path")
    add_root_argument(p)
    p.set_defaults(func=_cmd_pseudo_expert)

    p = sub.add_parser("play", help="roll out the expert or a saved model, print each critique")
    p.add_argument(
        "--task", help=f"task of the expert: {task_names()} (default with --model: the model's)"
    )
    p.add_argument(
        "--model",
        help="saved model folder, read by an installed plugin (lcgym_algos: Learner.save's); "
        "default: the expert",
    )
    p.add_argument("--seed", type=int, default=0, help="env seed of the first episode")
    p.add_argument("--episodes", type=int, default=1, help="episodes (seeds seed, seed+1, ...)")
    p.add_argument("--record", help="also write the rendered rollout with its critiques as a GIF")
    p.add_argument("--fps", type=float, default=5.0, help="frames per second of --record")
    p.add_argument("--stride", type=int, default=1, help="record every this many steps")
    p.set_defaults(func=_cmd_play)

    for name, entry in plugin_commands().items():
        if name in sub.choices:
            print(
                f"lcgym: warning: plugin {entry.value} ignored: {name!r} is built in",
                file=sys.stderr,
            )
        elif command is None or name == command:
            _add_plugin(parser, sub, entry, run=name == command)
        else:
            sub.add_parser(name, add_help=False)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``lcgym``; bad input (unknown task, existing dataset, bad recipe) exits with code 2."""
    argv = list(sys.argv[1:] if argv is None else argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    prepare_numerics(argv)  # --numerics reproducible: its environment before a plugin loads torch
    parser = build_parser(command)
    args = parse_args(parser, argv)
    args.argv = argv
    return run_command(parser, args)


if __name__ == "__main__":
    # run as ``python -m lcgym.cli``: hand over to the imported module, whose ``Command`` is
    # the class the plugins (``from lcgym.cli import Command``) instantiate
    from lcgym.cli import main as module_main

    raise SystemExit(module_main())
