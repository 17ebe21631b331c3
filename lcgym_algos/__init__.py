"""lcgym_algos: offline learners (BC, DP and the language-critique variants) on lcgym datasets.

from lcgym_algos import load_task_data, make_learner
expert, general = load_task_data("boxclose", "expert"), load_task_data("boxclose", "general")
learner = make_learner("lc-bc", task="boxclose", steps=500)
learner.fit(expert, general)

The extension API is public too: a learner is a config (``LearnerConfig`` with field rules
``positive`` / ``fraction`` / ``one_of``; ``CritiqueConfig`` for an LC learner) plus a ``Learner``
that owns its update from ``Batches`` (multi-stage: ``PolicyStage`` from ``policy_plan``),
registered with ``register_learner``; a critic is a ``CriticConfig`` plus a ``Critic``,
registered with ``register_critic``. The built-in configs and learners are here to subclass
or to reuse with a new critic (``LCBCConfig(critic=MyCriticConfig())``).
"""

import lcgym_algos.learners  # noqa: F401  (registers the built-in learners)
from lcgym_algos.api import load_learner, make_learner
from lcgym_algos.base import GradientLearner, Learner
from lcgym_algos.bc import BCConfig, BCLearner, LCBCConfig
from lcgym_algos.config import (
    CritiqueConfig,
    LearnerConfig,
    RunSettings,
    flatten,
    format_config,
    make_config,
    resolve_config,
)
from lcgym_algos.cql import CQLConfig
from lcgym_algos.critics import (
    CaptionerConfig,
    ClassifierConfig,
    Critic,
    CriticConfig,
    CriticSpec,
    RewardConfig,
    UnknownCriticError,
    critic_kinds,
    critic_spec,
    learners_using,
    load_critic,
    make_critic,
    register_critic,
    save_critic,
)
from lcgym_algos.data import Normalizer, TransitionData, load_task_data
from lcgym_algos.demodice import DemoDICEConfig
from lcgym_algos.dp import DPConfig, DPLearner, LCDPConfig
from lcgym_algos.dt import DTConfig
from lcgym_algos.dwbc import DWBCConfig
from lcgym_algos.edp import EDPConfig
from lcgym_algos.evaluation import EpisodeRecord, evaluate, make_evaluator, success_rate
from lcgym_algos.fields import fraction, one_of, positive
from lcgym_algos.ilid import ILIDConfig
from lcgym_algos.loop import Batches, PolicyStage
from lcgym_algos.lpb import LPBConfig
from lcgym_algos.registry import (
    LearnerSpec,
    UnknownLearnerError,
    available_learners,
    display_order,
    learner_spec,
    learner_specs,
    register_learner,
)
from lcgym_algos.td3bc import TD3PlusBCConfig
from lcgym_algos.train_log import TrainLogger

__all__ = [
    "BCConfig",
    "BCLearner",
    "Batches",
    "CQLConfig",
    "CaptionerConfig",
    "ClassifierConfig",
    "Critic",
    "CriticConfig",
    "CriticSpec",
    "CritiqueConfig",
    "DPConfig",
    "DPLearner",
    "DTConfig",
    "DWBCConfig",
    "DemoDICEConfig",
    "EDPConfig",
    "EpisodeRecord",
    "GradientLearner",
    "ILIDConfig",
    "LCBCConfig",
    "LCDPConfig",
    "LPBConfig",
    "Learner",
    "LearnerConfig",
    "LearnerSpec",
    "Normalizer",
    "PolicyStage",
    "RewardConfig",
    "RunSettings",
    "TD3PlusBCConfig",
    "TrainLogger",
    "TransitionData",
    "UnknownCriticError",
    "UnknownLearnerError",
    "available_learners",
    "critic_kinds",
    "critic_spec",
    "display_order",
    "evaluate",
    "flatten",
    "format_config",
    "fraction",
    "learner_spec",
    "learner_specs",
    "learners_using",
    "load_critic",
    "load_learner",
    "load_task_data",
    "make_config",
    "make_critic",
    "make_evaluator",
    "make_learner",
    "one_of",
    "positive",
    "register_critic",
    "register_learner",
    "resolve_config",
    "save_critic",
    "success_rate",
]
