"""Tables (Markdown, CSV, LaTeX) and plots (PNG) from benchmark records.

Success is reported as mean ± std over seeds, in percent. As in the paper's main table, the
best value per task is bold and the second underlined, ranked separately within the
feed-forward (BC) and diffusion (DP) families; the paper's reported numbers stand in a side
column for reference.

A cell whose runs used a critic that misses the critic gate (its report's
``gate.passed`` is False, :mod:`lcgym_algos.critics.report`) is marked with a dagger (†).
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from lcgym.core.task import get_task
from lcgym_algos.registry import TABLES, LearnerSpec

FAMILY_COLORS = {"bc": "tab:blue", "dp": "tab:orange", "offline-rl": "tab:green"}
"""Bar colour per family (others grey)."""


def family(algo: str) -> str:
    """The registry family of ``algo``, lowercase (``"bc"``, ``"dp"``, ``"offline-rl"``, ...);
    unregistered: ``"other"``."""
    from lcgym_algos.registry import UnknownLearnerError, family_of

    try:
        return family_of(algo).lower()
    except UnknownLearnerError:
        return "other"


BELOW_GATE = "†"
"""Marks a table cell whose critic misses the gate (<A> balanced accuracy, gradient cosine)."""


@dataclass(frozen=True)
class Cell:
    mean: float
    std: float
    seeds: int
    below_gate: bool = False
    """Some run of the cell used a critic whose report misses the gate."""


def t_half_width(values: list[float] | tuple[float, ...], level: float = 0.95) -> float | None:
    """Half-width of the t-interval of the mean of ``values``; None below two values."""
    import scipy.stats

    n = len(values)
    if n < 2:
        return None
    return float(scipy.stats.t.ppf(0.5 + level / 2, n - 1) * np.std(values, ddof=1) / np.sqrt(n))


def critic_below_gate(record: dict) -> bool:
    """The record's critic has a report and it misses the gate."""
    critic = record.get("critic") or {}
    gate = (critic.get("report") or {}).get("gate")
    return gate is not None and not gate.get("passed", False)


def critic_cells(records: Iterable[dict], keys: Iterable[str]) -> str:
    """The first record's critic report (its held-out scores and its gate's) as Markdown cells
    of ``keys``, three decimals, ``–`` where a score (or the report, or a record) is missing
    or not a number (a critic without <A> has no <A> accuracy); the runs of one cell share one
    critic."""
    first = next(iter(records), {})
    report = (first.get("critic") or {}).get("report") or {}
    scores = {**report.get("held_out", {}), **report.get("gate", {})}
    known = {k: v for k, v in scores.items() if isinstance(v, float | int) and np.isfinite(v)}
    return " | ".join(f"{known[k]:.3f}" if k in known else "–" for k in keys)


def success_cell(records: Iterable[dict]) -> str:
    """``"mean ± std"`` of the records' success in percent (population std, ddof = 0); ``–``
    for none."""
    values = [100 * r["success"] for r in records]
    return f"{np.mean(values):.1f} ± {np.std(values):.1f}" if values else "–"


def wall_time_line(seconds: dict[str, list[float]]) -> str:
    """``Wall time: H core-hours (group S s / N runs, ...)`` of the records' ``wall_time_s``
    per group (groups without runs left out)."""
    total = sum(sum(v) for v in seconds.values())
    parts = ", ".join(f"{k} {sum(v):.0f} s / {len(v)} runs" for k, v in seconds.items() if v)
    return f"Wall time: {total / 3600:.2f} core-hours ({parts}).\n"


def load_records(out: str | Path, protocol: str) -> list[dict]:
    """Every record of a protocol (a packaged name or a protocol TOML) under ``out``."""
    from lcgym_algos.bench.runner import load_protocol

    base = Path(out) / "records" / load_protocol(protocol).name
    return [json.loads(p.read_text()) for p in sorted(base.glob("*/*/seed*.json"))]


