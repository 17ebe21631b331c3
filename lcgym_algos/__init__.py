"""lcgym_algos: offline learners (BC, DP and the language-critique variants) on lcgym datasets.

from lcgym_algos import load_task_data, make_learner
expert, general = load_task_data("boxclose", "expert"), load_task_data("boxclose", "general")
learner = make_learner("lc-bc", task="boxclose", steps=500)
learner.fit(expert, general)
"""

import lcgym_algos.learners  # noqa: F401  (registers the built-in learners)
from lcgym_algos.api import load_learner, make_learner
from lcgym_algos.base import GradientLearner, Learner
from lcgym_algos.config import (
    CritiqueConfig,
    LearnerConfig,
    RunSettings,
    flatten,
    format_config,
    make_config,
    resolve_config,
)
from lcgym_algos.data import Normalizer, TransitionData, load_task_data
from lcgym_algos.evaluation import EpisodeRecord, evaluate, make_evaluator, success_rate
from lcgym_algos.registry import (
    UnknownLearnerError,
    available_learners,
    display_order,
    learner_spec,
    learner_specs,
    register_learner,
)
from lcgym_algos.train_log import TrainLogger

__all__ = [
    "CritiqueConfig",
    "EpisodeRecord",
    "GradientLearner",
    "Learner",
    "LearnerConfig",
    "Normalizer",
    "RunSettings",
    "TrainLogger",
    "TransitionData",
    "UnknownLearnerError",
    "available_learners",
    "display_order",
    "evaluate",
    "flatten",
    "format_config",
    "learner_spec",
    "learner_specs",
    "load_learner",
    "load_task_data",
    "make_config",
    "make_evaluator",
    "make_learner",
    "register_learner",
    "resolve_config",
    "success_rate",
]
