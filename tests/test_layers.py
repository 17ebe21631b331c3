"""The layers stay apart: ``lcgym`` never imports ``lcgym_algos`` (lazy imports included);
the learner commands reach ``lcgym`` as entry-point plugins."""

import ast
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LEARNERS = "lcgym_algos"


def _imports_learners(name: str | None) -> bool:
    return bool(name) and (name == LEARNERS or name.startswith(LEARNERS + "."))


def learner_imports(path: Path, root: Path = ROOT) -> list[str]:
    """``file:line`` of every import of lcgym_algos in ``path``: statements anywhere (inside
    functions too) and ``importlib.import_module`` / ``__import__`` calls on a literal."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        names: list[str | None] = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level:
            names = [node.module]
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant):
            func = node.func
            called = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            if called in ("import_module", "__import__"):
                names = [str(node.args[0].value)]
        if any(_imports_learners(name) for name in names):
            found.append(f"{path.relative_to(root)}:{node.lineno}")
    return found


def test_no_module_of_lcgym_imports_lcgym_algos():
    modules = sorted((ROOT / "lcgym").rglob("*.py"))
    assert len(modules) > 20
    assert [hit for path in modules for hit in learner_imports(path)] == []


def test_the_checker_finds_imports_inside_functions(tmp_path):
    source = tmp_path / "mod.py"
    source.write_text(
        "import importlib\n\n\ndef f():\n    from lcgym_algos.cli import train\n"
        "    importlib.import_module('lcgym_algos')\n    import lcgym_algosx\n"
    )
    assert learner_imports(source, tmp_path) == ["mod.py:5", "mod.py:6"]


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=False
    )


def test_importing_lcgym_and_its_cli_loads_no_learner_module():
    done = _run(
        "import sys, lcgym, lcgym.cli\n"
        "lcgym.cli.build_parser('list')\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('lcgym_algos', 'torch')))"
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def test_lcgym_works_without_the_learner_package():
    """With lcgym_algos unimportable the core commands run, its commands are listed as
    unavailable and say why when run, and ``play --model`` names the reader it lacks."""
    block = "import sys\nsys.modules['lcgym_algos'] = None  # import lcgym_algos: ImportError\n"
    done = _run(
        block + "from lcgym.cli import build_parser, main, plugin_commands\n"
        "assert main(['list']) == 0\n"
        "help = build_parser().format_help()\n"
        "print(sorted(plugin_commands()), help.count('unavailable ('))\n"
        "main(['play', '--model', '.'])\n"
    )
    assert done.stdout.strip().splitlines()[-1] == f"{sorted(_declared())} {len(_declared())}"
    assert done.returncode == 2
    assert "--model .: no saved model there that a reader reads (lcgym_algos: unavailable" in (
        done.stderr
    )
    done = _run(block + "from lcgym.cli import main\nmain(['train', '--algo', 'bc'])\n")
    assert done.returncode == 2 and "lcgym: error: train is unavailable: lcgym_algos" in done.stderr


def _declared() -> dict[str, str]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return project["entry-points"]["lcgym.commands"]


def test_the_installed_plugins_are_the_declared_ones():
    """Entry points live in the installed metadata: a stale install (``pip install -e .``
    before they were declared) fails here, not in every CLI test."""
    from lcgym.cli import plugin_commands

    installed = {name: entry.value for name, entry in plugin_commands().items()}
    assert installed == _declared(), "stale install metadata: reinstall (pip install -e .)"