def load_scarcity_records(out: str | Path, protocol: str) -> list[dict]:
    """The data-scarcity runs of a protocol (``<algo>/expert<f>/seed*.json``) and, for the
    same tasks and learners, the main table's runs (fraction 1), each with its
    ``expert_fraction``."""
    from lcgym_algos.bench.runner import load_protocol

    base = Path(out) / "records" / load_protocol(protocol).name
    records = [json.loads(p.read_text()) for p in sorted(base.glob("*/*/expert*/seed*.json"))]
    curves = {(r["task"], r["algo"]) for r in records}
    records += [
        {**r, "expert_fraction": 1.0}
        for r in load_records(out, protocol)
        if (r["task"], r["algo"]) in curves
    ]
    return records


def scarcity_table(records: list[dict]) -> str:
    """Markdown: success per (task, D_E fraction, learner) — mean, 95% t-interval over seeds,
    n — and the paired difference to BC of the same seeds with its interval and verdict; then,
    per task and learner, the paired differences of every scarce share (< 1) pooled."""

    groups: dict[tuple[str, float], list[dict]] = defaultdict(list)
    for record in records:
        groups[record["task"], float(record["expert_fraction"])].append(record)
    lines = [
        "| task | D_E share | method | n | success (%) | 95% CI | Δ vs bc (paired) | 95% CI "
        "| verdict |",
        "|---|---:|---|---:|---:|---|---:|---|---|",
    ]
    for (task, fraction), group in sorted(groups.items()):
        by_algo: dict[str, list[float]] = defaultdict(list)
        for record in group:
            by_algo[record["algo"]].append(100.0 * record["success"])
        pairs = {r.algo: r for r in paired(group) if r.baseline == "bc"}
        for algo in _ordered(set(by_algo)):
            values = by_algo[algo]
            n, mean = len(values), float(np.mean(values))
            half = t_half_width(values)
            ci = "–" if half is None else f"[{mean - half:.1f}, {mean + half:.1f}]"
            pair = pairs.get(algo)
            delta, dci, verdict = "–", "–", ""
            if pair is not None:
                delta, dci = f"{pair.mean:+.1f}", pair.interval_text()
                verdict = pair.verdict
            lines.append(
                f"| {task} | {fraction:g} | {algo} | {n} | {mean:.1f} | {ci} | {delta} | {dci} "
                f"| {verdict} |"
            )
    for pooled in pooled_scarce_pairs(records):
        lines.append(
            f"| {pooled.task} | < 1, pooled | {pooled.algo} | {len(pooled.differences)} | – | – "
            f"| {pooled.mean:+.1f} | {pooled.interval_text()} | {pooled.verdict} |"
        )
    return "\n".join(lines) + "\n"


def pooled_scarce_pairs(records: list[dict]) -> list[Paired]:
    """Per (task, learner), the paired differences to BC of all shares below 1 together: one
    (share, seed) pair per run, each its own training run on its own D_E subset."""
    diffs: dict[tuple[str, str], list[float]] = defaultdict(list)
    for fraction in sorted({float(r["expert_fraction"]) for r in records} - {1.0}):
        share = [r for r in records if float(r["expert_fraction"]) == fraction]
        for pair in paired(share):
            if pair.baseline == "bc":
                diffs[pair.task, pair.algo] += pair.differences
    order = {a: i for i, a in enumerate(_ordered({a for _, a in diffs}))}
    keys = sorted(diffs, key=lambda key: (key[0], order[key[1]]))
    return [Paired(task, algo, "bc", tuple(diffs[task, algo])) for task, algo in keys]


