"""The "Adding a learner" example of docs/algorithms.md runs as written."""

import re
from pathlib import Path

import pytest

import lcgym_algos.registry as registry

DOC = Path(__file__).resolve().parents[2] / "docs" / "algorithms.md"


def test_adding_a_learner_example_registers_fits_and_predicts(tiny_data, monkeypatch):
    section = DOC.read_text().split("## Adding a learner", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.DOTALL).group(1)
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    expert, general = tiny_data
    namespace = {"expert": expert, "general": general}
    exec(compile(code, str(DOC), "exec"), namespace)
    learner = namespace["learner"]
    assert learner.step == 20 and "linear-bc" in registry.available_learners()
    assert namespace["actions"].shape == (3, 4)


def test_the_run_times_and_seed_counts_in_the_results_prose_match_the_records():
    """The pages quote these from ``python studies/record_facts.py``; a new or rerun record that
    changes one fails here until the page is updated."""
    import lcgym_algos.bench.budget as facts
    from lcgym_algos.bench.report import load_records

    root = DOC.parents[1]

    records = load_records(root / "docs" / "results" / "bench", "cpu-v2")
    seeds = facts.seeds(records)

    def span(algo: str) -> str:
        walls = facts.walls(records, algo)
        return f"{walls[0]:.0f}–{walls[-1]:.0f} s"

    page = (root / "docs" / "results" / "cpu_v2.md").read_text()
    page = re.sub(r"\s+", " ", page)
    assert (
        f"A DP run took {span('dp').removesuffix(' s')} s and an LC-DP run {span('lc-dp')}" in page
    )
    n_dp, n_lcdp = len(facts.walls(records, "dp")), len(facts.walls(records, "lc-dp"))
    assert f"whole runs: {n_dp} of DP, {n_lcdp} of LC-DP, whose {10 - n_lcdp} resumed" in page
    mean_lcbc = sum(facts.walls(records, "lc-bc")) / len(facts.walls(records, "lc-bc"))
    total, critics = facts.bc_family_core_hours(records)
    assert f"LC-BC {mean_lcbc:.0f}; the BC-family table" in page
    assert f"costs {total:.2f} core-hours, {critics:.2f} of them" in page
    for algo in facts.BC_FAMILY:  # "10 seeds for the BC family, 5 for the DP family"
        assert seeds[algo] == {"boxclose": 10, "sweep": 10}, algo
    for algo in ("dp", "lc-dp-reward", "lc-dp-classifier", "lc-dp", "dwbc", "ilid", "edp"):
        assert seeds[algo] == {"boxclose": 5, "sweep": 5}, algo
    readme = re.sub(r"\s+", " ", (root / "README.md").read_text())
    assert "10 seeds for the BC family, 5 for the DP family" in readme
    assert f"BC-family table at 10 seeds: {total:.1f} core-hours" in readme
    edp = facts.walls(records, "edp")
    offline = re.sub(r"\s+", " ", (root / "docs" / "results" / "offline_rl.md").read_text())
    assert f"EDP {edp[0]:.0f}–{edp[-3]:.0f} s, and {edp[-2]:.0f}–{edp[-1]:.0f} s" in offline
    assert f"{span('edp')} over its {len(edp)} records" in offline
    il = re.sub(r"\s+", " ", (root / "docs" / "results" / "il_baselines.md").read_text())
    assert f"{span('ilid').removesuffix(' s')} s for ILID and {span('lpb-offline')} for LPB" in il


def test_reading_tables_says_which_std_the_tables_print():
    """The table's ± is the population std over seeds (ddof = 0), its intervals use ddof = 1."""
    from lcgym_algos.bench.report import Paired, summarise

    records = [{"task": "t", "algo": "bc", "success": s} for s in (0.0, 1.0)]
    assert summarise(records)["t"]["bc"].std == 50.0  # ddof = 1 would give 70.7
    _, high = Paired("t", "a", "b", (0.0, 10.0)).interval()
    assert round(high - 5.0, 2) == round(12.706 * 7.0711 / 2**0.5, 2)  # t(0.975, 1) s / √n
    page = (DOC.parent / "results" / "reading_tables.md").read_text()
    assert "**population** standard deviation" in page and "`ddof=0`" in page
    assert "**sample** std of the differences (`ddof=1`)" in page


STUDY_PAGES = [
    ("label_quality.md", ["studies/label_rule_study.py", "--out", "docs/results/label_quality",
                          "--algos", "lc-bc-reward,lc-bc-classifier,lc-bc"]),
    ("ablations.md", ["studies/ablation_study.py", "--out", "docs/results/ablations",
                      "--algos", "lc-bc-classifier", "--variants",
                      "shuffled,expert-only,parts-T,parts-A,parts-M,parts-TA,parts-TM,parts-AM"]),
    ("ablations.md", ["studies/ablation_study.py", "--out", "docs/results/ablations",
                      "--algos", "lc-bc", "--variants",
                      "shuffled,expert-only,expert-only-equal,parts-T,parts-A,parts-M,parts-TA,"
                      "parts-TM,parts-AM"]),
    ("mixed_quality.md", ["-m", "lcgym.cli", "bench", "table", "--protocol", "cpu-v2",
                          "--kind", "mixed", "--out", "docs/results/mixed"]),
    ("mixed_quality.md", ["-m", "lcgym.cli", "bench", "table", "--protocol", "cpu-v2",
                          "--kind", "mixed", "--out", "docs/results/mixed_coarse"]),
    ("lambda_mixed.md", ["studies/lambda_grid.py", "--table-only", "--protocol", "cpu-v2",
                         "--tasks", "boxclose", "--algos", "lc-bc-classifier,lc-bc-reward,lc-bc",
                         "--weights", "0.0001,0.001,0.01,0.1,1", "--pseudo-expert", "10",
                         "--out", "docs/results/lambda_mixed",
                         "--bench", "docs/results/lambda_mixed/base"]),
]  # fmt: skip
"""(page, study command): the page shows what the command prints."""


@pytest.mark.parametrize(
    ("page", "args"), STUDY_PAGES, ids=[f"{page}-{args[-1]}" for page, args in STUDY_PAGES]
)
def test_a_study_page_shows_what_its_command_prints_from_the_records(page, args):
    """The result pages quote their study's tables; a new or changed record fails here until
    the page is regenerated."""
    import subprocess
    import sys

    root = DOC.parents[1]
    command = [sys.executable, *args]
    printed = subprocess.run(command, cwd=root, capture_output=True, text=True, check=True).stdout
    text = (root / "docs" / "results" / page).read_text()
    assert printed.count("\n") > 8 and printed in text
