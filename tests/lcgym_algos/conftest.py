"""A tiny BoxClose dataset (built once per session) and tiny learner configs."""

from __future__ import annotations

import pytest

from lcgym.data import Behaviour, MixtureEntry, Recipe, build
from lcgym_algos import load_task_data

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
TINY_DP = {
    "dims": (16, 32),
    "pred_horizon": 2,
    "diffusion_steps": 20,
    "sample_steps": 4,
    "lr": 3e-3,
}
TINY = {
    "bc": {"hidden": (32, 32)},
    "lc-bc": {"hidden": (32, 32), "batch_size": 16, "grad_accum": 1, **TINY_CAPTIONER},
    "lc-bc-reward": {"hidden": (32, 32), "critic.hidden": (32, 32), "critic.steps": 30},
    "lc-bc-classifier": {"hidden": (32, 32), "critic.hidden": (32, 32), "critic.steps": 30},
    "dp": {**TINY_DP, "batch_size": 64},
    "lc-dp": {**TINY_DP, "batch_size": 64, "grad_accum": 1, **TINY_CAPTIONER},
    "lc-dp-reward": {
        **TINY_DP,
        "batch_size": 64,
        "lc_weight": 1e-4,
        "critic.hidden": (32,),
        "critic.steps": 30,
    },
    "lc-dp-classifier": {
        **TINY_DP,
        "batch_size": 64,
        "critic.hidden": (32, 32),
        "critic.steps": 30,
    },
}


@pytest.fixture(scope="session")
def tiny_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("algos-minari")
    recipe = Recipe(
        task="boxclose",
        seed=7,
        expert_episodes=6,
        mixture=(
            MixtureEntry(Behaviour("noisy-0.05", "noisy", noise=0.05), steps=120),
            MixtureEntry(Behaviour("random", "random"), steps=60),
        ),
    )
    build(recipe, root=root, progress=False)
    return root


@pytest.fixture(scope="session")
def tiny_data(tiny_root):
    return load_task_data("boxclose", "expert", tiny_root), load_task_data(
        "boxclose", "general", tiny_root
    )