def plot_scarcity(records: list[dict], out_dir: str | Path) -> Path:
    """Success vs share of D_E per learner, one panel per task (mean, 95% t-interval)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    values: dict[tuple[str, str, float], list[float]] = defaultdict(list)
    for record in records:
        key = (record["task"], record["algo"], float(record["expert_fraction"]))
        values[key].append(100.0 * record["success"])
    tasks = sorted({t for t, _, _ in values})
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, len(tasks), figsize=(5 * len(tasks), 4), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        algos = sorted({a for t, a, _ in values if t == task})
        for algo in algos:
            fractions = sorted(f for t, a, f in values if t == task and a == algo)
            means, halves = [], []
            for f in fractions:
                v = values[task, algo, f]
                means.append(float(np.mean(v)))
                halves.append(t_half_width(v) or 0.0)
            ax.errorbar(fractions, means, yerr=halves, marker="o", capsize=3, label=algo)
        ax.set_xscale("log")
        ax.set_xlabel("share of D_E episodes")
        ax.set_ylabel("success (%)")
        ax.set_ylim(0, 105)
        ax.set_title(task)
        ax.legend(fontsize=7)
    fig.tight_layout()
    path = out_dir / "scarcity.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def load_mixed_records(out: str | Path, protocol: str) -> list[dict]:
    """The pseudo-expert runs of a protocol (``<algo>/[general-<tag>/]pseudo-expert-…/
    seed*.json``, ``bench run --pseudo-expert``)."""
    from lcgym_algos.bench.runner import PSEUDO_EXPERT_PREFIX, load_protocol

    base = Path(out) / "records" / load_protocol(protocol).name
    paths = base.glob("*/*/**/seed*.json")
    return [
        json.loads(p.read_text())
        for p in sorted(paths)
        if p.parent.name.startswith(PSEUDO_EXPERT_PREFIX)
    ]


def mixed_setting(record: dict) -> str:
    """The task of a pseudo-expert record, with its D_G and span where they are not the
    task's D_G and runs within episodes: ``boxclose (general-coarse-v2, stream runs)``."""
    general = (record.get("datasets") or {}).get("general", {}).get("id")
    span = record["pseudo_expert"].get("span", "episode")
    default = get_task(record["task"]).dataset_id("general")
    notes = [general.rpartition("/")[2]] if general not in (None, default) else []
    notes += [] if span == "episode" else [f"{span} runs"]
    return record["task"] + (f" ({', '.join(notes)})" if notes else "")


def mixed_table(records: list[dict]) -> str:
    """Markdown of the pseudo-expert runs (the paper's Table 4): per (task, N) the partition's
    expert accuracy beside the paper's, each learner's success (mean ± std over seeds, n)
    beside the paper's; then the pairs of Table 1 (:func:`paired`) within each (task, N), with
    Holm's adjustment over all of them."""
    paper: dict[str, Any] = paper_results().get("mixed", {})
    groups: dict[tuple[str, int], list[dict]] = defaultdict(list)
    for record in records:
        groups[mixed_setting(record), int(record["pseudo_expert"]["n"])].append(record)
    lines = [
        "| task | N | expert accuracy (paper) | method | n | success (%) | paper (%) |",
        "|---|---:|---|---|---:|---:|---:|",
    ]
    pairs: list[Paired] = []
    for (setting, n), group in sorted(groups.items()):
        task = group[0]["task"]
        measured = float(group[0]["pseudo_expert"]["expert_accuracy"])
        reference = paper.get("expert_accuracy", {}).get(task, {}).get(f"n{n}")
        accuracy = f"{100 * measured:.1f}%" + ("" if reference is None else f" ({reference:.1f}%)")
        by_algo: dict[str, list[float]] = defaultdict(list)
        for record in group:
            by_algo[record["algo"]].append(100.0 * record["success"])
        for algo in _ordered(set(by_algo)):
            values = by_algo[algo]
            reported = paper.get(task, {}).get(f"n{n}", {}).get(algo)
            ref = "–" if reported is None else f"{reported[0]:.1f} ± {reported[1]:.1f}"
            lines.append(
                f"| {setting} | {n} | {accuracy} | {algo} | {len(values)} | "
                f"{np.mean(values):.1f} ± {np.std(values):.1f} | {ref} |"
            )
        pairs += [dataclasses.replace(p, task=f"{setting} N={n}") for p in paired(group)]
    text = "\n".join(lines) + "\n"
    if pairs:
        text += (
            "\nPaired differences (same seeds, within each task and N; against the critic-free "
            "learner, then language vs reward / classifier; Holm over every row):\n\n"
        )
        text += render_paired(pairs)
    seconds: dict[str, list[float]] = defaultdict(list)
    for record in records:
        if record.get("wall_time_s") is not None:
            seconds[record["algo"]].append(float(record["wall_time_s"]))
    timing = (
        "\n" + wall_time_line({a: seconds[a] for a in _ordered(set(seconds))}) if seconds else ""
    )
    return text + shared_critics(records) + timing


