"""Pseudo-expert partitions of a labelled D_G: the paper's mixed-quality setting (its Table 4).

The paper builds a pseudo-expert dataset from D_G alone by "selecting sequences with N
consecutive positive <A>" and treats it as D_E. Two readings of "sequence" (``span``):

- ``"episode"`` (the default): within each episode of D_G, the maximal runs of consecutive
  transitions whose <A> label is good; a run of length ≥ N is kept whole (every step of it,
  not only its last N), shorter runs are dropped.
- ``"stream"``: the same over D_G's transitions as stored, one after another, so a run goes on
  across an episode's end into the next episode while both stay good. The paper's BoxClose
  expert episodes are 8.4 steps long (4,214 steps in 500) and its N = 10 partition is 86.8%
  expert steps, which no run inside an episode can give; runs across episodes can.

Each kept run (a stream run: each of its pieces within one episode) becomes one episode of the
new dataset, cut from its source episode (observations s_o … s_{o+L}, the step's labels and
infos) and truncated at its end unless the source episode terminated there; its source
episode index and offset o are stored in the episode's Minari metadata (``source_episode``,
``source_offset``).

Expert accuracy (the paper's quality proxy) is the share of kept steps that come from expert
episodes of D_G (``is_expert``: the episode belongs to D_E); the base rate is the share of
expert steps in D_G itself.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

import lcgym
from lcgym.core.task import Task, get_task
from lcgym.data.collection import code_digest, create_dataset, write_atomically
from lcgym.data.episodes import Episode
from lcgym.data.verify import (
    CHECKSUM_KEY,
    carried_metadata,
    content_checksum,
    read_source,
    source_env,
)

RULES = {
    "episode": "maximal runs of consecutive good-<A> transitions within each episode of the "
    "source, kept whole when at least N long; each run is one episode, truncated at its end",
    "stream": "maximal runs of consecutive good-<A> transitions of the source's transitions as "
    "stored (a run crosses episode ends), kept whole when at least N long; each run's piece "
    "within one source episode is one episode, truncated at its end",
}
"""The selection rule of each span, as recorded in a partition's metadata."""
SPANS = tuple(RULES)
"""How far a run reaches: within one episode, or across episodes in stored order."""
KIND = "pseudo-expert"
"""The ``kind`` of a partition's ``lcgym`` metadata block."""
SOURCE_KEYS = ("source_episode", "source_offset")
"""Per-episode Minari metadata of a partition: where its run starts in the source."""


@dataclasses.dataclass(frozen=True)
class Run:
    """A kept run: ``length`` transitions of source episode ``episode`` from step ``offset``."""

    episode: int
    offset: int
    length: int


@dataclasses.dataclass(frozen=True)
class PartitionStats:
    """Sizes and expert accuracy of a pseudo-expert partition of N."""

    n: int
    source_steps: int
    source_expert_steps: int
    runs: int
    kept_steps: int
    kept_expert_steps: int

    @property
    def expert_accuracy(self) -> float:
        """Share of kept steps from expert episodes of the source (NaN when none is kept)."""
        return self.kept_expert_steps / self.kept_steps if self.kept_steps else float("nan")

    @property
    def base_rate(self) -> float:
        """Share of expert steps in the source (the accuracy of keeping every step)."""
        return self.source_expert_steps / self.source_steps if self.source_steps else float("nan")

    def to_dict(self) -> dict[str, Any]:
        return {
            **dataclasses.asdict(self),
            "expert_accuracy": self.expert_accuracy,
            "base_rate": self.base_rate,
        }


