"""Built-in learners by name: {BC, DP} × {none, captioner, reward, classifier}.

Presets hold only what the task files (``lcgym_algos/configs/<task>.toml``, applied by
``make_config`` for every task) do not set: the paper's LC-BC / LC-DP batch of 16 × 8 / 16 × 16
and the critic kind. ``tiny`` is a config that trains in a test in seconds.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from lcgym_algos.bc import BCConfig, BCLearner
from lcgym_algos.config import LearnerConfig
from lcgym_algos.critics import CaptionerConfig, ClassifierConfig, RewardConfig
from lcgym_algos.dp import DPConfig, DPLearner
from lcgym_algos.registry import register_learner

TINY_CAPTIONER = {
    "critic.backbone": "tiny",
    "critic.tiny_hidden": 32,
    "critic.tiny_layers": 1,
    "critic.tiny_heads": 2,
    "critic.tiny_vocab": 300,
    "critic.projector_hidden": (32,),
    "critic.projector_steps": 5,
    "critic.steps": 5,
    "critic.batch_size": 32,
    "critic.projector_batch_size": 32,
    "critic.projector_grad_accum": 1,
}
TINY_BC = {"hidden": (32, 32)}
TINY_DP = {
    "dims": (16, 32),
    "pred_horizon": 2,
    "diffusion_steps": 20,
    "sample_steps": 4,
    "lr": 3e-3,
    "batch_size": 64,
}
TINY_MLP_CRITIC = {"critic.hidden": (32, 32), "critic.steps": 30}


def _preset(
    cls: type[LearnerConfig], critic: type | None = None, **fields: Any
) -> Callable[[], LearnerConfig]:
    return lambda: cls(critic=critic() if critic else None, **fields)


def _register(
    name: str,
    learner_cls: type,
    config_cls: type[LearnerConfig],
    critic: type | None,
    order: int,
    tiny: dict[str, Any],
    **fields: Any,
) -> None:
    family = "BC" if learner_cls is BCLearner else "DP"
    register_learner(
        name,
        learner_cls,
        _preset(config_cls, critic, **fields),
        family=family,
        order=order,
        tiny=tiny,
    )


# display order within a family: plain, reward, classifier, captioner (the paper's table)
_register("bc", BCLearner, BCConfig, None, 0, TINY_BC)
_register("lc-bc-reward", BCLearner, BCConfig, RewardConfig, 1, {**TINY_BC, **TINY_MLP_CRITIC})
_register(
    "lc-bc-classifier", BCLearner, BCConfig, ClassifierConfig, 2, {**TINY_BC, **TINY_MLP_CRITIC}
)
_register(
    "lc-bc",
    BCLearner,
    BCConfig,
    CaptionerConfig,
    3,
    {**TINY_BC, "batch_size": 16, "grad_accum": 1, **TINY_CAPTIONER},
    batch_size=16,
    grad_accum=8,
)
_register("dp", DPLearner, DPConfig, None, 0, TINY_DP)
_register(
    "lc-dp-reward",
    DPLearner,
    DPConfig,
    RewardConfig,
    1,
    {**TINY_DP, "lc_weight": 1e-4, "critic.hidden": (32,), "critic.steps": 30},
)
_register(
    "lc-dp-classifier", DPLearner, DPConfig, ClassifierConfig, 2, {**TINY_DP, **TINY_MLP_CRITIC}
)
_register(
    "lc-dp",
    DPLearner,
    DPConfig,
    CaptionerConfig,
    3,
    {**TINY_DP, "grad_accum": 1, **TINY_CAPTIONER},
    batch_size=16,
    grad_accum=16,
)