def shared_critics(records: list[dict]) -> str:
    """Which critic cache entries the records used, per (setting, learner), with the N they
    served: one entry per learner means the critic trained once on D_G for every N."""
    used: dict[tuple[str, str], dict[str, set[int]]] = defaultdict(lambda: defaultdict(set))
    for record in records:
        if record.get("critic"):
            entry = Path(record["critic"]["file"]).stem
            setting = mixed_setting(record)
            used[setting, record["algo"]][entry].add(int(record["pseudo_expert"]["n"]))
    if not used:
        return ""
    lines = ["\nCritic cache entries (trained on D_G, which does not change with N):\n"]
    for (task, algo), entries in sorted(used.items()):
        parts = [
            f"`{entry}` (N = {', '.join(map(str, sorted(ns)))})"
            for entry, ns in sorted(entries.items())
        ]
        lines.append(f"- {task} {algo}: {'; '.join(parts)}")
    return "\n".join(lines) + "\n"


def paper_results() -> dict[str, Any]:
    """The paper's numbers (``paper_results.toml``): ``{task: {algo: [mean, std]}}`` of
    Tables 1 and 3, and ``mixed``: Table 4 (``{task: {"n<N>": {algo: [mean, std]}}}`` and
    ``expert_accuracy``)."""
    text = (resources.files("lcgym_algos.bench") / "paper_results.toml").read_text()
    return tomllib.loads(text)


def summarise(records: list[dict]) -> dict[str, dict[str, Cell]]:
    """{task: {algo: Cell}} of success rates in percent."""
    grouped: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    below: set[tuple[str, str]] = set()
    for record in records:
        grouped[record["task"]][record["algo"]].append(100.0 * record["success"])
        if critic_below_gate(record):
            below.add((record["task"], record["algo"]))
    return {
        task: {
            algo: Cell(float(np.mean(v)), float(np.std(v)), len(v), (task, algo) in below)
            for algo, v in algos.items()
        }
        for task, algos in grouped.items()
    }


@dataclass(frozen=True)
class Paired:
    """Differences (points) of an LC learner to its critic-free learner, seed by seed."""

    task: str
    algo: str
    baseline: str
    differences: tuple[float, ...]
    accuracy: float | None = None
    """The critic's held-out <A> balanced accuracy (its report), if it has one."""
    cosine: float | None = None
    """The critic's mean gradient cosine at σ = 0.1 (its report), if it has one."""

    @property
    def mean(self) -> float:
        return float(np.mean(self.differences))

    def interval(self, level: float = 0.95) -> tuple[float, float] | None:
        """Paired-t interval of the mean difference; None below two seeds."""
        half = t_half_width(self.differences, level)
        return None if half is None else (self.mean - half, self.mean + half)

    def interval_text(self) -> str:
        """The 95% interval as ``[-1.2, +3.4]`` (points), ``–`` below two seeds."""
        bounds = self.interval()
        return "–" if bounds is None else f"[{bounds[0]:+.1f}, {bounds[1]:+.1f}]"

    @property
    def p_value(self) -> float:
        """Two-sided paired-t p-value of a zero mean difference (1 below two seeds)."""
        import scipy.stats

        n = len(self.differences)
        if n < 2:
            return 1.0
        sd = float(np.std(self.differences, ddof=1))
        if sd == 0.0:
            return 1.0 if self.mean == 0.0 else 0.0
        t = self.mean / (sd / np.sqrt(n))
        return float(2 * scipy.stats.t.sf(abs(t), n - 1))

    @property
    def verdict(self) -> str:
        """``better`` / ``worse`` when the 95% interval excludes 0, else ``undecided``."""
        bounds = self.interval()
        if bounds is None:
            return "undecided"
        return "better" if bounds[0] > 0 else "worse" if bounds[1] < 0 else "undecided"


