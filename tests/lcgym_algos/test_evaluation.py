"""Evaluation rollouts: label-free envs, processes, the same records either way."""

from typing import ClassVar

import numpy as np
import pytest

from lcgym.core.task import get_task
from lcgym.data.collection import EVAL_SEED_OFFSET
from lcgym_algos.evaluation import (
    Recording,
    RolloutPool,
    StatelessSession,
    evaluate,
    make_eval_env,
    make_evaluator,
    success_rate,
)


class GoalSeeker:
    """A deterministic Maze policy (towards the goal, scaled by a gain): episodes of different
    lengths, some reaching the goal, some stuck at a wall."""

    def __init__(self, gain: float = 3.0, session: type = StatelessSession) -> None:
        self.task = get_task("maze")
        self.gain = gain
        self.session_type = session

    def session(self, n_envs: int) -> StatelessSession:
        return self.session_type(self, n_envs)

    def predict(self, obs: np.ndarray) -> np.ndarray:
        return np.clip(self.gain * (obs[:, 4:6] - obs[:, 0:2]), -1.0, 1.0).astype(np.float32)


class LabelReader(StatelessSession):
    """A session that reads the label wrapper's info (as DT's, for its returns to go)."""

    seen: ClassVar[list[float]] = []

    def observe(self, env_index: int, info: dict) -> None:
        self.seen.append(float(info["critique_reward"]))


def steps_of(env, actions, seed):
    obs, _ = env.reset(seed=seed)
    rows = [obs]
    ends = []
    for action in actions:
        obs, reward, terminated, truncated, _ = env.step(action)
        rows.append(obs)
        ends.append((float(reward), terminated, truncated))
        if terminated or truncated:
            break
    return np.stack(rows), ends


@pytest.mark.parametrize("name", ["maze", "parking", "boxclose", "blockpush"])
def test_label_free_envs_step_exactly_as_the_labelled_ones(name):
    """The same actions give bit-identical observations, rewards and ends (BlockPush: the
    oracle's actions taken on the labelled env, then far random targets; Maze: random actions
    up to its horizon, so the truncation is checked too; the others: 30 random actions)."""
    if name == "blockpush":
        pytest.importorskip("pybullet")
    task = get_task(name)
    labelled, free = make_eval_env(task, True), make_eval_env(task, False)
    rng = np.random.default_rng(0)
    low, high = np.array(task.action_low), np.array(task.action_high)
    if name == "blockpush":
        _, info = labelled.reset(seed=EVAL_SEED_OFFSET)
        actions = []
        for _ in range(25):
            actions.append(info["expert_action"])
            *_, info = labelled.step(actions[-1])
        actions += [rng.uniform(low, high) for _ in range(3)]
    else:
        count = task.horizon + 5 if name == "maze" else 30
        actions = [rng.uniform(low, high) for _ in range(count)]
    reference, reference_ends = steps_of(labelled, actions, EVAL_SEED_OFFSET)
    observed, ends = steps_of(free, actions, EVAL_SEED_OFFSET)
    np.testing.assert_array_equal(observed, reference)
    assert ends == reference_ends
    if name == "maze":
        assert len(ends) == task.horizon and ends[-1][2]  # truncated at the horizon
    labelled.close()
    free.close()


def test_records_are_the_same_on_labelled_envs_without_labels_and_over_processes():
    learner = GoalSeeker()
    reference = evaluate(learner, episodes=6, n_envs=3, labels=True)
    assert len({r.length for r in reference}) > 1  # episodes that differ: a real check
    assert evaluate(learner, episodes=6, n_envs=3) == reference
    with RolloutPool(2) as pool:
        assert evaluate(learner, episodes=6, n_envs=3, workers=pool) == reference
        assert evaluate(learner, episodes=3, n_envs=3, workers=pool) == reference[:3]
    assert [r.seed for r in reference] == [EVAL_SEED_OFFSET + i for i in range(6)]
    short = evaluate(learner, episodes=2, labels=True, max_episode_steps=7)
    assert evaluate(learner, episodes=2, max_episode_steps=7) == short
    assert max(r.length for r in short) <= 7


