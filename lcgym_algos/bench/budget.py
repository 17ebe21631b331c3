"""The measured cost of a protocol's runs, from its records (``studies/budget.py`` and
``studies/record_facts.py`` print it; the results pages quote it).

A run's wall time (``record["wall_time_s"]``: training + evaluations) counts only for whole
runs: a cached critic (one the run trained adds its training) and not resumed from a
checkpoint (a resumed run's wall time is only the part after the resume).
"""

from __future__ import annotations

import subprocess
from collections import defaultdict
from pathlib import Path

import numpy as np

TASKS = ("boxclose", "sweep")
"""The tasks of the main table, whose records the pages' run times quote."""
BC_FAMILY = ("bc", "lc-bc-reward", "lc-bc-classifier", "lc-bc")
"""The BC-family table whose core-hours the README quotes."""
CRITIC_S = {"lc-bc-reward": 336, "lc-bc-classifier": 326, "lc-bc": 1160}
"""Critic training seconds per task (``studies/critic_report.py``; as in the protocol's
budget)."""


def run_walls(records: list[dict]) -> dict[tuple[str, str], list[float]]:
    """Wall seconds of each whole run per (task, learner): no critic training, no resume."""
    walls: dict[tuple[str, str], list[float]] = defaultdict(list)
    for record in records:
        if (record.get("critic") or {}).get("reused", True) and not record.get("resumed"):
            walls[record["task"], record["algo"]].append(float(record["wall_time_s"]))
    return walls


def since(records: list[dict], commit: str, repo: str | Path = ".") -> list[dict]:
    """The records whose ``git_commit`` is ``commit`` or descends from it in ``repo`` (the cost
    of today's code: e.g. the DP family since its UNet became matrix products); records of an
    unknown commit are left out. ValueError if ``commit`` names no commit of ``repo``."""

    def git(*args: str) -> bool:
        return subprocess.run(["git", *args], cwd=repo, capture_output=True).returncode == 0

    if not git("rev-parse", "--verify", "--quiet", f"{commit}^{{commit}}"):
        raise ValueError(f"--since {commit!r}: not a commit of the repository at {repo}")

    def head(record: dict) -> str:
        return str(record.get("git_commit", "unknown")).removesuffix("+dirty")

    later = {h for h in {head(r) for r in records} if git("merge-base", "--is-ancestor", commit, h)}
    return [record for record in records if head(record) in later]


def seeds(records: list[dict], tasks: tuple[str, ...] = TASKS) -> dict[str, dict[str, int]]:
    """{algo: {task: seeds}} of the main table's records (D_E share 1)."""
    found: dict[str, dict[str, set[int]]] = defaultdict(lambda: defaultdict(set))
    for record in records:
        if record["task"] in tasks:
            found[record["algo"]][record["task"]].add(int(record["seed"]))
    return {a: {t: len(s) for t, s in by.items()} for a, by in found.items()}


def walls(records: list[dict], algo: str, tasks: tuple[str, ...] = TASKS) -> list[float]:
    """Wall seconds of ``algo``'s whole runs on ``tasks``, sorted."""
    by = run_walls(records)
    return sorted(v for t in tasks for v in by.get((t, algo), []))


def bc_family_core_hours(records: list[dict]) -> tuple[float, float]:
    """(core-hours of the BC-family table of both tasks at the seeds it has, of them for the
    critics): per task and learner seeds × mean whole-run wall time, plus each critic once."""
    by = run_walls(records)
    counts = seeds(records)
    runs = sum(counts[a][t] * float(np.mean(by[t, a])) / 3600 for a in BC_FAMILY for t in TASKS)
    critics = sum(CRITIC_S.values()) * len(TASKS) / 3600
    return runs + critics, critics
