"""Dataset integrity: a content checksum recorded at build time, checked on load.

The checksum (:func:`content_checksum`) covers what a learner reads — every episode's seed,
behaviour, observations, actions, rewards, terminations, truncations and per-step infos
(label text included) in canonical dtypes — and none of the metadata, so the same data built
by two versions of lcgym has the same checksum. ``lcgym build`` stores it in the dataset's
``lcgym`` metadata block (``content_sha256``); :func:`read_episodes` (used by every loader of
``lcgym_algos`` and by ``lcgym show --verify``) recomputes it and names the file and the
rebuild command when the file is unreadable or its content differs.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lcgym.data.episodes import INFO_FIELDS, Episode, load_episodes

CHECKSUM_KEY = "content_sha256"
"""Key of the content checksum in a dataset's ``lcgym`` metadata block."""


class DatasetError(ValueError):
    """A dataset file is missing, unreadable or not the content its metadata records."""


def _canonical(values: Any) -> np.ndarray:
    array = np.asarray(values)
    if array.dtype == np.bool_:
        return array.astype(np.uint8)
    if np.issubdtype(array.dtype, np.floating):
        return array.astype("<f8")
    if np.issubdtype(array.dtype, np.integer):
        return array.astype("<i8")
    raise TypeError(f"no canonical form for dtype {array.dtype}")


def content_checksum(episodes: Sequence[Episode]) -> str:
    """SHA-256 of the episodes' content in canonical dtypes (float64, int64, uint8, UTF-8)."""
    digest = hashlib.sha256()

    def add(name: str, values: Any) -> None:
        if name in INFO_FIELDS and INFO_FIELDS[name] is str:
            digest.update(f"{name}:str:{len(values)}\0".encode())
            digest.update("\0".join(values).encode("utf-8"))
            return
        array = _canonical(values)
        digest.update(f"{name}:{array.dtype.str}:{array.shape}\0".encode())
        digest.update(np.ascontiguousarray(array).tobytes())

    for episode in episodes:
        digest.update(f"episode:{episode.seed}:{episode.behaviour}\0".encode())
        add("observations", episode.observations)
        add("actions", episode.actions)
        add("rewards", episode.rewards)
        add("terminations", episode.terminations)
        add("truncations", episode.truncations)
        for key in sorted(episode.infos):
            add(key, episode.infos[key])
    return digest.hexdigest()


def _rebuild_hint(metadata: dict[str, Any], root: Path) -> str:
    task = metadata.get("lcgym", {}).get("task", "<task>")
    return f"rebuild it with `lcgym build {task} --overwrite --root {root}`"


def read_metadata(dataset_id: str, root: Path) -> dict[str, Any]:
    """The dataset's ``metadata.json``; DatasetError if it is missing or not JSON."""
    path = root / dataset_id / "data" / "metadata.json"
    if not path.exists():
        raise DatasetError(
            f"no dataset {dataset_id!r} under {root} (`lcgym list --root {root}` shows what "
            "is there; `lcgym build <task>` makes one)"
        )
    try:
        return json.loads(path.read_text())
    except ValueError:
        raise DatasetError(f"{path} is not valid JSON (truncated?); rebuild the dataset") from None


def read_episodes(dataset_id: str, root: str | Path) -> tuple[Any, list[Episode], str]:
    """(Minari dataset, episodes, content checksum) of ``dataset_id`` under ``root``, verified.

    DatasetError names the file when it cannot be read or when its content checksum differs
    from the one recorded at build time (datasets built before checksums were recorded have
    none to compare and are read as they are).
    """
    import minari

    from lcgym.data.collection import use_datasets_root

    root = Path(root).resolve()
    metadata = read_metadata(dataset_id, root)
    data_file = root / dataset_id / "data" / "main_data.hdf5"
    try:
        with use_datasets_root(root):
            dataset = minari.load_dataset(dataset_id)
            episodes = load_episodes(dataset)
    except Exception as err:  # h5py / minari errors of a corrupt file carry no path
        raise DatasetError(
            f"{data_file} is unreadable ({err.__class__.__name__}: {err}); "
            + _rebuild_hint(metadata, root)
        ) from None
    checksum = _checksum_of(str(data_file), data_file.stat().st_mtime_ns, episodes)
    recorded = metadata.get("lcgym", {}).get(CHECKSUM_KEY)
    if recorded is not None and recorded != checksum:
        raise DatasetError(
            f"{data_file}: content checksum {checksum[:12]} differs from the {recorded[:12]} "
            "recorded at build time (the file was changed or damaged); "
            + _rebuild_hint(metadata, root)
        )
    return dataset, episodes, checksum


def read_source(
    source_id: str, target_id: str, root: str | Path
) -> tuple[Path, Any, list[Episode], str, dict[str, Any], Any]:
    """What a dataset derived from ``source_id`` (relabelled, filtered) starts from: (datasets
    folder, Minari dataset, verified episodes, content checksum, its ``lcgym`` block, task).

    ValueError when ``target_id`` is the source or the source is not an lcgym dataset;
    FileExistsError when ``target_id`` exists.
    """
    from lcgym.core.task import get_task
    from lcgym.data.collection import datasets_root

    if target_id == source_id:
        raise ValueError(f"target dataset id must differ from the source, got {target_id!r}")
    base = datasets_root(root)
    if (base / target_id).exists():
        raise FileExistsError(f"{target_id} already exists under {base}; choose another id")
    source, episodes, checksum = read_episodes(source_id, base)
    block = source.storage.metadata.get("lcgym")
    if not isinstance(block, dict) or "task" not in block:
        raise ValueError(f"{source_id} is not an lcgym dataset (no 'lcgym' metadata block)")
    return base, source, episodes, checksum, block, get_task(block["task"])


CARRIED_METADATA = (
    "author",
    "author_email",
    "code_permalink",
    "ref_min_score",
    "ref_max_score",
    "num_episodes_average_score",
)
"""Minari metadata a derived dataset keeps from its source (when the source has them)."""


def source_env(metadata: dict[str, Any], default: str) -> Any:
    """The env spec a derived dataset keeps: the source's recorded ``env_spec``, else the id
    ``default`` (the task's env)."""
    from gymnasium.envs.registration import EnvSpec

    spec = metadata.get("env_spec")
    return EnvSpec.from_json(spec) if isinstance(spec, str) else default


def carried_metadata(metadata: dict[str, Any], also: tuple[str, ...] = ()) -> dict[str, Any]:
    """The :data:`CARRIED_METADATA` fields (and ``also``) the source's ``metadata`` sets."""
    keys = (*also, *CARRIED_METADATA)
    return {key: metadata[key] for key in keys if metadata.get(key) is not None}


def _checksum_of(path: str, mtime_ns: int, episodes: list[Episode]) -> str:
    key = (path, mtime_ns)
    if key not in _CHECKSUMS:
        _CHECKSUMS[key] = content_checksum(episodes)
    return _CHECKSUMS[key]


_CHECKSUMS: dict[tuple[str, int], str] = {}
"""Checksums of files already read in this process (by path and modification time)."""


def dataset_checksum(dataset_id: str, root: str | Path) -> str:
    """The verified content checksum of ``dataset_id`` (reads the file unless it was read)."""
    root = Path(root).resolve()
    data_file = root / dataset_id / "data" / "main_data.hdf5"
    if data_file.exists():
        key = (str(data_file), data_file.stat().st_mtime_ns)
        if key in _CHECKSUMS:
            return _CHECKSUMS[key]
    return read_episodes(dataset_id, root)[2]
