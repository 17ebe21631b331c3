"""A tiny BoxClose dataset (built once per session); tiny configs come from the registry."""

from __future__ import annotations

import pytest

from lcgym.data import build, tiny_recipe
from lcgym_algos import load_task_data

SMALL_CAPTIONER = {
    "tiny_hidden": 16,
    "tiny_layers": 1,
    "tiny_heads": 2,
    "tiny_vocab": 300,
    "projector_hidden": (16,),
    "projector_steps": 3,
    "steps": 3,
    "batch_size": 16,
    "projector_batch_size": 16,
    "projector_grad_accum": 1,
}
"""Fields of a captioner that trains in a test in about a second."""


@pytest.fixture
def small_captioner() -> dict:
    """A fresh copy of :data:`SMALL_CAPTIONER` (CaptionerConfig fields)."""
    return dict(SMALL_CAPTIONER)


@pytest.fixture(scope="session")
def tiny_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("algos-minari")
    build(tiny_recipe("boxclose"), root=root, progress=False)
    return root


@pytest.fixture(scope="session")
def tiny_data(tiny_root):
    return load_task_data("boxclose", "expert", tiny_root), load_task_data(
        "boxclose", "general", tiny_root
    )
