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
