"""Behaviour subsets of a labelled dataset: a D_G made of some of its behaviours only.

The paper's mixed-quality D_G "spans expert-like, suboptimal and random behaviours" without
saying in which shares. Which behaviours a D_G holds decides what a pseudo-expert partition of
it keeps (:mod:`lcgym.data.pseudo_expert`): near-expert noisy behaviours whose <A> is almost
always good fill it at every N. :func:`subset_dataset` writes the episodes of chosen
behaviours (in source order, the source's behaviour table and indices unchanged, so
``is_expert`` and the behaviour names still hold) as a new lcgym dataset; its ``lcgym`` block
records the source, its content checksum and the behaviours kept.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import lcgym
from lcgym.data.collection import code_digest, create_dataset, write_atomically
from lcgym.data.verify import (
    CHECKSUM_KEY,
    carried_metadata,
    content_checksum,
    read_source,
    source_env,
)

KIND = "subset"
"""The ``kind`` of a subset's ``lcgym`` metadata block."""


def tagged_id(dataset_id: str, tag: str) -> str:
    """``-<tag>`` before the version: ``lcgym/boxclose/general-v2`` → ``general-coarse-v2``."""
    stem, dash, version = dataset_id.rpartition("-")
    if not (dash and version.startswith("v") and version[1:].isdigit()):
        raise ValueError(f"dataset id {dataset_id!r} does not end in -v<N>")
    if not tag or not tag.replace("-", "").isalnum():
        raise ValueError(f"a dataset tag is letters, digits and '-', got {tag!r}")
    return f"{stem}-{tag}-{version}"


def subset_dataset(
    source_id: str,
    behaviours: Sequence[str],
    target_id: str,
    root: str | Path | None = None,
) -> tuple[str, dict[str, Any]]:
    """Write the episodes of ``behaviours`` (names of the source's behaviour table) of the
    lcgym dataset ``source_id`` as ``target_id``, atomically like ``build``.

    Returns ``(target_id, its lcgym metadata block)``. ValueError names an unknown behaviour.
    """
    base, source, episodes, checksum, block, task = read_source(source_id, target_id, root)
    table = list(block["behaviours"])
    unknown = [b for b in behaviours if b not in table]
    if unknown or not behaviours:
        raise ValueError(
            f"behaviours {unknown or '(none)'} are not in {source_id}; it has {', '.join(table)}"
        )
    wanted = {table.index(b) for b in behaviours}
    kept = [e for e in episodes if e.behaviour in wanted]
    metadata = source.storage.metadata
    lcgym_block = {
        **block,
        "version": lcgym.__version__,
        "code": code_digest(),
        "kind": KIND,
        "source": source_id,
        "source_content_sha256": checksum,
        "kept_behaviours": [table[i] for i in sorted(wanted)],
        "episodes": len(kept),
        CHECKSUM_KEY: content_checksum(kept),
    }
    names = ", ".join(lcgym_block["kept_behaviours"])
    description = (
        f"lcgym {task.title}: the {names} episodes of {source_id} "
        f"({len(kept)} episodes, {sum(e.steps for e in kept)} steps)."
    )

    def create(dataset_id: str) -> None:
        create_dataset(
            dataset_id,
            kept,
            source_env(metadata, task.env_id),
            lcgym_block,
            algorithm_name=f"lcgym-subset:{names}:{source_id}",
            description=description,
            requirements=list(metadata.get("requirements", [])),
            **carried_metadata(metadata),
        )

    write_atomically(base, create, [target_id])
    return target_id, lcgym_block


__all__ = ["KIND", "subset_dataset", "tagged_id"]
