"""Collect labelled episodes and write them as Minari datasets (atomically, resumably).

``build(recipe)`` collects D_E (expert episodes) then each mixture entry of D_G, writes
``lcgym/<task>/expert-vN`` and ``lcgym/<task>/general-vN`` (``Task.dataset_id``) under
``MINARI_DATASETS_PATH``:

* **Deterministic.** Episode ``i`` resets with env seed ``recipe.seed * 1_000_000 + i`` and
  draws its behaviour noise from ``default_rng([recipe.seed, i, BEHAVIOUR_STREAM])``; the
  label text comes from the env's seeded language generator.
* **Atomic.** Datasets are written into a hidden staging folder beside the final location and
  renamed into place only when complete; an interrupted build leaves no partial dataset, and
  the staging folder of a killed one is removed by the next write.
* **Locked.** A build holds a lock per (root, task): a second build of the same datasets
  refuses, naming the running one's pid; writes under one root take turns.
* **Resumable.** Each finished recipe entry is cached under ``.lcgym-cache/``; a rerun of the
  same recipe picks up after the last finished entry. The cache is removed after the write.
* **Parallel.** With ``workers > 1`` the episodes of an entry are collected ahead, in index
  order, by that many processes (each with its own env); since an episode is a function of the
  recipe and its index alone, the datasets are the serial build's, byte for byte.
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import json
import multiprocessing
import os
import pickle
import shutil
import tempfile
import warnings
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

import lcgym
from lcgym.core.task import Task, get_task
from lcgym.data.behaviours import Behaviour
from lcgym.data.episodes import Episode, stack_infos, to_minari_buffer
from lcgym.data.recipe import Recipe
from lcgym.data.verify import CHECKSUM_KEY, content_checksum

BEHAVIOUR_STREAM = 0xBE4A
SEEDS_PER_BUILD = 1_000_000
EVAL_SEED_OFFSET = 10**9
"""Evaluation episodes use env seeds from here on: disjoint from every dataset's seeds."""


def episode_seed(recipe: Recipe, index: int) -> int:
    """Env seed of the ``index``-th episode of a build."""
    return recipe.seed * SEEDS_PER_BUILD + index


def episode_index(recipe: Recipe, seed: int) -> int:
    """Index within its build of the episode reset with ``seed`` (inverse of episode_seed)."""
    return seed - episode_seed(recipe, 0)


def collect_episode(
    env: gym.Env, behaviour: Behaviour, behaviour_id: int, seed: int, rng: np.random.Generator
) -> Episode:
    """Run one episode of ``behaviour`` on a labelled env reset with ``seed``."""
    low = np.asarray(env.action_space.low, dtype=np.float64)
    high = np.asarray(env.action_space.high, dtype=np.float64)
    extra = {"behaviour": behaviour_id, "is_expert": behaviour.is_expert}
    obs, info = env.reset(seed=seed)
    observations, actions, rewards, terminations, truncations = [obs], [], [], [], []
    infos = [{**info, **extra}]
    done = False
    while not done:
        action = behaviour.act(info["expert_action"], low, high, rng)
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        actions.append(action)
        rewards.append(float(reward))
        terminations.append(bool(terminated))
        truncations.append(bool(truncated))
        infos.append({**info, **extra})
        done = terminated or truncated
    return Episode(
        seed=seed,
        behaviour=behaviour_id,
        observations=np.asarray(observations, dtype=np.float64),
        actions=np.asarray(actions, dtype=np.float32),
        rewards=np.asarray(rewards, dtype=np.float64),
        terminations=np.asarray(terminations, dtype=bool),
        truncations=np.asarray(truncations, dtype=bool),
        infos=stack_infos(infos),
    )


def code_digest() -> str:
    """Hash of lcgym's own source files: any change to envs, experts or labels changes it."""
    digest = hashlib.sha256()
    for path in sorted(Path(lcgym.__file__).parent.rglob("*.py")):
        digest.update(path.read_bytes())
    return digest.hexdigest()


def recipe_hash(recipe: Recipe) -> str:
    """Short hash of a recipe and the lcgym source, naming its build cache (a cache written by
    other code is never reused)."""
    payload = json.dumps({"recipe": recipe.to_dict(), "code": code_digest()}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:12]


