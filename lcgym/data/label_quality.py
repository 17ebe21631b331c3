"""Label quality: does <A> rank the expert above noisier behaviours above random actions?

:func:`label_quality` rolls out the expert, the noisy expert at several noise levels (the
recipes' ``noisy`` behaviour: Gaussian noise with a std given as a share of each action
dimension's half-range) and uniform random actions on held-out seeds, and labels every
transition with each of the task's label rules at once (one rollout, one labeler per rule).
A label rule is informative when its good-<A> share falls with the behaviour's quality:
:meth:`LabelQuality.ranked` checks expert > noisy (by increasing noise) > random, each gap at
least a margin. Dataset cards carry the table (:meth:`LabelQuality.to_markdown`); the shared
task suite checks the ranking of every task's last rule.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

import lcgym  # noqa: F401  (registers the envs)
from lcgym.core.task import Task, get_task
from lcgym.data.behaviours import Behaviour
from lcgym.data.collection import EVAL_SEED_OFFSET

NOISES: tuple[float, ...] = (0.05, 0.1, 0.3)
"""Noise levels of the noisy-expert rows (std as a share of each action dimension's half-range)."""
EPISODES = 20
"""Episodes per behaviour of a card's table."""
SEED_OFFSET = EVAL_SEED_OFFSET
"""Episode ``i`` of every behaviour resets with env seed ``SEED_OFFSET + i``: held out from
every dataset's seeds, and the same states for each behaviour (a paired comparison)."""
MARGIN = 0.02
"""Least gap of good-<A> share between neighbouring behaviours for :meth:`LabelQuality.ranked`:
2 points, below the 3-4 points by which the sign rules of Maze and Parking separate the expert
from noise 0.1 (a sign rule barely sees noise 0.05: < 1 point on Maze), above their seed noise."""
BEHAVIOUR_STREAM = 0x1AB0
"""Spawn key of the behaviours' noise generators (separate from the simulator's seeds)."""
BEGIN = "<!-- label-quality:begin -->"
END = "<!-- label-quality:end -->"
"""Markers around a card's label-quality section (:func:`replace_section`)."""


@dataclass(frozen=True)
class BehaviourQuality:
    """One behaviour's row: episodes, steps, success rate and good-<A> share per rule."""

    behaviour: Behaviour
    episodes: int
    steps: int
    success: float
    good: dict[str, float]


@dataclass(frozen=True)
class LabelQuality:
    """Good-<A> shares of expert, noisy-expert and random behaviours under each label rule.

    Attributes:
        task: the task name.
        rules: the label rules measured (columns of the table).
        rows: expert, noisy by increasing noise, random.
        episodes: episodes per behaviour.
        seed_offset: env seed of episode 0 (episode ``i``: ``seed_offset + i``).
        max_steps: episodes truncated after this many steps (None: full episodes).
    """

    task: str
    rules: tuple[str, ...]
    rows: tuple[BehaviourQuality, ...]
    episodes: int
    seed_offset: int
    max_steps: int | None = None

    def gaps(self, rule: str) -> list[tuple[str, str, float]]:
        """(better, worse, good share of better − of worse) for each neighbouring pair."""
        if rule not in self.rules:
            raise ValueError(f"rule {rule!r} was not measured; measured: {', '.join(self.rules)}")
        return [
            (a.behaviour.name, b.behaviour.name, a.good[rule] - b.good[rule])
            for a, b in itertools.pairwise(self.rows)
        ]

    def failures(self, margin: float = MARGIN, rule: str | None = None) -> list[str]:
        """The neighbouring pairs whose gap is below ``margin`` (rule default: the last one)."""
        rule = rule or self.rules[-1]
        return [
            f"{better} {100 * (gap + self.by_name(worse).good[rule]):.1f}% vs {worse} "
            f"{100 * self.by_name(worse).good[rule]:.1f}% (gap {100 * gap:+.1f} < "
            f"{100 * margin:.1f} points)"
            for better, worse, gap in self.gaps(rule)
            if not gap >= margin
        ]

    def ranked(self, margin: float = MARGIN, rule: str | None = None) -> bool:
        """Expert > noisy (by increasing noise) > random in good-<A> share, each gap ≥ margin."""
        return not self.failures(margin, rule)

    def by_name(self, name: str) -> BehaviourQuality:
        return next(row for row in self.rows if row.behaviour.name == name)

    def to_markdown(self) -> str:
        """Rows: behaviours; columns: good <A> per rule, success, episodes, steps."""
        head = " | ".join(f"good <A> `{rule}`" for rule in self.rules)
        lines = [
            f"| behaviour | {head} | success | episodes | steps |",
            "|---|" + "---:|" * (len(self.rules) + 3),
        ]
        for row in self.rows:
            shares = " | ".join(_pct(row.good[rule]) for rule in self.rules)
            lines.append(
                f"| {row.behaviour.name} | {shares} | {_pct(row.success)} | {row.episodes} | "
                f"{row.steps} |"
            )
        return "\n".join(lines)


def _pct(x: float) -> str:
    return "–" if math.isnan(x) else f"{100 * x:.1f}%"


def behaviours(noises: Sequence[float] = NOISES) -> tuple[Behaviour, ...]:
    """Expert, noisy expert per noise level (increasing), uniform random."""
    noisy = tuple(Behaviour(f"noisy-{n:.2f}", "noisy", noise=n) for n in sorted(noises))
    return (Behaviour("expert", "expert"), *noisy, Behaviour("random", "random"))


def _episode_goods(
    env: gym.Env,
    task: Task,
    behaviour: Behaviour,
    rules: tuple[str, ...],
    seed: int,
    rng: np.random.Generator,
    max_steps: int | None,
) -> tuple[np.ndarray, bool]:
    """(good <A> per step and rule, bool (T, R); success) of one episode."""
    labelers = [task.labeler(rule) for rule in rules]
    low = np.asarray(env.action_space.low, dtype=np.float64)
    high = np.asarray(env.action_space.high, dtype=np.float64)
    obs, info = env.reset(seed=seed)
    for labeler in labelers:
        labeler.reset(obs, info)
    goods: list[list[bool]] = []
    done = False
    while not done and (max_steps is None or len(goods) < max_steps):
        expert = info["expert_action"]
        action = behaviour.act(expert, low, high, rng)
        next_obs, _, terminated, truncated, info = env.step(action)
        t = task.transition(obs, action, next_obs, expert, info["expert_action"], info)
        goods.append([labeler.label(t).optimal for labeler in labelers])
        obs, done = next_obs, terminated or truncated
    return np.asarray(goods, dtype=bool).reshape(-1, len(rules)), bool(info["success"])


def label_quality(
    task: str | Task,
    rules: Sequence[str] | None = None,
    noises: Sequence[float] = NOISES,
    episodes: int = EPISODES,
    seed_offset: int = SEED_OFFSET,
    max_steps: int | None = None,
) -> LabelQuality:
    """Measure the good-<A> share per behaviour and label rule (see the module docstring).

    Args:
        task: task name or :class:`Task`.
        rules: label rules to measure (default: all of ``task.rule_names``).
        noises: noise levels of the noisy-expert rows, each > 0.
        episodes: episodes per behaviour (≥ 1); episode ``i`` resets with ``seed_offset + i``.
        seed_offset: env seed of episode 0 (default: held-out evaluation seeds).
        max_steps: truncate episodes after this many steps (cheap checks; None: full).

    Raises:
        ValueError: bad arguments or an unknown rule (one line).
    """
    spec = get_task(task)
    rules = tuple(spec.rule_names if rules is None else rules)
    if not rules:
        raise ValueError("label_quality needs at least one label rule")
    for rule in rules:
        spec.labeler(rule)  # an unknown rule fails before the simulator starts
    if episodes < 1:
        raise ValueError(f"label_quality needs episodes >= 1, got {episodes}")
    if max_steps is not None and max_steps < 1:
        raise ValueError(f"label_quality needs max_steps >= 1 or None, got {max_steps}")
    if not all(n > 0 for n in noises) or len(set(noises)) != len(noises):
        raise ValueError(f"noise levels must be distinct and > 0, got {tuple(noises)}")
    env = gym.make(spec.env_id)
    rows = []
    try:
        for index, behaviour in enumerate(behaviours(noises)):
            goods, successes = [], []
            for i in range(episodes):
                seed = seed_offset + i
                rng = np.random.default_rng(np.random.SeedSequence([seed, BEHAVIOUR_STREAM, index]))
                good, success = _episode_goods(env, spec, behaviour, rules, seed, rng, max_steps)
                goods.append(good)
                successes.append(success)
            steps = np.concatenate(goods)
            rows.append(
                BehaviourQuality(
                    behaviour=behaviour,
                    episodes=episodes,
                    steps=len(steps),
                    success=float(np.mean(successes)),
                    good={rule: float(steps[:, k].mean()) for k, rule in enumerate(rules)},
                )
            )
    finally:
        env.close()
    return LabelQuality(spec.name, rules, tuple(rows), episodes, seed_offset, max_steps)


def refresh_command(quality: LabelQuality, card: str | None = None) -> str:
    """The ``lcgym label-quality`` command that measures ``quality`` (and rewrites ``card``)."""
    parts = ["lcgym label-quality", quality.task]
    if quality.episodes != EPISODES:
        parts.append(f"--episodes {quality.episodes}")
    noises = tuple(row.behaviour.noise for row in quality.rows if row.behaviour.kind == "noisy")
    if noises != NOISES:
        parts.append("--noises " + ",".join(f"{n:g}" for n in noises))
    if quality.rules != get_task(quality.task).rule_names:
        parts.append("--rules " + ",".join(quality.rules))
    if card:
        parts.append(f"--card {card}")
    return " ".join(parts)


def render_section(quality: LabelQuality, card: str | None = None) -> str:
    """A card's label-quality section, between :data:`BEGIN` and :data:`END`; its refresh
    command names ``card``."""
    if quality.max_steps is not None or quality.seed_offset != SEED_OFFSET:
        raise ValueError("a card's label-quality table uses full episodes on the held-out seeds")
    command = refresh_command(quality, card)
    seeds = f"EVAL_SEED_OFFSET + i = {quality.seed_offset} + i"
    rule = quality.rules[-1]
    verdict = "holds" if quality.ranked(MARGIN, rule) else "does not hold"
    return "\n".join(
        [
            BEGIN,
            "## Label quality",
            "",
            f"Good-<A> share per behaviour and label rule, {quality.episodes} episodes per "
            f"behaviour on held-out seeds ({seeds}, the same seeds for every behaviour), "
            "noisy = the expert + Gaussian noise with the given std as a share of each action "
            "dimension's half-range. Refresh with "
            f"`{command}`.",
            "",
            quality.to_markdown(),
            "",
            f"Ranking expert > noisy (by noise) > random by ≥ {100 * MARGIN:.0f} points under "
            f"rule `{rule}`: {verdict}"
            + (f" ({'; '.join(quality.failures(MARGIN, rule))})." if verdict != "holds" else "."),
            END,
            "",
        ]
    )


def replace_section(card: str, section: str) -> str:
    """``card`` with its label-quality section replaced by ``section`` (inserted before
    "## Sample labels", else appended, when the card has none yet)."""
    if BEGIN in card and END in card:
        start, stop = card.index(BEGIN), card.index(END) + len(END)
        return card[:start] + section.rstrip("\n") + card[stop:]
    if BEGIN in card or END in card:
        raise ValueError(f"the card has only one of the markers {BEGIN} and {END}")
    anchor = card.find("## Sample labels")
    if anchor < 0:
        return card.rstrip("\n") + "\n\n" + section
    return card[:anchor] + section + "\n" + card[anchor:]


__all__ = [
    "BehaviourQuality",
    "LabelQuality",
    "behaviours",
    "label_quality",
    "refresh_command",
    "render_section",
    "replace_section",
]
