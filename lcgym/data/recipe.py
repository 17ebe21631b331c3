"""Dataset recipes: the expert and general datasets of a task as a data file.

A recipe (``lcgym/data/recipes/<task>.toml``) names the number of expert episodes (D_E) and a
mixture of suboptimal behaviours, each collected until it contributes at least ``steps``
transitions. The general dataset is D_G = D_E ∪ mixture, so D_E ⊂ D_G as in the paper.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from lcgym.core.task import get_task
from lcgym.data.behaviours import Behaviour

EXPERT = Behaviour("expert", "expert")


@dataclass(frozen=True)
class MixtureEntry:
    """One suboptimal behaviour of the general dataset and its step budget."""

    behaviour: Behaviour
    steps: int


@dataclass(frozen=True)
class Recipe:
    """How to build a task's expert and general datasets.

    Attributes:
        task: task name.
        seed: base seed; episode ``i`` of the build uses env seed ``seed * 1_000_000 + i``.
        expert_episodes: size of D_E in episodes.
        mixture: the suboptimal part of D_G.
        description: free text stored in the dataset metadata.
        expert_successes_only: D_E keeps only the expert's successful episodes, collected
            until ``expert_episodes`` of them exist (failed attempts are dropped; their seeds
            are used up). For experts that fail often on lcgym's simulator (PegInsert).
    """

    task: str
    seed: int
    expert_episodes: int
    mixture: tuple[MixtureEntry, ...]
    description: str = ""
    expert_successes_only: bool = False

    @property
    def behaviours(self) -> tuple[Behaviour, ...]:
        """Behaviour table; the index is the ``behaviour`` id stored with every step."""
        return (EXPERT, *(entry.behaviour for entry in self.mixture))

    def scaled(self, factor: float) -> Recipe:
        """A smaller (or larger) recipe with the same mixture proportions."""
        if not math.isfinite(factor) or factor <= 0:
            raise ValueError(f"scale must be a positive finite number, got {factor}")
        mixture = tuple(
            replace(entry, steps=max(1, math.ceil(entry.steps * factor))) for entry in self.mixture
        )
        episodes = max(1, math.ceil(self.expert_episodes * factor))
        return replace(self, expert_episodes=episodes, mixture=mixture)

    def with_seed(self, seed: int) -> Recipe:
        return replace(self, seed=int(seed))

    def to_dict(self) -> dict[str, Any]:
        return {
            "task": self.task,
            "seed": self.seed,
            "expert_episodes": self.expert_episodes,
            "description": self.description,
            **({"expert_successes_only": True} if self.expert_successes_only else {}),
            "mixture": [
                {
                    "name": e.behaviour.name,
                    "kind": e.behaviour.kind,
                    "noise": e.behaviour.noise,
                    "epsilon": e.behaviour.epsilon,
                    "steps": e.steps,
                }
                for e in self.mixture
            ],
        }


def _parse(data: dict[str, Any], source: str) -> Recipe:
    try:
        task = get_task(data["task"]).name
        mixture = tuple(
            MixtureEntry(
                Behaviour(
                    name=entry["name"],
                    kind=entry["kind"],
                    noise=float(entry.get("noise", 0.0)),
                    epsilon=float(entry.get("epsilon", 0.0)),
                ),
                steps=int(entry["steps"]),
            )
            for entry in data.get("mixture", [])
        )
        recipe = Recipe(
            task=task,
            seed=int(data.get("seed", 0)),
            expert_episodes=int(data["expert_episodes"]),
            mixture=mixture,
            description=str(data.get("description", "")),
            expert_successes_only=bool(data.get("expert_successes_only", False)),
        )
    except KeyError as err:
        raise ValueError(f"recipe {source}: missing field {err}") from err
    names = [b.name for b in recipe.behaviours]
    if len(set(names)) != len(names):
        raise ValueError(f"recipe {source}: behaviour names must be unique, got {names}")
    if recipe.expert_episodes < 1 or any(e.steps < 1 for e in recipe.mixture):
        raise ValueError(f"recipe {source}: episode and step counts must be positive")
    return recipe


def load_recipe(task_or_path: str | Path) -> Recipe:
    """The packaged recipe of a task (``"boxclose"``) or a recipe TOML file."""
    path = Path(task_or_path)
    if path.suffix == ".toml":
        if not path.exists():
            raise FileNotFoundError(f"recipe file not found: {path}")
        return _parse(tomllib.loads(path.read_text()), str(path))
    task = get_task(str(task_or_path))
    resource = task.recipe_file
    if not resource.is_file():
        raise FileNotFoundError(f"task {task.name!r} has no packaged dataset recipe")
    return _parse(tomllib.loads(resource.read_text()), f"{task.name}.toml")


def tiny_recipe(
    task: str = "boxclose",
    seed: int = 7,
    expert_episodes: int = 6,
    noisy_steps: int = 120,
    random_steps: int = 60,
) -> Recipe:
    """A recipe built in seconds: a few expert episodes, noisy-0.05 and random steps (the tests'
    datasets and quick checks such as ``studies/numerics.py``)."""
    return Recipe(
        task=task,
        seed=seed,
        expert_episodes=expert_episodes,
        mixture=(
            MixtureEntry(Behaviour("noisy-0.05", "noisy", noise=0.05), steps=noisy_steps),
            MixtureEntry(Behaviour("random", "random"), steps=random_steps),
        ),
        description="tiny recipe",
    )