def _entries(recipe: Recipe) -> list[tuple[int, Behaviour, str, int]]:
    """(behaviour id, behaviour, budget kind, budget) for D_E then every mixture entry."""
    entries = [(0, recipe.behaviours[0], "episodes", recipe.expert_episodes)]
    for index, entry in enumerate(recipe.mixture, start=1):
        entries.append((index, entry.behaviour, "steps", entry.steps))
    return entries


def _atomic_pickle(obj: Any, path: Path) -> None:
    tmp = path.with_suffix(".tmp")
    with open(tmp, "wb") as file:
        pickle.dump(obj, file, protocol=pickle.HIGHEST_PROTOCOL)
    os.replace(tmp, path)


def indexed_episode(recipe: Recipe, env: gym.Env, behaviour_id: int, index: int) -> Episode:
    """Episode ``index`` of a build, of behaviour ``behaviour_id``: its env seed and behaviour
    stream depend on the recipe and the index alone (not on the episodes before it)."""
    rng = np.random.default_rng([recipe.seed, index, BEHAVIOUR_STREAM])
    behaviour = recipe.behaviours[behaviour_id]
    return collect_episode(env, behaviour, behaviour_id, episode_seed(recipe, index), rng)


_WORKER: dict[str, Any] = {}
"""A build worker's recipe and env (kept for all the episodes it collects)."""


def _init_worker(recipe: Recipe) -> None:
    _WORKER["recipe"] = recipe
    _WORKER["env"] = gym.make(get_task(recipe.task).env_id)


def _worker_episode(behaviour_id: int, index: int) -> Episode:
    return indexed_episode(_WORKER["recipe"], _WORKER["env"], behaviour_id, index)


def _episodes_from(
    recipe: Recipe,
    behaviour_id: int,
    start: int,
    env: gym.Env,
    executor: ProcessPoolExecutor | None,
    ahead: int,
) -> Iterator[Episode]:
    """Episodes ``start``, ``start + 1``, … of one entry, in index order; with an executor,
    ``ahead`` of them are being collected in its processes at any time (those not consumed when
    the entry's budget is met are discarded)."""
    if executor is None:
        yield from (indexed_episode(recipe, env, behaviour_id, i) for i in itertools.count(start))
        return
    indices = itertools.count(start)
    pending: deque[Future] = deque()
    try:
        while True:
            while len(pending) < ahead:
                pending.append(executor.submit(_worker_episode, behaviour_id, next(indices)))
            yield pending.popleft().result()
    finally:
        for future in pending:
            future.cancel()


def _check_workers(workers: int) -> None:
    """Refuse a worker count below one (before a build takes its lock or makes its cache)."""
    if workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")


def collect(
    recipe: Recipe, cache_dir: Path | None = None, progress: bool = True, workers: int = 1
) -> list[Episode]:
    """Collect every episode of a recipe: D_E first, then the mixture, in recipe order;
    ``workers`` processes collect ahead (the same episodes as one)."""
    _check_workers(workers)
    task = get_task(recipe.task)
    env = gym.make(task.env_id)
    executor = None
    if workers > 1:  # spawned: no forked simulator or torch state
        context = multiprocessing.get_context("spawn")
        executor = ProcessPoolExecutor(
            workers, mp_context=context, initializer=_init_worker, initargs=(recipe,)
        )
    episodes: list[Episode] = []
    index = 0  # the next episode's index: its seed and behaviour stream
    try:
        for behaviour_id, behaviour, budget_kind, budget in _entries(recipe):
            cached = cache_dir / f"entry_{behaviour_id}.pkl" if cache_dir else None
            if cached is not None and cached.exists():
                with open(cached, "rb") as file:
                    chunk = pickle.load(file)
                episodes.extend(chunk)
                index = max(index, episode_index(recipe, chunk[-1].seed) + 1)
                continue
            successes_only = behaviour_id == 0 and recipe.expert_successes_only
            chunk = []
            desc = f"{task.name}/{behaviour.name}"
            with tqdm(
                total=budget, desc=desc, unit=budget_kind[:-1], disable=None if progress else True
            ) as bar:
                used = 0
                stream = _episodes_from(recipe, behaviour_id, index, env, executor, 2 * workers)
                while used < budget:
                    episode = next(stream)
                    index += 1
                    if successes_only and not episode.success:
                        continue
                    chunk.append(episode)
                    count = 1 if budget_kind == "episodes" else episode.steps
                    bar.update(min(count, budget - used))
                    used += count
                stream.close()
            if cached is not None:
                _atomic_pickle(chunk, cached)
            episodes.extend(chunk)
    finally:
        env.close()
        if executor is not None:
            executor.shutdown(cancel_futures=True)
    return episodes


