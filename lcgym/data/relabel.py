"""Re-run the label generator on stored episodes (no simulation).

A transition's label depends only on (s_t, a_t, s_{t+1}), π_E(s_t) (stored in the infos) and
the episode's language generator, so relabelling with the same style reproduces a dataset's
labels exactly, and another style (components, verbose) gives the ablation labels of the same
data.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from lcgym.core.task import get_task
from lcgym.core.templates import Style
from lcgym.core.wrapper import language_rng
from lcgym.data.episodes import INFO_FIELDS, Episode


def relabel_episode(task: str, episode: Episode, style: Style | None = None) -> list[str]:
    """Label texts of one episode's transitions (length T)."""
    spec = get_task(task)
    labeler = spec.make_labeler()
    rng = language_rng(episode.seed)
    style = style or Style()
    infos = episode.infos
    extra = [k for k in infos if k not in INFO_FIELDS]

    def info_at(t: int) -> dict:
        return {"success": bool(infos["success"][t]), **{k: np.asarray(infos[k][t]) for k in extra}}

    labeler.reset(episode.observations[0], info_at(0))
    texts = []
    for t in range(episode.steps):
        critique = labeler.label(
            episode.observations[t],
            np.asarray(episode.actions[t], dtype=np.float64),
            episode.observations[t + 1],
            info_at(t + 1),
            np.asarray(infos["expert_action"][t]),
            np.asarray(infos["expert_action"][t + 1]),
        )
        texts.append(critique.with_text(rng, style).text)
    return texts


def relabel(task: str, episodes: Iterable[Episode], style: Style | None = None) -> list[list[str]]:
    """Label texts of every episode."""
    return [relabel_episode(task, episode, style) for episode in episodes]
