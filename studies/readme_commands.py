"""Run the README's timed commands as a new user would and check they finish as it says.

A command line in one of the README's ``bash`` blocks that carries a bound ``# [N s]`` or
``# [N min]`` is run (``bash -c``, in order, the ``lcgym demo`` line first because the others
use its datasets) in a fresh scratch folder with the repository's ``lcgym`` on ``PATH``; its
wall time is compared with the bound. Prints one row per command and exits 1 when a command
fails or takes longer than its bound::

    python studies/readme_commands.py                 # all timed commands
    python studies/readme_commands.py --list          # what would run
    python studies/readme_commands.py --out docs/results/readme_commands.md

The bounds are for this project's two-core machine; measure with the load you state.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BOUND = re.compile(r"#\s*\[(?P<value>[\d.]+)\s*(?P<unit>s|min)\]")


def timed_commands(readme: Path) -> list[tuple[str, float]]:
    """(command, bound in seconds) of every README ``bash`` line with a ``[N s|min]`` bound."""
    found = []
    for block in re.findall(r"```bash\n(.*?)```", readme.read_text(), flags=re.S):
        for line in block.splitlines():
            match = BOUND.search(line)
            if match and not line.lstrip().startswith("#"):
                command = line[: line.index("#")].strip()
                seconds = float(match["value"]) * (60 if match["unit"] == "min" else 1)
                found.append((command, seconds))
    return sorted(found, key=lambda item: not item[0].startswith("lcgym demo"))


def run(command: str, folder: Path, limit: float) -> tuple[float, int, str]:
    """(wall seconds, exit code, last lines of output) of ``command`` run in ``folder``."""
    env = {k: v for k, v in os.environ.items() if k != "MINARI_DATASETS_PATH"}
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    started = time.perf_counter()
    try:
        done = subprocess.run(
            ["bash", "-c", command],
            cwd=folder,
            env=env,
            capture_output=True,
            text=True,
            timeout=2 * limit + 60,
        )
        code, output = done.returncode, done.stdout + done.stderr
    except subprocess.TimeoutExpired as err:
        code, output = 124, f"timed out after {err.timeout:.0f} s"
    tail = " | ".join(output.strip().splitlines()[-2:])
    return time.perf_counter() - started, code, tail


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--readme", default=str(ROOT / "README.md"))
    parser.add_argument("--list", action="store_true", help="print the commands, run nothing")
    parser.add_argument("--out", help="also write the table (Markdown) here")
    parser.add_argument("--load", default="", help="what else ran meanwhile, for the --out note")
    args = parser.parse_args()
    commands = timed_commands(Path(args.readme))
    if args.list:
        for command, bound in commands:
            print(f"[{bound:.0f} s] {command}")
        return 0
    rows, failed = [], False
    with tempfile.TemporaryDirectory(prefix="lcgym-readme-") as scratch:
        for command, bound in commands:
            seconds, code, tail = run(command, Path(scratch), bound)
            ok = code == 0 and seconds <= bound
            failed |= not ok
            rows.append(
                f"| `{command}` | {bound:.0f} | {seconds:.0f} | {code} | {'yes' if ok else 'NO'} |"
            )
            print(rows[-1], flush=True)
            if code:
                print(f"    {tail}", flush=True)
    note = f"`python studies/readme_commands.py` on {time.strftime('%Y-%m-%d')}"
    note += f", {os.cpu_count()} cores"
    note += f"; meanwhile: {args.load}" if args.load else ""
    table = f"# The README's timed commands, measured\n\n{note}.\n\n"
    table += "| command | bound s | wall s | exit | within |\n|---|---:|---:|---:|---|\n"
    table += "\n".join(rows) + "\n"
    if args.out:
        Path(args.out).write_text(table)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