@contextlib.contextmanager
def use_datasets_root(path: str | Path) -> Iterator[None]:
    """Point Minari (``MINARI_DATASETS_PATH``) at ``path`` inside the ``with`` block."""
    previous = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(path)
    try:
        yield
    finally:
        if previous is None:
            del os.environ["MINARI_DATASETS_PATH"]
        else:
            os.environ["MINARI_DATASETS_PATH"] = previous


def datasets_root(root: str | Path | None = None) -> Path:
    """The Minari datasets folder: ``root``, else ``$MINARI_DATASETS_PATH``, else Minari's."""
    if root is not None:
        path = Path(root).resolve()
    else:
        from minari.storage import get_dataset_path

        path = Path(get_dataset_path()).resolve()
    path.mkdir(parents=True, exist_ok=True)
    return path


LABEL_CONFIG_KEY = "labels"
"""Key of the label configuration (components, verbose) in the lcgym metadata block."""


def _metadata(recipe: Recipe, kind: str, episodes: list[Episode]) -> dict[str, Any]:
    task = get_task(recipe.task)
    part = "the expert dataset D_E" if kind == "expert" else "the general dataset D_G (⊇ D_E)"
    return {
        "description": (
            f"lcgym {task.title}: {part}. {task.description} {recipe.description} Per-step "
            "infos: critique (label text), critique_codes (classifier heads), critique_reward, "
            "expert_action, success, behaviour, is_expert."
        ),
        "lcgym": {
            "version": lcgym.__version__,
            "code": code_digest(),
            "task": task.name,
            "kind": kind,
            "recipe": recipe.to_dict(),
            "behaviours": [b.name for b in recipe.behaviours],
            "heads": [{"name": h.name, "classes": list(h.classes)} for h in task.schema.heads],
            "episodes": len(episodes),
            "seeds": [min(e.seed for e in episodes), max(e.seed for e in episodes)],
            LABEL_CONFIG_KEY: {"components": "TAM", "verbose": False},
            CHECKSUM_KEY: content_checksum(episodes),
        },
    }


def create_dataset(
    dataset_id: str,
    episodes: list[Episode],
    env: str | gym.envs.registration.EnvSpec,
    lcgym_metadata: dict[str, Any],
    **metadata: Any,
) -> None:
    """Create one Minari dataset (HDF5) of ``episodes`` under ``$MINARI_DATASETS_PATH``.

    ``env`` is the collection and evaluation env (id or spec); ``metadata`` are further
    arguments of :func:`minari.create_dataset_from_buffers` (author, description, …);
    ``lcgym_metadata`` becomes the dataset's ``lcgym`` metadata block.
    """
    import minari

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*(code_permalink|author_email).*")
        dataset = minari.create_dataset_from_buffers(
            dataset_id=dataset_id,
            buffer=[to_minari_buffer(ep, i) for i, ep in enumerate(episodes)],
            env=env,
            eval_env=env,
            data_format="hdf5",
            **metadata,
        )
    dataset.storage.update_metadata({"lcgym": lcgym_metadata})


def reference_scores(episodes: list[Episode], recipe: Recipe) -> tuple[float, float]:
    """(ref_min_score, ref_max_score) for ``minari.get_normalized_score``: the mean return of
    the build's random-behaviour episodes (else of its worst behaviour) and of its expert
    episodes, measured on the collected episodes themselves."""
    returns: dict[int, list[float]] = {}
    for episode in episodes:
        returns.setdefault(episode.behaviour, []).append(float(np.sum(episode.rewards)))
    means = {b: float(np.mean(r)) for b, r in returns.items()}
    expert = [float(np.sum(e.rewards)) for e in episodes if e.is_expert]
    kinds = {i: b.kind for i, b in enumerate(recipe.behaviours)}
    random = [b for b in means if kinds.get(b) == "random"]
    low = float(np.mean([means[b] for b in random])) if random else min(means.values())
    return low, float(np.mean(expert))