def _spec(algo: str) -> LearnerSpec | None:
    """The registry entry of ``algo``; None for a learner no longer registered."""
    from lcgym_algos.registry import UnknownLearnerError, learner_spec

    try:
        return learner_spec(algo)
    except UnknownLearnerError:
        return None


def comparisons(algos: set[str]) -> list[tuple[str, str]]:
    """(method, baseline) pairs of Table 1 among ``algos``, from the registry: every learner
    against its ``baseline`` (its family's critic-free learner), then against its ``rivals``
    (the captioner learners against their family's reward and classifier learners: the
    paper's "language > reward" claim)."""
    specs = {a: spec for a in sorted(algos) if (spec := _spec(a)) is not None}
    pairs = [(a, s.baseline) for a, s in specs.items() if s.baseline in algos]
    return pairs + [(a, rival) for a, s in specs.items() for rival in s.rivals if rival in algos]


def offline_rl_comparisons(algos: set[str]) -> list[tuple[str, str]]:
    """(method, baseline) pairs of Table 3: each learner against the LC learner the registry
    names as its ``offline_rl_baseline`` (LC-DP for the diffusion family's EDP, LC-BC for the
    others)."""
    specs = {a: spec for a in sorted(algos) if (spec := _spec(a)) is not None}
    return [(a, s.offline_rl_baseline) for a, s in specs.items() if s.offline_rl_baseline in algos]


def _is_reference(algo: str) -> bool:
    """``algo`` is paired against no baseline itself (a family's critic-free learner)."""
    spec = _spec(algo)
    return spec is None or spec.baseline is None


def paired(records: list[dict], pairs: list[tuple[str, str]] | None = None) -> list[Paired]:
    """Per task, each (method, baseline) of ``pairs`` (default :func:`comparisons`) on the
    seeds both have (same seed = same initial weights and batches: a paired design)."""
    by: dict[tuple[str, str], dict[int, dict]] = defaultdict(dict)
    for record in records:
        by[record["task"], record["algo"]][record["seed"]] = record
    if pairs is None:
        pairs = comparisons({algo for _, algo in by})
    rows = []
    for task in sorted({task for task, _ in by}):
        for algo, base in pairs:
            runs, other = by.get((task, algo)), by.get((task, base))
            seeds = sorted(set(runs or {}) & set(other or {}))
            if not seeds:
                continue
            assert runs is not None and other is not None
            diffs = tuple(100.0 * (runs[s]["success"] - other[s]["success"]) for s in seeds)
            gate = ((runs[seeds[0]].get("critic") or {}).get("report") or {}).get("gate") or {}
            rows.append(
                Paired(task, algo, base, diffs, gate.get("a_balanced_accuracy"), gate.get("cosine"))
            )
    names = {r.algo for r in rows} | {r.baseline for r in rows}
    order = {a: i for i, a in enumerate(_ordered(names))}
    # against the critic-free learners first, then method against method
    return sorted(
        rows,
        key=lambda r: (r.task, not _is_reference(r.baseline), order[r.algo], order[r.baseline]),
    )


def holm(p_values: list[float]) -> list[float]:
    """Holm–Bonferroni adjusted p-values (family-wise error over all of ``p_values``)."""
    order = sorted(range(len(p_values)), key=lambda i: p_values[i])
    adjusted = [1.0] * len(p_values)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (len(p_values) - rank) * p_values[i]))
        adjusted[i] = running
    return adjusted


