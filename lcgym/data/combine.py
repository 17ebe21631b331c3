"""Combine lcgym datasets of one task into a new one that keeps lcgym's metadata.

``minari.combine_datasets`` keeps Minari's fields only: the combined dataset loses the
``lcgym`` block (task, behaviour table, label heads, label settings, checksum) that
``lcgym show``, the loaders and relabelling read. :func:`combine_datasets` writes the union of
the sources' episodes (in source order) with that block rebuilt: one behaviour table (the
sources' behaviour ids remapped into it), the sources' ids, their common label settings, a
new content checksum and reference scores.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

import lcgym
from lcgym.core.task import get_task
from lcgym.data.collection import (
    LABEL_CONFIG_KEY,
    code_digest,
    create_dataset,
    datasets_root,
    provenance,
    write_atomically,
)
from lcgym.data.episodes import Episode
from lcgym.data.verify import CHECKSUM_KEY, content_checksum, read_episodes


def _remapped(episode: Episode, mapping: dict[int, int]) -> Episode:
    behaviour = np.array([mapping[int(b)] for b in episode.infos["behaviour"]], dtype=np.int64)
    infos = {**episode.infos, "behaviour": behaviour}
    return dataclasses.replace(episode, behaviour=mapping[episode.behaviour], infos=infos)


def combine_datasets(
    source_ids: Sequence[str], target_id: str, root: str | Path | None = None
) -> str:
    """Write the episodes of ``source_ids`` (lcgym datasets of one task and label setting)
    as ``target_id``; returns ``target_id``. Written atomically like ``build``."""
    if len(source_ids) < 2:
        raise ValueError("combine needs at least two source datasets")
    if target_id in source_ids:
        raise ValueError(f"target {target_id!r} is one of the sources; choose a new id")
    base = datasets_root(root)
    if (base / target_id).exists():
        raise FileExistsError(f"{target_id} already exists under {base}; choose another id")
    blocks: list[dict[str, Any]] = []
    metas: list[dict[str, Any]] = []
    episodes: list[Episode] = []
    behaviours: list[str] = []
    for source_id in source_ids:
        dataset, source_episodes, _ = read_episodes(source_id, base)
        meta = dataset.storage.metadata
        block = meta.get("lcgym")
        if not isinstance(block, dict) or "task" not in block:
            raise ValueError(f"{source_id} is not an lcgym dataset (no 'lcgym' metadata block)")
        if blocks and block["task"] != blocks[0]["task"]:
            raise ValueError(
                f"{source_id} is a {block['task']} dataset, {source_ids[0]} a "
                f"{blocks[0]['task']} one; combine datasets of one task"
            )
        if blocks and block.get(LABEL_CONFIG_KEY) != blocks[0].get(LABEL_CONFIG_KEY):
            raise ValueError(
                f"{source_id} has label settings {block.get(LABEL_CONFIG_KEY)}, "
                f"{source_ids[0]} {blocks[0].get(LABEL_CONFIG_KEY)}; relabel one first"
            )
        mapping = {}
        for index, name in enumerate(block["behaviours"]):
            if name not in behaviours:
                behaviours.append(name)
            mapping[index] = behaviours.index(name)
        episodes += [_remapped(e, mapping) for e in source_episodes]
        blocks.append(block)
        metas.append(meta)
    task = get_task(blocks[0]["task"])
    expert = [float(np.sum(e.rewards)) for e in episodes if e.is_expert]
    lcgym_block = {
        "version": lcgym.__version__,
        "code": code_digest(),
        "task": task.name,
        "kind": "combined",
        "combined_from": list(source_ids),
        "recipes": [b.get("recipe") for b in blocks],
        "behaviours": behaviours,
        "heads": blocks[0]["heads"],
        "episodes": len(episodes),
        "seeds": [min(e.seed for e in episodes), max(e.seed for e in episodes)],
        LABEL_CONFIG_KEY: blocks[0].get(LABEL_CONFIG_KEY),
        CHECKSUM_KEY: content_checksum(episodes),
    }
    scores = [m.get("ref_min_score") for m in metas]
    extra: dict[str, Any] = {}
    if expert and all(s is not None for s in scores):
        extra.update(
            ref_min_score=float(np.mean(scores)),
            ref_max_score=float(np.mean(expert)),
            num_episodes_average_score=len(expert),
        )
    description = f"lcgym {task.title}: the episodes of {', '.join(source_ids)}, combined."
    requirements = sorted({r for m in metas for r in m.get("requirements", [])})
    write_atomically(
        base,
        lambda dataset_id: create_dataset(
            dataset_id,
            episodes,
            task.env_id,
            lcgym_block,
            algorithm_name="lcgym-combine:" + ",".join(source_ids),
            author="lcgym developers",
            description=description,
            requirements=requirements,
            **extra,
            **provenance(),
        ),
        [target_id],
    )
    return target_id
