"""Built-in learners by name: {BC, DP} × {none, captioner, reward, classifier}, the
paper's imitation baselines (DWBC, DemoDICE, ILID beside BC; LPB-Offline beside DP) and its
offline-RL baselines (CQL, TD3+BC, DT through d3rlpy; ``d3rlpy:<Config>`` for any other).

Presets hold only what the task files (``lcgym_algos/configs/<task>.toml``, applied by
``make_config`` for every task) do not set: the paper's LC-BC / LC-DP batch of 16 × 8 / 16 × 16
and the critic kind. ``tiny`` is a config that trains in a test in seconds.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from lcgym_algos.bc import BCConfig, BCLearner, LCBCConfig
from lcgym_algos.config import LearnerConfig
from lcgym_algos.cql import CQLConfig, CQLLearner
from lcgym_algos.critics import CaptionerConfig, ClassifierConfig, RewardConfig
from lcgym_algos.d3rlpy_adapter import D3RLPY_PREFIX, d3rlpy_learner
from lcgym_algos.demodice import DemoDICEConfig, DemoDICELearner
from lcgym_algos.dp import DPConfig, DPLearner, LCDPConfig
from lcgym_algos.dt import DTConfig, DTLearner
from lcgym_algos.dwbc import DWBCConfig, DWBCLearner
from lcgym_algos.edp import EDPConfig, EDPLearner
from lcgym_algos.ilid import ILIDConfig, ILIDLearner
from lcgym_algos.lpb import LPBConfig, LPBLearner
from lcgym_algos.registry import register_learner, register_prefix
from lcgym_algos.td3bc import TD3PlusBCConfig, TD3PlusBCLearner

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
    if critic is None:
        return lambda: cls(**fields)
    return lambda: cls(critic=critic(), **fields)  # type: ignore[call-arg]


def _register(
    name: str,
    learner_cls: type,
    config_cls: type[LearnerConfig],
    critic: type | None,
    order: int,
    tiny: dict[str, Any],
    tables: tuple[str, ...] = ("il", "mixed"),
    *,
    baseline: str | None = None,
    rivals: tuple[str, ...] = (),
    **fields: Any,
) -> None:
    # BCLearner logs its imitation term as "bc", DPLearner as "dp"
    family, imitation_loss = ("BC", "bc") if learner_cls is BCLearner else ("DP", "dp")
    register_learner(
        name,
        learner_cls,
        _preset(config_cls, critic, **fields),
        family=family,
        order=order,
        tiny=tiny,
        tables=tables,
        baseline=baseline,
        rivals=rivals,
        imitation_loss=imitation_loss,
    )


# display order within a family: plain, the IL baselines, reward, classifier, captioner (the
# paper's Table 1)
_register("bc", BCLearner, BCConfig, None, 0, TINY_BC)
_register(
    "lc-bc-reward",
    BCLearner,
    LCBCConfig,
    RewardConfig,
    4,
    {**TINY_BC, **TINY_MLP_CRITIC},
    baseline="bc",
)
_register(
    "lc-bc-classifier",
    BCLearner,
    LCBCConfig,
    ClassifierConfig,
    5,
    {**TINY_BC, **TINY_MLP_CRITIC},
    baseline="bc",
)
_register(
    "lc-bc",
    BCLearner,
    LCBCConfig,
    CaptionerConfig,
    6,
    {**TINY_BC, "batch_size": 16, "grad_accum": 1, **TINY_CAPTIONER},
    ("il", "offline-rl", "mixed"),
    rivals=("lc-bc-reward", "lc-bc-classifier"),
    baseline="bc",
    batch_size=16,
    grad_accum=8,
)
_register("dp", DPLearner, DPConfig, None, 0, TINY_DP)
_register(
    "lc-dp-reward",
    DPLearner,
    LCDPConfig,
    RewardConfig,
    2,
    {**TINY_DP, "lc_weight": 1e-4, "critic.hidden": (32,), "critic.steps": 30},
    baseline="dp",
)
_register(
    "lc-dp-classifier",
    DPLearner,
    LCDPConfig,
    ClassifierConfig,
    3,
    {**TINY_DP, **TINY_MLP_CRITIC},
    baseline="dp",
)
_register(
    "lc-dp",
    DPLearner,
    LCDPConfig,
    CaptionerConfig,
    4,
    {**TINY_DP, "grad_accum": 1, **TINY_CAPTIONER},
    ("il", "offline-rl", "mixed"),
    rivals=("lc-dp-reward", "lc-dp-classifier"),
    baseline="dp",
    batch_size=16,
    grad_accum=16,
)

register_learner(
    "dwbc",
    DWBCLearner,
    DWBCConfig,
    family="BC",
    order=1,
    tiny={**TINY_BC, "disc_hidden": 16, "lr": 1e-3, "disc_lr": 1e-3},
    baseline="bc",
    imitation_loss="nll_expert",
)
register_learner(
    "demodice",
    DemoDICELearner,
    DemoDICEConfig,
    family="BC",
    order=2,
    tiny={**TINY_BC, "critic_hidden": (32, 32), "lr": 1e-3, "critic_lr": 1e-3},
    baseline="bc",
    imitation_loss="loss",
)
register_learner(
    "ilid",
    ILIDLearner,
    ILIDConfig,
    family="BC",
    order=3,
    data=("expert", "general"),
    tiny={**TINY_BC, "disc_hidden": (32,), "disc_steps": 50, "disc_lr": 1e-3},
    baseline="bc",
    imitation_loss="bc_expert",
)
register_learner(
    "lpb-offline",
    LPBLearner,
    LPBConfig,
    family="DP",
    order=1,
    tiny={**TINY_DP, "dynamics_hidden": (32,), "refine_steps": 2, "dynamics_lr": 1e-3},
    baseline="dp",
    imitation_loss="dp",
)

# offline RL on label rewards (the paper's Table 3), through d3rlpy (optional extra)
TINY_D3RLPY = {"hidden": (32, 32), "batch_size": 32}
register_learner(
    "cql",
    CQLLearner,
    CQLConfig,
    family="offline-RL",
    order=1,
    tiny={**TINY_D3RLPY, "n_action_samples": 4, "bc_steps": 100, "lr": 1e-3, "critic_lr": 1e-3},
    offline_rl_baseline="lc-bc",
    imitation_loss="actor_loss",  # a tiny run is all BC warm-up
)
register_learner(
    "td3+bc",
    TD3PlusBCLearner,
    TD3PlusBCConfig,
    family="offline-RL",
    order=2,
    tiny={**TINY_D3RLPY, "finetune_steps": 10},
    offline_rl_baseline="lc-bc",
    imitation_loss="bc_loss",
)
register_learner(
    "edp",
    EDPLearner,
    EDPConfig,
    family="DP",
    order=1,
    tiny={**TINY_DP, "critic_hidden": (32,), "finetune_steps": 10, "target_sample_steps": 2},
    tables=("offline-rl",),
    baseline="dp",
    offline_rl_baseline="lc-dp",
    imitation_loss="dp",
)
register_learner(
    "dt",
    DTLearner,
    DTConfig,
    family="offline-RL",
    order=3,
    tiny={
        "hidden": (32,),
        "batch_size": 16,
        "context_size": 4,
        "num_layers": 1,
        "num_heads": 1,
        "lr": 1e-3,
    },
    offline_rl_baseline="lc-bc",
    imitation_loss="loss",
)
register_prefix(
    D3RLPY_PREFIX, d3rlpy_learner, family="offline-RL", order=100, offline_rl_baseline="lc-bc"
)