def render_paired(rows: list[Paired]) -> str:
    """Markdown table of :func:`paired`: mean Δ, 95% paired-t interval, seeds better / worse,
    the verdict, the Holm-adjusted p-value over the table's testable rows (two seeds or more;
    a verdict that survives the number of comparisons has p (Holm) < 0.05; one-seed rows get
    none and do not enlarge the family), and the critic's gate metrics beside it."""
    lines = [
        "| task | method − baseline | n | mean Δ (points) | 95% CI (paired t) | better / worse "
        "| verdict | p (Holm) | critic <A> bal. acc. | critic cos @0.1 |",
        "|---|---|---:|---:|---|---|---|---:|---:|---:|",
    ]
    testable = [r for r in rows if len(r.differences) >= 2]
    adjusted = dict(zip(map(id, testable), holm([r.p_value for r in testable]), strict=True))
    for r in rows:
        p_holm = f"{adjusted[id(r)]:.3f}" if id(r) in adjusted else "–"
        ci = r.interval_text()
        better = sum(d > 0 for d in r.differences)
        worse = sum(d < 0 for d in r.differences)
        acc = "–" if r.accuracy is None else f"{r.accuracy:.3f}"
        cos = "–" if r.cosine is None else f"{r.cosine:.3f}"
        lines.append(
            f"| {r.task} | {r.algo} − {r.baseline} | {len(r.differences)} | {r.mean:+.1f} "
            f"| {ci} | {better} / {worse} | {r.verdict} | {p_holm} | {acc} | {cos} |"
        )
    return "\n".join(lines) + "\n"


def _ranks(cells: dict[str, Cell], by_family: bool = True) -> dict[str, int]:
    ranks: dict[str, int] = {}
    group = family if by_family else (lambda a: "all")
    for fam in {group(a) for a in cells}:
        members = sorted((a for a in cells if group(a) == fam), key=lambda a: -cells[a].mean)
        for position, algo in enumerate(members):
            ranks[algo] = position
    return ranks


def _ordered(present: set[str]) -> list[str]:
    """``present`` in the registry's display order, unregistered names last."""
    from lcgym_algos.registry import display_order

    order = display_order()
    return [a for a in order if a in present] + sorted(present - set(order))


def _algos(summary: dict[str, dict[str, Cell]]) -> list[str]:
    return _ordered({a for cells in summary.values() for a in cells})


KINDS = ("all", *TABLES)
"""Tables ``lcgym-bench table --kind`` renders: every record, or one of the paper's tables
(:data:`lcgym_algos.registry.TABLES`: ``il`` = Table 1, ``offline-rl`` = Table 3)."""


def select_kind(records: list[dict], kind: str) -> list[dict]:
    """The records of learners that are rows of table ``kind`` (registry ``tables``)."""
    from lcgym_algos.registry import UnknownLearnerError, learner_spec

    if kind not in KINDS:
        raise ValueError(f"unknown table kind {kind!r}; known: {', '.join(KINDS)}")
    if kind == "all":
        return records

    def member(algo: str) -> bool:
        try:
            return kind in learner_spec(algo).tables
        except UnknownLearnerError:
            return False

    return [r for r in records if member(r["algo"])]


DIRTY = "+dirty"
"""Suffix of a record's ``git_commit`` when its tree had uncommitted changes
(:func:`lcgym_algos.bench.runner.git_commit`)."""


def machine_key(record: dict) -> str | None:
    """``"<cpu>, <kernels>, <n> thread(s), <numerics>"`` of a record's ``machine`` block
    (None for records written before it existed)."""
    machine = record.get("machine")
    if not machine:
        return None
    threads = machine.get("torch_threads")
    return (
        f"{machine.get('cpu', 'unknown')}, {machine.get('cpu_capability', '?')} kernels, "
        f"{threads} thread{'s' if threads != 1 else ''}, {machine.get('numerics', 'native')}"
    )