def provenance() -> dict[str, str]:
    """``code_permalink`` and (when known) ``author_email`` of a build.

    The permalink names the exact code: lcgym's version, the git commit of the source tree
    when it is a checkout (``+dirty`` with uncommitted changes) and the hash of lcgym's source
    files. The contact is ``$LCGYM_AUTHOR_EMAIL``, else the checkout's ``git config user.email``.
    """
    import subprocess

    here = Path(lcgym.__file__).resolve().parent

    def git(*args: str) -> str:
        try:
            done = subprocess.run(["git", *args], capture_output=True, text=True, cwd=here)
        except OSError:
            return ""
        return done.stdout.strip() if done.returncode == 0 else ""

    commit = git("rev-parse", "HEAD")
    if commit and git("status", "--porcelain", "--", "."):
        commit += "+dirty"
    permalink = f"lcgym {lcgym.__version__}, source sha256 {code_digest()[:16]}"
    if commit:
        permalink += f", git {commit}"
    info = {"code_permalink": permalink}
    email = os.environ.get("LCGYM_AUTHOR_EMAIL") or git("config", "user.email")
    if email:
        info["author_email"] = email
    return info


def _create(
    dataset_id: str,
    recipe: Recipe,
    kind: str,
    episodes: list[Episode],
    scores: tuple[float, float],
    origin: dict[str, str],
) -> None:
    task = get_task(recipe.task)
    meta = _metadata(recipe, kind, episodes)
    create_dataset(
        dataset_id,
        episodes,
        task.env_id,
        meta["lcgym"],
        algorithm_name=f"lcgym-recipe:{','.join(b.name for b in recipe.behaviours)}",
        author="lcgym developers",
        description=meta["description"],
        requirements=[f"lcgym=={lcgym.__version__}", *task.requirements],
        ref_min_score=scores[0],
        ref_max_score=scores[1],
        num_episodes_average_score=sum(e.is_expert for e in episodes),
        **origin,
    )


