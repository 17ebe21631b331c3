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
    """``studies/readme_commands.py --list``, run as a user runs it: one ``[N s] command`` line
    per timed README command."""
    import subprocess
    import sys

    script = README.parent / "studies" / "readme_commands.py"
    done = subprocess.run(
        [sys.executable, str(script), "--list", "--readme", str(README)],
        capture_output=True,
        text=True,
        check=True,
    )
    timed = [re.fullmatch(r"\[(\d+) s\] (.+)", line) for line in done.stdout.splitlines()]
    assert timed and all(timed), done.stdout
    assert timed[0][2].startswith("lcgym demo")  # the others use its datasets
    assert any(m[2].startswith("lcgym train") and "lc-bc" in m[2] for m in timed)
    assert all(int(m[1]) > 0 for m in timed)


def test_the_readme_lists_exactly_the_registered_learners():
    from lcgym_algos import available_learners

    text = README.read_text()
    start = text.index("Algorithms (`lcgym_algos.available_learners()`")
    listed = re.findall(r"`([a-z0-9+-]+)`", text[start : text.index(" — ", start)])
    assert sorted(set(listed)) == available_learners()


def datasets_section() -> str:
    text = README.read_text()
    return text[text.index("## Datasets") : text.index("## Experts")]


def test_the_readme_datasets_commands_and_snippet_work_as_written(tmp_path, monkeypatch, capsys):
    """``build`` (on a smaller scale), ``show``, ``combine`` and ``relabel`` as written, then
    the Python snippet with plain ``minari.load_dataset``: lcgym's default root is Minari's."""
    import shlex

    from lcgym.cli import main

    monkeypatch.delenv("MINARI_DATASETS_PATH", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))  # Minari's default: ~/.minari/datasets
    section = datasets_section()
    (bash,) = re.findall(r"```bash\n(.*?)```", section, flags=re.S)
    lines = [line.split("#", 1)[0].strip() for line in bash.splitlines()]
    lines = [line for line in lines if line.startswith("lcgym ")]
    builds = [line for line in lines if line.startswith("lcgym build") and "--scale" in line]
    assert len(builds) == 2 and all("--root" not in line for line in lines)
    assert {line.split()[1] for line in lines} == {"build", "show", "combine", "relabel"}
    for line in lines:
        argv = shlex.split(line)[1:]
        if argv[0] == "build":
            if "--scale" not in argv:
                continue  # the paper-sized build: too slow for a test
            argv[argv.index("--scale") + 1] = "0.002"  # the same commands on less data
            argv.append("--quiet")
        assert main(argv) == 0, line
    out = capsys.readouterr().out
    assert "wrote lcgym/boxclose/combined-v2" in out and "general-TA-v2" in out
    assert (tmp_path / ".minari" / "datasets" / "lcgym" / "boxclose" / "general-v2").is_dir()
    (snippet,) = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    namespace: dict = {}
    exec(compile(snippet, "README.md", "exec"), namespace)
    labels, shape = eval(snippet.strip().splitlines()[-1], namespace)
    assert len(labels) == 2 and all(isinstance(label, str) for label in labels)
    assert len(shape) == 2 and shape[0] > 0