class LinearPolicy:
    """A deterministic policy of any task: a fixed random linear map of the observation,
    squashed into the action box; it keeps every observation batch it is asked about."""

    def __init__(self, name: str, seed: int) -> None:
        self.task = get_task(name)
        rng = np.random.default_rng(seed)
        self.weights = rng.normal(size=(self.task.obs_dim, self.task.act_dim))
        self.low, self.high = np.array(self.task.action_low), np.array(self.task.action_high)
        self.seen: list[np.ndarray] = []

    def session(self, n_envs: int) -> StatelessSession:
        return StatelessSession(self, n_envs)

    def predict(self, obs: np.ndarray) -> np.ndarray:
        self.seen.append(obs.copy())
        unit = (np.tanh(obs @ self.weights) + 1.0) / 2.0
        return (self.low + unit * (self.high - self.low)).astype(np.float32)


def count_env_builds(monkeypatch) -> list[bool]:
    """The ``labels`` flag of every env the evaluation module makes from now on."""
    import lcgym_algos.evaluation as evaluation

    made: list[bool] = []
    make = evaluation.make_eval_env
    monkeypatch.setattr(
        evaluation, "make_eval_env", lambda task, labels: made.append(labels) or make(task, labels)
    )
    return made


@pytest.mark.parametrize("name", ["maze", "parking", "boxclose"])
def test_a_pool_keeps_its_envs_and_the_records_stay_those_of_fresh_envs(name, monkeypatch):
    """Evaluations of two policies (a, b, a; base and labelled envs) on the envs a pool keeps
    give the records and the very observations of the same evaluations on fresh envs, and the
    pool made its envs once."""

    def run(workers=1):
        policies = [LinearPolicy(name, 0), LinearPolicy(name, 1)]
        records = [
            evaluate(p, episodes=4, n_envs=2, labels=labels, workers=workers)
            for p in (policies[0], policies[1], policies[0])
            for labels in (False, True)
        ]
        return records, np.concatenate([np.concatenate(p.seen) for p in policies])

    fresh, fresh_seen = run()
    made = count_env_builds(monkeypatch)
    with RolloutPool(1) as pool:
        kept, kept_seen = run(pool)
    assert kept == fresh
    np.testing.assert_array_equal(kept_seen, fresh_seen)
    assert sorted(made) == [False, False, True, True]


def test_an_evaluator_keeps_its_envs_from_one_call_to_the_next(monkeypatch):
    learner = GoalSeeker()
    reference = evaluate(learner, episodes=4, n_envs=2)
    made = count_env_builds(monkeypatch)
    evaluator = make_evaluator(episodes=4, n_envs=2)
    first, second = evaluator(learner), evaluator(learner)
    assert (
        first
        == second
        == {
            "success": success_rate(reference),
            "length": float(np.mean([r.length for r in reference])),
        }
    )
    assert made == [False, False]


def test_a_recording_keeps_each_episodes_steps_and_changes_no_record():
    learner = GoalSeeker()
    reference = evaluate(learner, episodes=5, n_envs=2)
    recording = Recording(GoalSeeker())
    assert evaluate(recording, episodes=5, n_envs=2) == reference
    assert [len(recording.steps[k]) for k in range(5)] == [r.length for r in reference]
    first_obs, first_action = recording.steps[0][0]
    np.testing.assert_array_equal(first_action, learner.predict(first_obs[None])[0])
    assert not recording.session(1).needs_labels
    assert Recording(GoalSeeker(session=LabelReader)).session(1).needs_labels


def test_a_session_that_reads_step_infos_gets_labelled_envs():
    LabelReader.seen = []
    evaluate(GoalSeeker(session=LabelReader), episodes=1)
    assert LabelReader.seen  # it read critique_reward at every step
    assert not StatelessSession(GoalSeeker(), 1).needs_labels
    assert LabelReader(GoalSeeker(), 1).needs_labels


def test_bad_worker_counts_are_refused():
    with pytest.raises(ValueError, match="workers must be at least 1, got 0"):
        evaluate(GoalSeeker(), episodes=1, workers=0)
    with pytest.raises(ValueError, match="workers must be at least 1, got -1"):
        RolloutPool(-1)
