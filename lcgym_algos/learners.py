"""Built-in learners by name: {BC, DP} × {none, captioner, reward, classifier}.

Defaults are the paper's (Tables "Model architectures" and "Hyperparameters"); per-task
values live in ``lcgym_algos/configs/<task>.toml`` and are applied by ``make_config``.
"""

from __future__ import annotations

from collections.abc import Callable

from lcgym_algos.base import LearnerConfig, register_learner
from lcgym_algos.bc import BCConfig, BCLearner
from lcgym_algos.critics import CaptionerConfig, ClassifierConfig, RewardConfig
from lcgym_algos.dp import DPConfig, DPLearner


def _bc(
    critic: Callable[[], object] | None = None, **fields: object
) -> Callable[[], LearnerConfig]:
    return lambda: BCConfig(critic=critic() if critic else None, **fields)


def _dp(
    critic: Callable[[], object] | None = None, **fields: object
) -> Callable[[], LearnerConfig]:
    return lambda: DPConfig(critic=critic() if critic else None, **fields)


register_learner("bc", BCLearner, _bc())
register_learner(
    "lc-bc", BCLearner, _bc(CaptionerConfig, lc_weight=1e-2, batch_size=16, grad_accum=8)
)
register_learner(
    "lc-bc-reward",
    BCLearner,
    _bc(lambda: RewardConfig(hidden=(256, 256, 256), epochs=1001), lc_weight=1e-3),
)
register_learner(
    "lc-bc-classifier",
    BCLearner,
    _bc(lambda: ClassifierConfig(hidden=(256, 256), epochs=1000), lc_weight=1e-4),
)
register_learner("dp", DPLearner, _dp())
register_learner(
    "lc-dp", DPLearner, _dp(CaptionerConfig, lc_weight=1e-3, batch_size=16, grad_accum=16)
)
register_learner(
    "lc-dp-reward",
    DPLearner,
    _dp(lambda: RewardConfig(hidden=(128, 128), lr=1e-5, epochs=500), lc_weight=1e-2),
)
register_learner(
    "lc-dp-classifier",
    DPLearner,
    _dp(lambda: ClassifierConfig(hidden=(256, 256), epochs=1000), lc_weight=1e-4),
)
