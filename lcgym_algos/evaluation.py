"""Policy rollouts on ``lcgym/<Task>-v0`` with held-out seeds.

Evaluation seeds are ``EVAL_SEED_OFFSET + i`` (10⁹ + i), disjoint from every dataset's seeds.
Several envs step in lockstep so the policy runs on batches; with ``workers`` the seeds are
dealt to that many processes (:class:`RolloutPool`), each stepping its own envs in lockstep.

A session that reads no step infos (``needs_labels`` False: every policy but DT's) is rolled out
on the task's base env under its horizon, without the label wrapper: the wrapper only reads
the env (its expert and labeler), so the observations, rewards and ends are the same, and a
BlockPush episode costs ~20% less (``studies/blockpush_eval_cost.py``).
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import pickle
from collections import deque
from collections.abc import Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from lcgym.core.task import Task
from lcgym.data.collection import EVAL_SEED_OFFSET


@dataclasses.dataclass(frozen=True)
class EpisodeRecord:
    """One evaluation episode."""

    seed: int
    success: bool
    length: int
    episode_return: float


class StatelessSession:
    """Acts with ``learner.predict`` on the current observations."""

    def __init__(self, learner: Any, n_envs: int) -> None:
        self.learner = learner

    def reset(self, env_index: int, obs: np.ndarray) -> None:
        del env_index, obs

    def act(self, obs: np.ndarray, active: list[int]) -> np.ndarray:
        return self.learner.predict(obs[active])

    def observe(self, env_index: int, info: dict[str, Any]) -> None:
        """After each step of env ``env_index``: its info (label reward, critique)."""
        del env_index, info

    @property
    def needs_labels(self) -> bool:
        """Whether the session reads step infos: a session class that overrides
        :meth:`observe` (DT's, for its label returns) is rolled out on labelled envs."""
        return type(self).observe is not StatelessSession.observe


class PlanningSession(StatelessSession):
    """Observation history (T_o) and an action queue (T_a) per env, for diffusion policies."""

    def __init__(self, learner: Any, n_envs: int) -> None:
        self.learner = learner
        config = learner.config
        self.history = [deque(maxlen=config.obs_horizon) for _ in range(n_envs)]
        self.queue: list[deque] = [deque() for _ in range(n_envs)]

    def reset(self, env_index: int, obs: np.ndarray) -> None:
        self.history[env_index].clear()
        self.history[env_index].extend([obs] * self.history[env_index].maxlen)
        self.queue[env_index].clear()

    def act(self, obs: np.ndarray, active: list[int]) -> np.ndarray:
        learner = self.learner
        for i in active:
            self.history[i].append(obs[i])
        need = [i for i in active if not self.queue[i]]
        if need:
            hist = torch.as_tensor(
                np.stack([np.stack(self.history[i]) for i in need]),
                dtype=torch.float32,
                device=learner.device,
            )
            with torch.no_grad():
                plan = learner.plan(learner.normalizer.obs(hist))
                actions = learner.normalizer.unaction(plan).cpu().numpy()
            for row, i in enumerate(need):
                self.queue[i].extend(actions[row, : learner.config.action_horizon])
        return np.stack([self.queue[i].popleft() for i in active])


class Recording:
    """A learner stand-in for :func:`evaluate` that acts through ``learner``'s own session and
    keeps each episode's steps: ``steps[k]`` is the k-th seed's list of (observation, action)
    (seeds start in order, so the k-th reset is the k-th seed). For studies of trajectories."""

    def __init__(self, learner: Any) -> None:
        self.learner, self.task = learner, learner.task
        self.steps: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}

    def session(self, n_envs: int) -> RecordingSession:
        return RecordingSession(self, self.learner.session(n_envs), n_envs)


class RecordingSession:
    """The wrapped session's actions, each appended with its observation to the episode its
    env is on; labelled envs exactly when the wrapped session reads labels."""

    def __init__(self, recording: Recording, inner: Any, n_envs: int) -> None:
        self.recording, self.inner = recording, inner
        self.started, self.episode = 0, [0] * n_envs
        self.needs_labels = bool(getattr(inner, "needs_labels", True))

    def reset(self, env_index: int, obs: np.ndarray) -> None:
        self.episode[env_index] = self.started
        self.recording.steps[self.started] = []
        self.started += 1
        self.inner.reset(env_index, obs)

    def act(self, obs: np.ndarray, active: list[int]) -> np.ndarray:
        actions = self.inner.act(obs, active)
        for row, i in enumerate(active):
            self.recording.steps[self.episode[i]].append((obs[i].copy(), actions[row].copy()))
        return actions

    def observe(self, env_index: int, info: dict[str, Any]) -> None:
        self.inner.observe(env_index, info)


