"""The outcome checks' recorder and summary (tests/outcomes.py)."""

import json

import pytest

from tests.conftest import _without_seed
from tests.outcomes import Outcome, main, summarise


def test_a_check_is_recorded_then_asserted(tmp_path, monkeypatch):
    monkeypatch.setenv("MKL_CBWR", "COMPATIBLE")
    monkeypatch.delenv("ATEN_CPU_CAPABILITY", raising=False)
    sink = tmp_path / "report.jsonl"
    check = Outcome(3, "tests/x.py::test_y[bc]", sink)
    check.below(0.2, 0.5, "ratio")
    with pytest.raises(AssertionError, match=r"ratio: 0.6 is not < 0.5 \(seed 3\)"):
        check.below(0.6, 0.5, "ratio")
    rows = [json.loads(line) for line in sink.read_text().splitlines()]
    assert [r["value"] for r in rows] == [0.2, 0.6]  # a failing check is recorded too
    assert rows[0]["numerics"] == "MKL_CBWR=COMPATIBLE" and rows[0]["seed"] == 3


def test_the_summary_gives_each_checks_worst_margin_and_fails_when_one_is_negative(tmp_path):
    rows = [
        {"test": "t", "what": "w", "op": ">", "threshold": 0.3, "value": v, "seed": s}
        | {"numerics": n}
        for v, s, n in [(0.5, 0, "native"), (0.4, 1, "native"), (0.45, 0, "MKL_CBWR=COMPATIBLE")]
    ]
    table, held = summarise(rows)
    assert held and "| t | w | 3 | 2 | 2 | 0.4 | 0.5 | > 0.3 | +0.1 |" in table
    assert not summarise([*rows, {**rows[0], "value": 0.1}])[1]
    report = tmp_path / "report.jsonl"
    report.write_text("".join(json.dumps(r) + "\n" for r in rows))
    assert main([str(report)]) == 0
    assert main([str(tmp_path / "missing.jsonl")]) == 2


@pytest.mark.parametrize(
    ("nodeid", "plain"),
    [
        ("t.py::test_a[seed2]", "t.py::test_a"),
        ("t.py::test_a[seed2-lc-bc]", "t.py::test_a[lc-bc]"),
        ("t.py::test_a[cql-extra0-seed2]", "t.py::test_a[cql-extra0]"),
        ("t.py::test_a[dwbc-0.6-seed2]", "t.py::test_a[dwbc-0.6]"),
    ],
)
def test_a_checks_name_leaves_out_its_seed(nodeid, plain):
    assert _without_seed(nodeid, 2) == plain
