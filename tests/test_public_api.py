"""The public API covers what the tutorials use: every name a tutorial imports from lcgym's
packages is in a public module's ``__all__``, and every public name exists and is documented."""

from __future__ import annotations

import ast
import importlib
import re
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[1] / "docs"
PUBLIC_MODULES = (
    "lcgym",
    "lcgym.data",
    "lcgym_algos",
    "lcgym_algos.bench",
    "lcgym_algos.d3rlpy_adapter",
)
"""The modules the API page documents (docs/api.md); their ``__all__`` is the public API."""
CELL = re.compile(r"```\{code-cell\} python\n(.*?)```", re.S)


def tutorial_imports(path: Path) -> list[tuple[str, str | None]]:
    """(module, name or None for ``import module``) of every import in a tutorial's cells."""
    found: list[tuple[str, str | None]] = []
    for cell in CELL.findall(path.read_text()):
        code = "\n".join(line for line in cell.splitlines() if not line.startswith(":"))
        for node in ast.walk(ast.parse(code)):
            if isinstance(node, ast.ImportFrom) and node.module:
                found += [(node.module, alias.name) for alias in node.names]
            elif isinstance(node, ast.Import):
                found += [(alias.name, None) for alias in node.names]
    return found


TUTORIALS = sorted((DOCS / "tutorials").glob("*.md"))


@pytest.mark.parametrize("path", TUTORIALS, ids=lambda p: p.stem)
def test_tutorials_import_only_public_names(path):
    ours = [
        (m, n) for m, n in tutorial_imports(path) if m.split(".")[0] in ("lcgym", "lcgym_algos")
    ]
    for module, name in ours:
        assert module in PUBLIC_MODULES, f"{path.name} imports the internal module {module}"
        if name is not None:
            public = importlib.import_module(module).__all__
            assert name in public, f"{path.name} imports {name} from {module}, not in __all__"


def test_the_api_page_documents_every_public_module():
    page = (DOCS / "api.md").read_text()
    for module in PUBLIC_MODULES:
        assert module in page, f"docs/api.md does not document {module}"


@pytest.mark.parametrize("module", PUBLIC_MODULES)
def test_every_public_name_exists_and_has_a_docstring(module):
    mod = importlib.import_module(module)
    for name in mod.__all__:
        assert hasattr(mod, name), f"{module}.__all__ names {name}, which it lacks"
        value = getattr(mod, name)
        if callable(value) or isinstance(value, type):
            assert value.__doc__, f"{module}.{name} has no docstring"


def test_the_extension_api_is_public():
    """What a new learner, task or critic needs (docs/architecture.md)."""
    import lcgym
    import lcgym_algos

    learner = {"Learner", "LearnerConfig", "Batches", "register_learner", "positive", "PolicyStage"}
    critic = {"Critic", "CriticConfig", "register_critic", "LCBCConfig", "BCLearner"}
    task = {"Task", "TransitionLabeler", "LabelSchema", "register_task", "ActionOracle"}
    assert learner | critic <= set(lcgym_algos.__all__)
    assert task <= set(lcgym.__all__)