def make_eval_env(task: Task, labels: bool = True, **env_kwargs: Any) -> gym.Env:
    """An evaluation env: ``lcgym/<Task>-v0`` (labelled), or without labels the task's base
    env under its horizon (the same observations, rewards and ends, less work per step)."""
    if labels:
        return gym.make(task.env_id, **env_kwargs)
    kwargs = dict(env_kwargs)
    horizon = kwargs.pop("max_episode_steps", None) or task.horizon  # gym.make's own keyword
    return gym.wrappers.TimeLimit(task.make_base_env(**kwargs), horizon)


WRAPPER_KWARGS = frozenset({"components", "verbose", "callbacks", "label_rule"})
"""Env kwargs of the label wrapper: given, an evaluation rolls out on labelled envs."""


class EnvCache:
    """Evaluation envs kept from one evaluation to the next (a run's evaluations step the same
    envs). Building an env is not free (a MetaWorld env parses its MuJoCo XML, ~0.25 s; 10 per
    evaluation), and every episode starts from ``reset(seed=...)``, so which env ran which
    episodes before does not change a record (the same holds within one evaluation, where an
    env runs several episodes). Only envs made without ``env_kwargs`` are kept."""

    def __init__(self) -> None:
        self._envs: dict[tuple[str, bool], list[gym.Env]] = {}

    def get(self, task: Task, labels: bool, n_envs: int) -> list[gym.Env]:
        """``n_envs`` envs of ``task`` (labelled or base), made where fewer are kept."""
        envs = self._envs.setdefault((task.name, labels), [])
        while len(envs) < n_envs:
            envs.append(make_eval_env(task, labels))
        return envs[:n_envs]

    def close(self) -> None:
        for envs in self._envs.values():
            for env in envs:
                env.close()
        self._envs.clear()


def rollouts(
    learner: Any,
    seeds: Sequence[int],
    n_envs: int = 10,
    labels: bool | None = None,
    *,
    cache: EnvCache | None = None,
    **env_kwargs: Any,
) -> list[EpisodeRecord]:
    """One episode per seed in this process, ``n_envs`` envs in lockstep; records by seed.

    ``labels`` None: labelled envs only if the learner's session reads labels or
    ``env_kwargs`` name the wrapper's (:data:`WRAPPER_KWARGS`). ``cache``: take the envs from
    it and leave them open (without ``env_kwargs``), else make and close them here.
    """
    task = learner.task
    n_envs = max(1, min(n_envs, len(seeds)))
    session = learner.session(n_envs)
    if labels is None:
        labels = bool(getattr(session, "needs_labels", True)) or bool(
            WRAPPER_KWARGS & set(env_kwargs)
        )
    kept = cache is not None and not env_kwargs
    if kept:
        envs = cache.get(task, labels, n_envs)
    else:
        envs = [make_eval_env(task, labels, **env_kwargs) for _ in range(n_envs)]
    records: list[EpisodeRecord] = []
    pending = deque(seeds)
    obs = np.zeros((n_envs, task.obs_dim), dtype=np.float32)
    state: list[dict[str, Any] | None] = [None] * n_envs

    def start(i: int) -> None:
        seed = pending.popleft()
        obs[i], _ = envs[i].reset(seed=seed)
        session.reset(i, obs[i].copy())
        state[i] = {"seed": seed, "length": 0, "return": 0.0}

    for i in range(n_envs):
        if pending:
            start(i)
    while any(s is not None for s in state):
        active = [i for i, s in enumerate(state) if s is not None]
        actions = session.act(obs, active)
        for row, i in enumerate(active):
            action = actions[row] if labels else task.check_action(actions[row])
            obs[i], reward, terminated, truncated, info = envs[i].step(action)
            session.observe(i, info)
            record = state[i]
            assert record is not None
            record["length"] += 1
            record["return"] += float(reward)
            if terminated or truncated:
                records.append(
                    EpisodeRecord(
                        record["seed"], bool(info["success"]), record["length"], record["return"]
                    )
                )
                state[i] = None
                if pending:
                    start(i)
    if not kept:
        for env in envs:
            env.close()
    return sorted(records, key=lambda r: r.seed)