def positive_runs(good: Sequence[bool] | np.ndarray, n: int) -> list[tuple[int, int]]:
    """``(offset, length)`` of every maximal run of True in ``good`` that is at least ``n`` long."""
    check_n(n)
    flags = np.concatenate([[False], np.asarray(good, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(flags.astype(np.int8)))
    starts, ends = edges[0::2], edges[1::2]
    return [(int(s), int(e - s)) for s, e in zip(starts, ends, strict=True) if e - s >= n]


def stream_runs(good: Sequence[np.ndarray], n: int) -> list[Run]:
    """The pieces, per episode, of every maximal run of True in the episodes' ``good`` flags
    read one after another (a run crosses episode ends) that is at least ``n`` long."""
    lengths = np.array([len(g) for g in good])
    starts = np.concatenate([[0], np.cumsum(lengths)])
    pieces = []
    for offset, length in positive_runs(np.concatenate([np.asarray(g, bool) for g in good]), n):
        end = offset + length
        first = int(np.searchsorted(starts, offset, side="right")) - 1
        for episode in range(first, len(good)):
            lo, hi = max(offset, starts[episode]), min(end, starts[episode + 1])
            if lo >= end:
                break
            if hi > lo:
                pieces.append(Run(episode, int(lo - starts[episode]), int(hi - lo)))
    return pieces


def check_span(span: str) -> None:
    """``span`` is one of :data:`SPANS`, else ValueError."""
    if span not in SPANS:
        raise ValueError(f"span must be one of {', '.join(SPANS)}, got {span!r}")


def check_n(n: int) -> None:
    """N is a whole number ≥ 1, else ValueError."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"N (consecutive good <A> steps) must be a whole number ≥ 1, got {n!r}")


def good_action(task: Task, episode: Episode) -> np.ndarray:
    """Per transition (length T), whether its <A> label is good (the task's <A> head)."""
    heads = task.schema.heads
    column = next(i for i, head in enumerate(heads) if head.component == "A")
    return episode.codes[:, column] == heads[column].classes.index("good")


def cut(episode: Episode, offset: int, length: int) -> Episode:
    """Transitions ``offset … offset + length - 1`` of ``episode`` as an episode of their own.

    Index 0 of its infos is the source's info at s_offset (π_E(s_offset), success, behaviour)
    with the reset's label fields (no text, codes -1, reward 0), as at any episode's reset; the
    last step is truncated unless the source terminated there.
    """
    end = offset + length
    infos: dict[str, Any] = {
        key: list(value[offset : end + 1])
        if isinstance(value, list)
        else np.array(value[offset : end + 1], copy=True)
        for key, value in episode.infos.items()
    }
    infos["critique"][0] = ""
    infos["critique_codes"][0] = -1
    infos["critique_reward"][0] = 0.0
    terminations = np.array(episode.terminations[offset:end], dtype=bool, copy=True)
    truncations = np.array(episode.truncations[offset:end], dtype=bool, copy=True)
    truncations[-1] = truncations[-1] or not terminations[-1]
    return dataclasses.replace(
        episode,
        observations=np.array(episode.observations[offset : end + 1], copy=True),
        actions=np.array(episode.actions[offset:end], copy=True),
        rewards=np.array(episode.rewards[offset:end], copy=True),
        terminations=terminations,
        truncations=truncations,
        infos=infos,
    )


def pseudo_expert_partition(
    task: str | Task, episodes: Sequence[Episode], n: int, span: str = "episode"
) -> tuple[list[Episode], list[Run], PartitionStats]:
    """The pseudo-expert partition of N of ``episodes`` (a labelled D_G, in order) under
    ``span`` (:data:`SPANS`): the kept runs as episodes, the runs, and the partition's sizes
    and expert accuracy."""
    check_n(n)
    check_span(span)
    spec = get_task(task)
    good = [good_action(spec, episode) for episode in episodes]
    if span == "stream":
        runs = stream_runs(good, n)
    else:
        runs = [
            Run(index, offset, length)
            for index, flags in enumerate(good)
            for offset, length in positive_runs(flags, n)
        ]
    kept = [cut(episodes[r.episode], r.offset, r.length) for r in runs]
    stats = PartitionStats(
        n=n,
        source_steps=sum(e.steps for e in episodes),
        source_expert_steps=sum(e.steps for e in episodes if e.is_expert),
        runs=len(runs),
        kept_steps=sum(r.length for r in runs),
        kept_expert_steps=sum(r.length for r in runs if episodes[r.episode].is_expert),
    )
    return kept, runs, stats


def behaviour_composition(
    episodes: Sequence[Episode], runs: Sequence[Run]
) -> dict[int, tuple[int, int, int]]:
    """Which behaviours fill a partition: ``{behaviour: (kept steps, runs, runs cut from an
    episode that succeeded)}`` over the behaviours of ``episodes`` (the source, in order)."""
    table = {b: [0, 0, 0] for b in sorted({e.behaviour for e in episodes})}
    for run in runs:
        source = episodes[run.episode]
        row = table[source.behaviour]
        row[0] += run.length
        row[1] += 1
        row[2] += int(source.success)
    return {b: (steps, count, won) for b, (steps, count, won) in table.items()}


def pseudo_expert_id(source_id: str, n: int, span: str = "episode") -> str:
    """The default id of the partition of N of ``source_id``: ``general`` in its name becomes
    ``pseudo-expert-n<N>`` (``lcgym/boxclose/general-v2`` → ``lcgym/boxclose/pseudo-expert-n5-v2``,
    ``general-seed1-v1`` → ``pseudo-expert-n5-seed1-v1``; span ``"stream"``:
    ``pseudo-expert-stream-n5-v2``); another name gets the prefix ``pseudo-expert-n<N>-``."""
    check_n(n)
    check_span(span)
    namespace, _, name = source_id.rpartition("/")
    prefix = "pseudo-expert-" + ("" if span == "episode" else f"{span}-") + f"n{n}"
    name = (
        prefix + name.removeprefix("general") if name.startswith("general") else f"{prefix}-{name}"
    )
    return f"{namespace}/{name}" if namespace else name


def _pct(x: float) -> str:
    return "–" if x != x else f"{100 * x:.1f}%"


def render_partition_card(block: dict[str, Any], target_id: str) -> str:
    """Markdown card of a partition from its ``lcgym`` metadata block."""
    stats = block["partition"]
    return "\n".join(
        [
            f"# {target_id}: pseudo-expert partition, N = {block['n']}",
            "",
            f"From `{block['source']}` (content sha256 `{block['source_content_sha256'][:16]}`). "
            f"Rule: {block['rule']}.",
            "",
            "| statistic | value |",
            "|---|---:|",
            f"| N | {block['n']} |",
            f"| kept runs (episodes) | {stats['runs']} |",
            f"| kept steps | {stats['kept_steps']} of {stats['source_steps']} |",
            f"| expert accuracy (kept steps from D_E episodes) | "
            f"{_pct(stats['expert_accuracy'])} |",
            f"| base rate (expert steps in the source) | {_pct(stats['base_rate'])} |",
            "",
        ]
    )


def pseudo_expert_dataset(
    source_id: str,
    n: int,
    target_id: str | None = None,
    root: str | Path | None = None,
    span: str = "episode",
) -> tuple[str, dict[str, Any]]:
    """Write the pseudo-expert partition of N of the labelled dataset ``source_id`` (a D_G).

    The rule of ``span`` (module docstring) keeps the maximal good-<A> runs of length ≥ ``n``.
    The new
    dataset keeps the source's env spec, requirements and reference scores; its ``lcgym``
    block (task, behaviour table, heads and label settings of the source, then ``kind``
    ``"pseudo-expert"``, ``rule``, ``span``, ``n``, ``source``, ``source_content_sha256``,
    ``partition``: :class:`PartitionStats` with expert accuracy and base rate, and the content
    checksum) is the card's source. Written atomically like ``build``.

    Args:
        source_id: an lcgym dataset, e.g. ``"lcgym/boxclose/general-v2"``.
        n: the least run length N (≥ 1).
        target_id: the new id (default :func:`pseudo_expert_id`; must not exist).
        root: Minari datasets folder (default: ``$MINARI_DATASETS_PATH``).
        span: ``"episode"`` or ``"stream"`` (:data:`SPANS`).

    Returns:
        ``(target_id, its lcgym metadata block)``.
    """
    import minari

    check_n(n)
    check_span(span)
    target_id = target_id or pseudo_expert_id(source_id, n, span)
    base, source, episodes, checksum, block, task = read_source(source_id, target_id, root)
    metadata = source.storage.metadata
    kept, runs, stats = pseudo_expert_partition(task, episodes, n, span)
    rule = RULES[span]
    if not kept:
        raise ValueError(
            f"no step of {source_id} lies in a run of ≥ {n} consecutive good <A> steps "
            "(longest runs are shorter); choose a smaller N"
        )
    lcgym_block = {
        "version": lcgym.__version__,
        "code": code_digest(),
        "task": task.name,
        "kind": KIND,
        "rule": rule,
        "span": span,
        "n": n,
        "source": source_id,
        "source_content_sha256": checksum,
        "partition": stats.to_dict(),
        **{k: block[k] for k in ("behaviours", "heads", "labels") if k in block},
        "episodes": len(kept),
        CHECKSUM_KEY: content_checksum(kept),
    }
    env = source_env(metadata, task.env_id)
    extra = carried_metadata(metadata)
    description = (
        f"lcgym {task.title}: pseudo-expert partition of {source_id}, N = {n} ({rule}). "
        f"{stats.runs} runs, {stats.kept_steps} of {stats.source_steps} steps; expert accuracy "
        f"{_pct(stats.expert_accuracy)} (base rate {_pct(stats.base_rate)})."
    )
    sources = [{SOURCE_KEYS[0]: r.episode, SOURCE_KEYS[1]: r.offset} for r in runs]

    def create(dataset_id: str) -> None:
        create_dataset(
            dataset_id,
            kept,
            env,
            lcgym_block,
            algorithm_name=f"lcgym-pseudo-expert:n{n}:{source_id}",
            description=description,
            requirements=list(metadata.get("requirements", [])),
            **extra,
        )
        minari.load_dataset(dataset_id).storage.update_episode_metadata(sources)

    write_atomically(base, create, [target_id])
    return target_id, lcgym_block


__all__ = [
    "KIND",
    "RULES",
    "SPANS",
    "PartitionStats",
    "Run",
    "check_n",
    "check_span",
    "cut",
    "good_action",
    "positive_runs",
    "pseudo_expert_dataset",
    "pseudo_expert_id",
    "pseudo_expert_partition",
    "render_partition_card",
    "stream_runs",
]