def provenance(records: list[dict]) -> str:
    """Markdown footnotes on where a table's records come from: trees with uncommitted changes,
    commits per cell, resumed runs, the machines (where recorded) and what ± means."""
    n = len(records)
    commits: dict[tuple[str, str, float], set[str]] = defaultdict(set)
    dirty: dict[str, list[int]] = defaultdict(lambda: [0, 0])  # family: [dirty, all]
    for record in records:
        commit = str(record.get("git_commit", "unknown"))
        share = float(record.get("expert_fraction", 1.0))
        commits[record["task"], record["algo"], share].add(commit.removesuffix(DIRTY))
        counts = dirty[family(record["algo"]).upper()]
        counts[0] += commit.endswith(DIRTY)
        counts[1] += 1
    n_dirty = sum(d for d, _ in dirty.values())
    by_family = ", ".join(f"{name} {d} of {t}" for name, (d, t) in sorted(dirty.items()) if d)
    mixed = [len(c) for c in commits.values() if len(c) > 1]
    distinct = {c for cell in commits.values() for c in cell}
    scarce = any(share < 1.0 for _, _, share in commits)
    cell = "task × D_E share × learner" if scarce else "task × learner"
    resumed = sum(bool(record.get("resumed")) for record in records)
    unmarked = sum("resumed" not in record for record in records)
    machines = defaultdict(int)
    for record in records:
        key = machine_key(record)
        if key is not None:
            machines[key] += 1
    recorded = sum(machines.values())
    lines = [
        f"Provenance of these {n} records (computed from them by this command):",
        "",
        f"- {n_dirty} of {n} ran from a source tree with uncommitted changes (their `git_commit` "
        f"ends in `{DIRTY}`: the code that ran matches no commit exactly)"
        + (f"; by family: {by_family}." if by_family else "."),
        f"- {len(distinct)} distinct commits; {len(mixed)} of {len(commits)} cells ({cell}) "
        "mix records of several commits"
        + (f" (up to {max(mixed)} in one cell)." if mixed else "."),
        f"- {resumed} runs were resumed from a checkpoint (`resumed`); their `wall_time_s` "
        "counts only the part after the resume"
        + (
            f"; {unmarked} records predate the field (resumed or not: unknown)."
            if unmarked
            else "."
        ),
        (
            f"- {recorded} of {n} records name their machine and numerics settings "
            "(`machine`): "
            + "; ".join(f"{k} ({v})" for k, v in sorted(machines.items()))
            + "."
            + (" The others predate the field." if recorded < n else "")
            if machines
            else f"- None of the {n} records names its machine (the `machine` field is newer "
            "than they are): the CPU, kernels and threads that made them are not recorded."
        ),
        "- A record's numbers reproduce bit for bit only on the same CPU kernels, threads and "
        'numerics settings (docs/results/README.md, "What reproduces where").',
        "- ± is the population standard deviation over seeds (numpy `ddof=0`); the paired "
        "95% intervals use the sample standard deviation (`ddof=1`).",
    ]
    return "\n".join(lines) + "\n"


