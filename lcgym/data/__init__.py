"""Behaviours, collection to Minari, dataset recipes, cards, loading helpers and derived
datasets (relabelled, pseudo-expert partitions)."""

from lcgym.data.behaviours import Behaviour
from lcgym.data.card import LabelStats, render_card
from lcgym.data.collection import (
    EVAL_SEED_OFFSET,
    build,
    collect,
    collect_episode,
    datasets_root,
    use_datasets_root,
    write_datasets,
)
from lcgym.data.episodes import (
    INFO_FIELDS,
    Episode,
    MissingLabelsError,
    load_episodes,
    to_arrays,
)
from lcgym.data.pseudo_expert import (
    PartitionStats,
    behaviour_composition,
    positive_runs,
    pseudo_expert_dataset,
    pseudo_expert_id,
    pseudo_expert_partition,
)
from lcgym.data.recipe import MixtureEntry, Recipe, load_recipe, tiny_recipe
from lcgym.data.relabel import relabel_dataset

__all__ = [
    "EVAL_SEED_OFFSET",
    "INFO_FIELDS",
    "Behaviour",
    "Episode",
    "LabelStats",
    "MissingLabelsError",
    "MixtureEntry",
    "PartitionStats",
    "Recipe",
    "behaviour_composition",
    "build",
    "collect",
    "collect_episode",
    "datasets_root",
    "load_episodes",
    "load_recipe",
    "positive_runs",
    "pseudo_expert_dataset",
    "pseudo_expert_id",
    "pseudo_expert_partition",
    "relabel_dataset",
    "render_card",
    "tiny_recipe",
    "to_arrays",
    "use_datasets_root",
    "write_datasets",
]