@contextlib.contextmanager
def file_lock(path: Path, blocking: bool, what: str) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``path`` (released when the process dies, even killed).

    Not ``blocking``: if another process holds it, a FileExistsError saying ``what`` runs and
    that process's pid.
    """
    import fcntl

    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "?"
            raise FileExistsError(
                f"{what} is already running (pid {holder}, lock {path}); wait for it to finish"
            ) from None
        handle.seek(0)
        handle.truncate()
        handle.write(str(os.getpid()))
        handle.flush()
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


LOCKS = ".lcgym-locks"
"""Folder under a datasets root of the lock files of builds and writes."""
STAGING_PREFIX = ".lcgym-staging-"


def write_atomically(
    root: Path,
    create: Callable[[str], None],
    dataset_ids: list[str],
    overwrite: bool = False,
) -> None:
    """Create datasets with ``create(dataset_id)`` in a staging folder, then move them in.

    The staging folder is a hidden sibling under ``root``; the datasets are renamed into
    place only once all of them are complete, so an interruption leaves no partial dataset.
    Writes under one root hold its write lock: staging folders left by a killed write are
    removed by the next one, and existing datasets are replaced only with ``overwrite`` (checked
    under the lock, so two concurrent writers cannot both replace).
    """
    with file_lock(root / LOCKS / "write.lock", blocking=True, what="a dataset write"):
        for stale in root.glob(f"{STAGING_PREFIX}*"):  # no live writer: we hold the lock
            shutil.rmtree(stale, ignore_errors=True)
        existing = [i for i in dataset_ids if (root / i).exists()]
        if existing and not overwrite:
            raise FileExistsError(
                f"{', '.join(existing)} already exist(s) under {root}; rebuild with "
                "overwrite=True (lcgym build --overwrite)"
            )
        staging = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=root))
        try:
            with use_datasets_root(staging):
                for dataset_id in dataset_ids:
                    create(dataset_id)
            for dataset_id in dataset_ids:
                final = root / dataset_id
                final.parent.mkdir(parents=True, exist_ok=True)
                if final.exists():
                    os.replace(final, staging / f"replaced-{final.name}")
                os.replace(staging / dataset_id, final)
            namespaces = {
                "/".join(i.split("/")[:depth])
                for i in dataset_ids
                for depth in range(1, i.count("/") + 1)
            }
            for namespace in sorted(namespaces):
                meta = root / namespace / "namespace_metadata.json"
                staged = staging / namespace / "namespace_metadata.json"
                if not meta.exists() and staged.exists():
                    shutil.copyfile(staged, meta)
        finally:
            shutil.rmtree(staging, ignore_errors=True)


def dataset_ids(task: Task, tag: str | None = None) -> dict[str, str]:
    """``{kind: id}`` of a build: ``Task.dataset_id(kind)``, or with ``tag`` the ids
    ``lcgym/<task>/<kind>-<tag>-vN`` (a second build beside the first, e.g. another seed)."""
    ids = {kind: task.dataset_id(kind) for kind in ("expert", "general")}
    if tag is None:
        return ids
    if (
        not tag
        or not all(c.isalnum() or c in "_" for c in tag)
        or (tag[0] == "v" and tag[1:].isdigit())
    ):
        raise ValueError(f"tag {tag!r}: use letters, digits and '_' (not a version like v1)")
    suffix = f"-v{task.dataset_version}"
    return {kind: i.removesuffix(suffix) + f"-{tag}{suffix}" for kind, i in ids.items()}


def write_datasets(
    recipe: Recipe,
    episodes: list[Episode],
    root: str | Path | None = None,
    overwrite: bool = False,
    tag: str | None = None,
) -> dict[str, str]:
    """Write D_E and D_G of ``episodes`` as Minari datasets; returns ``{kind: dataset_id}``
    (:func:`dataset_ids`: the task's ids, or with ``tag`` tagged ones)."""
    task = get_task(recipe.task)
    root = datasets_root(root)
    ids = dataset_ids(task, tag)
    parts = {"expert": [e for e in episodes if e.is_expert], "general": episodes}
    if not parts["expert"]:
        raise ValueError("recipe produced no expert episodes")
    kinds = {dataset_id: kind for kind, dataset_id in ids.items()}
    scores, origin = reference_scores(episodes, recipe), provenance()
    write_atomically(
        root,
        lambda dataset_id: _create(
            dataset_id, recipe, kinds[dataset_id], parts[kinds[dataset_id]], scores, origin
        ),
        list(ids.values()),
        overwrite,
    )
    return ids


def build(
    recipe: Recipe,
    root: str | Path | None = None,
    overwrite: bool = False,
    progress: bool = True,
    tag: str | None = None,
    workers: int = 1,
) -> tuple[dict[str, str], list[Episode]]:
    """Collect a recipe (resuming from its cache; ``workers`` processes, :func:`collect`) and
    write its two datasets (with ``tag``: under the tagged ids of :func:`dataset_ids`)."""
    _check_workers(workers)
    root = datasets_root(root)
    task = get_task(recipe.task)
    ids = list(dataset_ids(task, tag).values())
    if not overwrite and any((root / i).exists() for i in ids):
        raise FileExistsError(
            f"{' / '.join(ids)} already exist under {root}; pass overwrite=True (--overwrite)"
        )
    what = f"a build of {task.name} under {root}"
    with file_lock(root / LOCKS / f"build-{task.name}.lock", blocking=False, what=what):
        cache_dir = root / ".lcgym-cache" / f"{task.name}-{recipe_hash(recipe)}"
        cache_dir.mkdir(parents=True, exist_ok=True)
        episodes = collect(recipe, cache_dir=cache_dir, progress=progress, workers=workers)
        written = write_datasets(recipe, episodes, root=root, overwrite=overwrite, tag=tag)
        shutil.rmtree(cache_dir, ignore_errors=True)
    return written, episodes