def render(summary: dict[str, dict[str, Cell]], fmt: str, by_family: bool = True) -> str:
    """The results table as ``md``, ``csv`` or ``tex``; bold / underlined: best / second per
    task within each family (``by_family``) or among all rows."""
    tasks = sorted(summary)
    algos = _algos(summary)
    paper = paper_results()
    ranks = {task: _ranks(summary[task], by_family) for task in tasks}

    def cell(task: str, algo: str) -> str:
        if algo not in summary[task]:
            return "–"
        c = summary[task][algo]
        pm = " ± " if fmt != "tex" else " $\\pm$ "
        text = f"{c.mean:.1f}{pm}{c.std:.1f} (n={c.seeds})"
        if c.below_gate:
            text += BELOW_GATE if fmt != "tex" else "$^\\dagger$"
        rank = ranks[task][algo]
        if fmt == "md":
            return f"**{text}**" if rank == 0 else f"<u>{text}</u>" if rank == 1 else text
        if fmt == "tex":
            return (
                f"\\textbf{{{text}}}"
                if rank == 0
                else f"\\underline{{{text}}}"
                if rank == 1
                else text
            )
        return text

    def reported(task: str, algo: str) -> str:
        value = paper.get(task, {}).get(algo)
        return "–" if value is None else f"{value[0]:.1f} ± {value[1]:.1f}"

    if fmt == "csv":
        lines = ["algo," + ",".join(f"{t}_mean,{t}_std,{t}_seeds,{t}_paper" for t in tasks)]
        for algo in algos:
            parts = [algo]
            for task in tasks:
                c = summary[task].get(algo)
                parts += [f"{c.mean:.2f}", f"{c.std:.2f}", str(c.seeds)] if c else ["", "", ""]
                parts.append(reported(task, algo).replace(" ± ", "±"))
            lines.append(",".join(parts))
        return "\n".join(lines) + "\n"
    marked = any(c.below_gate for cells in summary.values() for c in cells.values())
    note = f"{BELOW_GATE} the critic misses the critic gate (docs/results/critics.md)."
    header = ["Method"] + [x for t in tasks for x in (t, f"{t} (paper)")]
    rows = [
        [algo] + [x for t in tasks for x in (cell(t, algo), reported(t, algo))] for algo in algos
    ]
    if fmt == "md":
        lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        if marked:
            lines += ["", note]
        return "\n".join(lines) + "\n"
    if fmt == "tex":
        spec = "l" + "c" * (len(header) - 1)
        lines = [
            f"\\begin{{tabular}}{{{spec}}}",
            "\\toprule",
            " & ".join(header) + " \\\\",
            "\\midrule",
        ]
        lines += [" & ".join(r).replace("±", "$\\pm$") + " \\\\" for r in rows]
        lines += ["\\bottomrule", "\\end{tabular}"]
        if marked:
            lines.append("% $^\\dagger$: the critic misses the critic gate.")
        return "\n".join(lines) + "\n"
    raise ValueError(f"unknown table format {fmt!r}; use md, csv or tex")


def plot(records: list[dict], out_dir: str | Path) -> list[Path]:
    """Bar chart of success per task and algorithm, and success-vs-update curves (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = summarise(records)
    written = []
    tasks, algos = sorted(summary), _algos(summary)
    fig, axes = plt.subplots(1, len(tasks), figsize=(5 * len(tasks), 4), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        cells = [summary[task].get(a) for a in algos]
        ax.bar(
            range(len(algos)),
            [c.mean if c else 0 for c in cells],
            yerr=[c.std if c else 0 for c in cells],
            capsize=3,
            color=[FAMILY_COLORS.get(family(a), "tab:gray") for a in algos],
        )
        for x, cell in enumerate(cells):
            ax.annotate(
                f"n={cell.seeds}" if cell else "not run",
                (x, (cell.mean + cell.std) if cell else 0),
                textcoords="offset points",
                xytext=(0, 3),
                ha="center",
                fontsize=6,
                rotation=90 if cell is None else 0,
            )
        ax.set_xticks(range(len(algos)), algos, rotation=45, ha="right")
        ax.set_ylim(0, 110)
        ax.set_title(task)
        ax.set_ylabel("success (%)")
    fig.tight_layout()
    path = out_dir / "success_bars.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    written.append(path)
    curves: dict[tuple[str, str], list[list[tuple[int, float]]]] = defaultdict(list)
    for record in records:
        points = [
            (r["step"], 100 * r["success"]) for r in record.get("history", []) if "success" in r
        ]
        if points:
            curves[(record["task"], record["algo"])].append(points)
    if curves:
        fig, axes = plt.subplots(1, len(tasks), figsize=(5 * len(tasks), 4), squeeze=False)
        for ax, task in zip(axes[0], tasks, strict=True):
            for algo in algos:
                runs = curves.get((task, algo))
                if not runs:
                    continue
                steps = [s for s, _ in runs[0]]
                values = np.mean([[v for _, v in run] for run in runs if len(run) == len(steps)], 0)
                ax.plot(steps, values, marker="o", label=algo)
            ax.set_title(task)
            ax.set_xlabel("policy updates")
            ax.set_ylabel("success (%)")
            ax.set_ylim(0, 100)
            ax.legend(fontsize=7)
        fig.tight_layout()
        path = out_dir / "success_curves.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        written.append(path)
    return written
