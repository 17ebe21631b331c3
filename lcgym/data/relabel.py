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
from lcgym.data.episodes import Episode


def relabel_episode(task: str, episode: Episode, style: Style | None = None) -> list[str]:
    """Label texts of one episode's transitions (length T)."""
    spec = get_task(task)
    labeler = spec.make_labeler()
    rng = language_rng(episode.seed)
    style = style or Style()
    infos = episode.infos
    labeler.reset(episode.observations[0], {"success": bool(infos["success"][0])})
    texts = []
    for t in range(episode.steps):
        critique = labeler.label(
            episode.observations[t],
            np.asarray(episode.actions[t], dtype=np.float64),
            episode.observations[t + 1],
            {"success": bool(infos["success"][t + 1])},
            np.asarray(infos["expert_action"][t]),
        )
        texts.append(critique.with_text(rng, style).text)
    return texts


def relabel(task: str, episodes: Iterable[Episode], style: Style | None = None) -> list[list[str]]:
    """Label texts of every episode."""
    return [relabel_episode(task, episode, style) for episode in episodes]