_WORKER_ENVS = EnvCache()
"""A pool worker's envs, kept for the pool's later evaluations (the process ends with it)."""


def _init_worker() -> None:
    torch.set_num_threads(1)


def _worker_rollouts(
    learner_bytes: bytes,
    seeds: list[int],
    n_envs: int,
    labels: bool | None,
    env_kwargs: dict[str, Any],
) -> list[EpisodeRecord]:
    learner = pickle.loads(learner_bytes)
    return rollouts(learner, seeds, n_envs, labels, cache=_WORKER_ENVS, **env_kwargs)


class RolloutPool:
    """``workers`` processes (spawned, one torch thread each) that roll out shares of an
    evaluation's seeds; started at the first use and kept for the next evaluations (a run's
    evaluations share one pool), each with its envs kept between evaluations (:class:`EnvCache`;
    with one worker, in this process). Use as a context manager, or call :meth:`close`."""

    def __init__(self, workers: int) -> None:
        if workers < 1:
            raise ValueError(f"evaluation workers must be at least 1, got {workers}")
        self.workers = workers
        self._executor: Executor | None = None
        self._envs = EnvCache()

    def map(
        self,
        learner: Any,
        seeds: Sequence[int],
        n_envs: int,
        labels: bool | None,
        env_kwargs: dict[str, Any],
    ) -> list[EpisodeRecord]:
        """The records of ``seeds`` (sorted by seed), dealt round-robin to the workers."""
        shares = [list(seeds[k :: self.workers]) for k in range(self.workers)]
        shares = [share for share in shares if share]
        if len(shares) <= 1:
            return rollouts(learner, seeds, n_envs, labels, cache=self._envs, **env_kwargs)
        if self._executor is None:
            context = multiprocessing.get_context("spawn")  # no forked torch / PyBullet state
            self._executor = ProcessPoolExecutor(
                self.workers, mp_context=context, initializer=_init_worker
            )
        payload = pickle.dumps(learner)
        per_worker = max(1, -(-n_envs // len(shares)))  # the same envs in all, as one process
        futures = [
            self._executor.submit(_worker_rollouts, payload, s, per_worker, labels, env_kwargs)
            for s in shares
        ]
        records = [r for future in futures for r in future.result()]
        return sorted(records, key=lambda r: r.seed)

    def close(self) -> None:
        self._envs.close()
        if self._executor is not None:
            self._executor.shutdown()
            self._executor = None

    def __enter__(self) -> RolloutPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def evaluate(
    learner: Any,
    episodes: int = 50,
    n_envs: int = 10,
    seed_offset: int = EVAL_SEED_OFFSET,
    workers: int | RolloutPool = 1,
    labels: bool | None = None,
    **env_kwargs: Any,
) -> list[EpisodeRecord]:
    """Roll out ``learner`` for ``episodes`` seeded episodes; one record per episode.

    Args:
        n_envs: envs stepped in lockstep (in all, shared among the workers).
        workers: processes to spread the episodes over (1: this one), or a
            :class:`RolloutPool` kept across evaluations.
        labels: roll out on labelled envs (None: only if the session reads labels).
    """
    seeds = [seed_offset + i for i in range(episodes)]
    if isinstance(workers, RolloutPool):
        return workers.map(learner, seeds, n_envs, labels, env_kwargs)
    if workers < 1:
        raise ValueError(f"evaluation workers must be at least 1, got {workers}")
    if workers == 1:
        return rollouts(learner, seeds, n_envs, labels, **env_kwargs)
    with RolloutPool(workers) as pool:
        return pool.map(learner, seeds, n_envs, labels, env_kwargs)


def success_rate(records: list[EpisodeRecord]) -> float:
    """Share of successful episodes (NaN for none)."""
    return float(np.mean([r.success for r in records])) if records else float("nan")


def make_evaluator(episodes: int = 50, n_envs: int = 10, workers: int | RolloutPool = 1) -> Any:
    """An ``evaluator(learner) -> {"success": ...}`` for :meth:`Learner.fit`; in this process
    (``workers`` 1) it keeps its envs from one call to the next (:class:`EnvCache`)."""
    if workers == 1:
        workers = RolloutPool(1)  # never starts a process: only its env cache is used

    def evaluator(learner: Any) -> dict[str, float]:
        records = evaluate(learner, episodes=episodes, n_envs=n_envs, workers=workers)
        return {
            "success": success_rate(records),
            "length": float(np.mean([r.length for r in records])),
        }

    return evaluator
