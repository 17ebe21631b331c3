"""Shared fixtures: a Minari folder per test, and the seeds of the learning-outcome tests."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch

from tests.outcomes import Outcome

torch.set_num_threads(1)


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("outcomes", "learning-outcome tests (tests/outcomes.py)")
    group.addoption(
        "--outcome-seeds",
        type=int,
        default=1,
        help="run each test that takes the `outcome` fixture at seeds 0 … N-1 (default 1)",
    )
    group.addoption(
        "--outcome-report",
        type=Path,
        default=None,
        help="append every outcome check (value, threshold, seed, numerics) to FILE (JSON lines)",
    )


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "outcome: asserts a learning outcome (takes the `outcome` fixture)"
    )
    if config.getoption("--outcome-seeds") < 1:
        raise pytest.UsageError("--outcome-seeds must be >= 1")


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    if "outcome" in metafunc.fixturenames:
        seeds = range(metafunc.config.getoption("--outcome-seeds"))
        metafunc.parametrize("outcome_seed", seeds, ids=[f"seed{s}" for s in seeds])


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if "outcome" in getattr(item, "fixturenames", ()):
            item.add_marker("outcome")


def _without_seed(nodeid: str, seed: int) -> str:
    """``test_x[cql-seed3]`` → ``test_x[cql]``: one name for a check at every seed."""
    name = re.sub(rf"(?<=[\[-])seed{seed}(?=[\]-])", "", nodeid)
    return re.sub(r"\[-|-\]|--", lambda m: {"[-": "[", "-]": "]", "--": "-"}[m[0]], name).replace(
        "[]", ""
    )


@pytest.fixture
def outcome(request: pytest.FixtureRequest, outcome_seed: int) -> Outcome:
    """The seed of this run of a learning-outcome test and the checks it asserts."""
    test = _without_seed(request.node.nodeid, outcome_seed)
    return Outcome(outcome_seed, test, request.config.getoption("--outcome-report"))


@pytest.fixture
def minari_root(tmp_path, monkeypatch):
    """An empty Minari datasets folder, also set as MINARI_DATASETS_PATH."""
    root = tmp_path / "minari"
    root.mkdir()
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return root
