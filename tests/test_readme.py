"""The README's quick start runs and prints what its comments say."""

import contextlib
import io
import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_quick_start_prints_what_the_comments_say():
    block = python_blocks()[0]
    expected = [
        line.split("#", 1)[1].strip()
        for line in block.splitlines()
        if line.startswith("print(") and "#" in line
    ]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(block, "README.md", "exec"), {})
    printed = out.getvalue().splitlines()
    assert len(printed) == len(expected) == 3
    for line, comment in zip(printed, expected, strict=True):
        if comment.endswith("..."):  # a long line, shortened in the README: a prefix of it
            assert line.startswith(comment[:-3].rstrip()), (line, comment)
        else:
            assert comment.startswith(line), (line, comment)


def bash_lines() -> list[str]:
    blocks = re.findall(r"```bash\n(.*?)```", README.read_text(), flags=re.S)
    return [line.split("#", 1)[0].strip() for b in blocks for line in b.splitlines()]


def test_the_readme_bench_report_commands_work_on_a_fresh_clone(tmp_path, monkeypatch, capsys):
    """``table``, ``plot`` and ``scarcity`` as written read the committed records."""
    import shlex

    from lcgym.cli import main

    monkeypatch.chdir(README.parent)
    lines = [line for line in bash_lines() if re.match(r"lcgym bench (table|plot|scarcity)", line)]
    assert {line.split()[2] for line in lines} == {"table", "plot", "scarcity"}
    for line in lines:
        argv = shlex.split(line)[1:]
        if "--dest" in argv:  # the plots go to a scratch folder, not over the committed ones
            argv[argv.index("--dest") + 1] = str(tmp_path / "plots")
        assert main(argv) == 0, line
    assert "| Method |" in capsys.readouterr().out


def test_every_timed_readme_command_is_found_by_the_checker():
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "readme_commands", README.parent / "bench" / "readme_commands.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    timed = module.timed_commands(README)
    assert timed[0][0].startswith("lcgym demo")  # the others use its datasets
    assert any(command.startswith("lcgym train") and "lc-bc" in command for command, _ in timed)
    assert all(bound > 0 for _, bound in timed)


def test_the_readme_lists_exactly_the_registered_learners():
    from lcgym_algos import available_learners

    text = README.read_text()
    start = text.index("Algorithms (`lcgym_algos.available_learners()`")
    listed = re.findall(r"`([a-z0-9+-]+)`", text[start : text.index(" — ", start)])
    assert sorted(set(listed)) == available_learners()
