"""Learning-outcome checks that record what they assert, and their spread across runs.

A test that asserts a training outcome takes the ``outcome`` fixture (tests/conftest.py) and
checks through it: ``outcome.below(value, threshold, "what")``. By default it runs at seed 0;
``pytest --outcome-seeds 5`` runs it at seeds 0–4 and ``--outcome-report FILE`` appends one JSON
line per check (test, seed, value, threshold, the numerics settings). ``make test-outcomes`` runs
them under three numerics settings and summarises the file with

    python -m tests.outcomes FILE

one row per check: the worst value over every seed and setting against its threshold.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from collections import defaultdict
from pathlib import Path

NUMERICS_VARS = ("ATEN_CPU_CAPABILITY", "MKL_CBWR")
"""The environment variables that select other kernels (another machine's bits)."""


def numerics() -> str:
    """The numerics setting of this process, e.g. ``"native"`` or ``"MKL_CBWR=COMPATIBLE"``."""
    set_vars = [f"{name}={os.environ[name]}" for name in NUMERICS_VARS if os.environ.get(name)]
    return ",".join(set_vars) or "native"


@dataclasses.dataclass
class Outcome:
    """The checks of one test at one seed; each is asserted and, with a sink, recorded."""

    seed: int
    test: str
    sink: Path | None = None

    def below(self, value: float, threshold: float, what: str) -> None:
        """Assert ``value < threshold``."""
        self._check(float(value), "<", float(threshold), what)

    def above(self, value: float, threshold: float, what: str) -> None:
        """Assert ``value > threshold``."""
        self._check(float(value), ">", float(threshold), what)

    def _check(self, value: float, op: str, threshold: float, what: str) -> None:
        if self.sink is not None:
            row = {
                "test": self.test,
                "what": what,
                "seed": self.seed,
                "numerics": numerics(),
                "value": value,
                "op": op,
                "threshold": threshold,
            }
            with self.sink.open("a") as stream:  # one short line per write: appends interleave
                stream.write(json.dumps(row) + "\n")
        holds = value < threshold if op == "<" else value > threshold
        assert holds, f"{what}: {value:.6g} is not {op} {threshold:.6g} (seed {self.seed})"


def summarise(rows: list[dict]) -> tuple[str, bool]:
    """A markdown table of every check's min / max over seeds and settings; whether all held."""
    groups: dict[tuple[str, str, str, float], list[dict]] = defaultdict(list)
    for row in rows:
        groups[(row["test"], row["what"], row["op"], row["threshold"])].append(row)
    lines = [
        "| test | check | n | seeds | settings | min | max | threshold | worst margin |",
        "|---|---|---:|---:|---:|---:|---:|---|---:|",
    ]
    held = True
    for (test, what, op, threshold), group in sorted(groups.items()):
        values = [r["value"] for r in group]
        worst = max(values) if op == "<" else min(values)
        margin = (threshold - worst) if op == "<" else (worst - threshold)
        held &= margin > 0
        lines.append(
            f"| {test} | {what} | {len(group)} | {len({r['seed'] for r in group})} "
            f"| {len({r['numerics'] for r in group})} | {min(values):.4g} | {max(values):.4g} "
            f"| {op} {threshold:.4g} | {margin:+.4g} |"
        )
    return "\n".join(lines), held


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("report", type=Path, help="the --outcome-report file (JSON lines)")
    args = parser.parse_args(argv)
    if not args.report.is_file():
        print(f"error: no outcome report at {args.report}", file=sys.stderr)
        return 2
    rows = [json.loads(line) for line in args.report.read_text().splitlines() if line]
    table, held = summarise(rows)
    print(table)
    settings = sorted({r["numerics"] for r in rows})
    print(f"\n{len(rows)} checks; numerics settings: {', '.join(settings)}")
    return 0 if held else 1


if __name__ == "__main__":
    sys.exit(main())
