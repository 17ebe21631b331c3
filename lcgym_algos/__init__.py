"""lcgym_algos: offline learners (BC, DP and the language-critique variants) on lcgym datasets.

from lcgym_algos import load_task_data, make_learner
expert, general = load_task_data("boxclose", "expert"), load_task_data("boxclose", "general")
learner = make_learner("lc-bc", task="boxclose", steps=500)
learner.fit(expert, general)
"""

from lcgym_algos.base import (
    Learner,
    LearnerConfig,
    TrainLogger,
    UnknownLearnerError,
    available_learners,
    load_learner,
    make_config,
    make_learner,
    register_learner,
)
from lcgym_algos.data import Normalizer, TransitionData, load_task_data
from lcgym_algos.evaluation import EpisodeRecord, evaluate, make_evaluator, success_rate

__all__ = [
    "EpisodeRecord",
    "Learner",
    "LearnerConfig",
    "Normalizer",
    "TrainLogger",
    "TransitionData",
    "UnknownLearnerError",
    "available_learners",
    "evaluate",
    "load_learner",
    "load_task_data",
    "make_config",
    "make_evaluator",
    "make_learner",
    "register_learner",
    "success_rate",
]
