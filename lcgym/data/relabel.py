"""Re-run the label generator on stored episodes (no simulation).

A transition's label depends only on (s_t, a_t, s_{t+1}), π_E(s_t) and π_E(s_{t+1}) (stored
in the infos), the expert's label features (stored too) and the episode's language
generator, so relabelling with the same style reproduces a dataset's labels exactly, and
another style (components, verbose) or label rule (``Task.label_rules``, e.g. a stricter
<A>) gives the ablation labels of the same data.
:func:`relabel_dataset` writes such a relabelled copy as a new Minari dataset.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

import lcgym
from lcgym.core.critique import Critique
from lcgym.core.task import PAPER_RULE, get_task
from lcgym.core.templates import Style
from lcgym.core.wrapper import language_rng
from lcgym.data.collection import (
    LABEL_CONFIG_KEY,
    code_digest,
    create_dataset,
    write_atomically,
)
from lcgym.data.episodes import INFO_FIELDS, Episode
from lcgym.data.verify import CHECKSUM_KEY, carried_metadata, content_checksum, read_source


def relabel_critiques(
    task: str, episode: Episode, style: Style | None = None, rule: str = PAPER_RULE
) -> list[Critique]:
    """The rendered critiques of one episode's transitions (length T) under label ``rule``."""
    spec = get_task(task)
    labeler = spec.labeler(rule)
    rng = language_rng(episode.seed)
    style = style or Style()
    infos = episode.infos
    extra = [k for k in infos if k not in INFO_FIELDS]

    def info_at(t: int) -> dict[str, Any]:
        return {"success": bool(infos["success"][t]), **{k: np.asarray(infos[k][t]) for k in extra}}

    labeler.reset(episode.observations[0], info_at(0))
    critiques = []
    for t in range(episode.steps):
        transition = spec.transition(
            episode.observations[t],
            np.asarray(episode.actions[t], dtype=np.float64),
            episode.observations[t + 1],
            np.asarray(infos["expert_action"][t]),
            np.asarray(infos["expert_action"][t + 1]),
            info_at(t + 1),
        )
        critiques.append(labeler.label(transition).with_text(rng, style))
    return critiques


def relabel_episode(task: str, episode: Episode, style: Style | None = None) -> list[str]:
    """Label texts of one episode's transitions (length T)."""
    return [c.text for c in relabel_critiques(task, episode, style)]


def relabel(task: str, episodes: Iterable[Episode], style: Style | None = None) -> list[list[str]]:
    """Label texts of every episode."""
    return [relabel_episode(task, episode, style) for episode in episodes]


def relabelled(
    task: str, episode: Episode, style: Style | None = None, rule: str = PAPER_RULE
) -> Episode:
    """A copy of ``episode`` whose critique, codes and label reward are recomputed."""
    critiques = relabel_critiques(task, episode, style, rule)
    infos = dict(episode.infos)
    infos["critique"] = [episode.infos["critique"][0], *(c.text for c in critiques)]
    codes = np.array(episode.infos["critique_codes"], dtype=np.int64, copy=True)
    rewards = np.array(episode.infos["critique_reward"], dtype=np.float64, copy=True)
    for t, critique in enumerate(critiques, start=1):
        codes[t] = critique.codes
        rewards[t] = critique.reward
    infos["critique_codes"], infos["critique_reward"] = codes, rewards
    return dataclasses.replace(episode, infos=infos)


def rule_dataset_id(dataset_id: str, rule: str) -> str:
    """The id of ``dataset_id`` relabelled with label ``rule``: ``-<rule>`` before the version
    (``lcgym/boxclose/general-v2`` → ``lcgym/boxclose/general-strict-v2``); the paper's rule
    keeps the id."""
    from lcgym.data.subset import tagged_id

    return dataset_id if rule == PAPER_RULE else tagged_id(dataset_id, rule)


def relabel_dataset(
    source_id: str,
    target_id: str,
    components: str = "TAM",
    verbose: bool = False,
    root: str | Path | None = None,
    rule: str = PAPER_RULE,
) -> str:
    """Write ``target_id``: dataset ``source_id`` relabelled with another label configuration.

    Observations, actions, rewards, seeds and every other info are kept; the labels
    (critique text, codes, label reward) are regenerated with ``components`` / ``verbose`` and
    the task's label ``rule``.
    The source's metadata is kept (description, author, requirements, the lcgym block); the
    lcgym block records the label configuration and the source id, and the recorded env spec
    gets ``components`` / ``verbose``, so ``recover_environment()`` labels the same way.
    Written atomically like ``build`` (staging folder, then rename).

    Args:
        source_id: an lcgym dataset, e.g. ``"lcgym/boxclose/general-v2"``.
        target_id: the new dataset id (must not exist).
        components: any non-empty subset of ``"TAM"``.
        verbose: the verbose paraphrase style.
        root: Minari datasets folder (default: ``$MINARI_DATASETS_PATH``).
        rule: the task's label rule (``"paper"`` or one of ``Task.label_rules``); recorded
            in the lcgym block and the env spec only when it is not the paper's.

    Returns:
        ``target_id``.
    """
    from gymnasium.envs.registration import EnvSpec

    style = Style.make(components, verbose)
    base, source, episodes, source_checksum, block, task = read_source(source_id, target_id, root)
    task.labeler(rule)  # an unknown rule fails before any episode is relabelled
    metadata = source.storage.metadata
    episodes = [relabelled(task.name, episode, style, rule) for episode in episodes]
    config: dict[str, Any] = {
        "components": "".join(c for c in "TAM" if c in style.components),
        "verbose": verbose,
    }
    env_config: dict[str, Any] = dict(config)
    if rule != PAPER_RULE:
        config["rule"] = env_config["label_rule"] = rule
    env_spec = metadata.get("env_spec")
    spec = EnvSpec.from_json(env_spec) if isinstance(env_spec, str) else None
    env: str | EnvSpec = task.env_id
    if spec is not None:
        env = dataclasses.replace(spec, kwargs={**spec.kwargs, **env_config})
    lcgym_block = {
        **block,
        "version": lcgym.__version__,
        "code": code_digest(),
        LABEL_CONFIG_KEY: config,
        "relabelled_from": source_id,
        "source_content_sha256": source_checksum,
        CHECKSUM_KEY: content_checksum(episodes),
    }
    extra = carried_metadata(metadata, also=("algorithm_name",))
    description = f"{metadata.get('description', '')} Relabelled from {source_id} with " + (
        f"label components {config['components']}{', verbose' if verbose else ''}"
        + (f", label rule {rule!r}." if rule != PAPER_RULE else ".")
    )
    write_atomically(
        base,
        lambda dataset_id: create_dataset(
            dataset_id,
            episodes,
            env,
            lcgym_block,
            description=description.strip(),
            requirements=list(metadata.get("requirements", [])),
            **extra,
        ),
        [target_id],
    )
    return target_id


__all__ = [
    "relabel",
    "relabel_critiques",
    "relabel_dataset",
    "relabel_episode",
    "relabelled",
    "rule_dataset_id",
]
