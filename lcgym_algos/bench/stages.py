"""Where a policy fails, per <T> stage (``studies/policy_stages.py`` prints it).

For a learner's episodes on the labelled env: the share of episodes whose labels reached each
stage, the steps spent in it, ‖a − π_E(s)‖ of its actions there (RMS) and their good-<A> share;
beside, the same facts of a dataset (its stage mix). A stage is the <T> code of a step's label,
which the label generator computes from s_{t+1} (label-rules §1.1); a stage counts as reached by
an episode when one of its steps is labelled with it or a later one.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from lcgym.core.task import Task
from lcgym.data.collection import EVAL_SEED_OFFSET
from lcgym.data.episodes import Episode


def stage_facts(
    stages: np.ndarray, gaps: np.ndarray, good: np.ndarray, n_stages: int
) -> list[dict[str, Any]]:
    """Per stage k: its steps, the RMS of ‖gap‖ and the good-<A> share of the steps labelled k
    (``stages`` (T,), ``gaps`` (T, A), ``good`` (T,) bool; None where a stage has no step)."""
    rows = []
    for k in range(n_stages):
        mask = stages == k
        count = int(mask.sum())
        rows.append(
            {
                "steps": count,
                "rms_gap": float(np.sqrt((gaps[mask] ** 2).sum(1).mean())) if count else None,
                "good_share": float(good[mask].mean()) if count else None,
            }
        )
    return rows


def _good_class(task: Task) -> int:
    return task.schema.heads[1].classes.index("good")


def data_stages(task: Task, episodes: Sequence[Episode]) -> dict[str, Any]:
    """A labelled dataset's stage mix, its actions' gaps to π_E and good-<A> share per stage."""
    codes = np.concatenate([e.codes for e in episodes])
    actions = np.concatenate([e.actions for e in episodes]).astype(np.float64)
    expert = np.concatenate([np.asarray(e.infos["expert_action"])[:-1] for e in episodes])
    rows = stage_facts(
        codes[:, 0], actions - expert, codes[:, 1] == _good_class(task), len(task.schema.stages)
    )
    return {"episodes": len(episodes), "steps": len(actions), "stages": rows}


def labelled_steps(
    task: Task, learner: Any, episodes: int, seed_offset: int = EVAL_SEED_OFFSET
) -> Iterator[tuple[int, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]]:
    """``learner``'s episodes on one labelled env (seeds ``seed_offset + i``), step by step:
    (episode index, s_t, a_t, π_E(s_t), the step's info)."""
    from lcgym_algos.evaluation import make_eval_env

    env = make_eval_env(task, labels=True)
    session = learner.session(1)
    try:
        for i in range(episodes):
            obs, info = env.reset(seed=seed_offset + i)
            session.reset(0, obs.copy())
            done = False
            while not done:
                expert = np.asarray(info["expert_action"], dtype=np.float64)
                action = session.act(obs[None].astype(np.float32), [0])[0]
                before = obs
                obs, _, terminated, truncated, info = env.step(action)
                session.observe(0, info)
                done = terminated or truncated
                yield i, before, action, expert, info
    finally:
        env.close()


def rollout_stages(
    task: Task, learner: Any, episodes: int, seed_offset: int = EVAL_SEED_OFFSET
) -> dict[str, Any]:
    """``learner``'s episodes (:func:`labelled_steps`): success, mean length, and per stage
    the :func:`stage_facts`, the share of episodes reaching it and the mean steps per episode
    spent in it."""
    stages, gaps, good = [], [], []
    reached, wins, lengths = np.full(episodes, -1), np.zeros(episodes), np.zeros(episodes)
    for i, _, action, expert, info in labelled_steps(task, learner, episodes, seed_offset):
        stages.append(int(info["critique_codes"][0]))
        good.append(int(info["critique_codes"][1]) == _good_class(task))
        gaps.append(np.asarray(action, dtype=np.float64) - expert)
        reached[i] = max(reached[i], stages[-1])
        wins[i], lengths[i] = bool(info["success"]), lengths[i] + 1
    rows = stage_facts(np.array(stages), np.array(gaps), np.array(good), len(task.schema.stages))
    for k, row in enumerate(rows):
        row["episodes_reaching"] = float((reached >= k).mean())
        row["mean_steps_per_episode"] = row["steps"] / episodes
    return {
        "episodes": episodes,
        "success": float(np.mean(wins)),
        "mean_length": float(np.mean(lengths)),
        "stages": rows,
    }


def stage_table(task: Task, data: dict[str, Any], policy: dict[str, Any]) -> str:
    """Markdown, one row per stage: the data's facts (:func:`data_stages`) beside the
    policy's (:func:`rollout_stages`)."""

    def cell(x: float | None, pct: bool = False) -> str:
        return "–" if x is None else (f"{100 * x:.1f}%" if pct else f"{x:.3f}")

    lines = [
        "| stage | data: share of steps | data: RMS gap | data: good <A> | policy: episodes "
        "reaching | policy: steps / episode | policy: RMS gap | policy: good <A> |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    total = max(1, data["steps"])
    for stage, d, p in zip(task.schema.stages, data["stages"], policy["stages"], strict=True):
        lines.append(
            f"| {stage.name} | {100 * d['steps'] / total:.1f}% | {cell(d['rms_gap'])} | "
            f"{cell(d['good_share'], True)} | {cell(p['episodes_reaching'], True)} | "
            f"{p['mean_steps_per_episode']:.1f} | {cell(p['rms_gap'])} | "
            f"{cell(p['good_share'], True)} |"
        )
    return "\n".join(lines)
