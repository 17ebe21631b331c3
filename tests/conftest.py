"""Shared fixtures: a tiny recipe and a Minari folder per test session."""

from __future__ import annotations

import pytest
import torch

torch.set_num_threads(1)


@pytest.fixture
def minari_root(tmp_path, monkeypatch):
    """An empty Minari datasets folder, also set as MINARI_DATASETS_PATH."""
    root = tmp_path / "minari"
    root.mkdir()
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return root
