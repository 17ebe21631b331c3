"""lcgym_algos/bench/curves.py: per-seed curves of two learners and their paired endpoint Δ."""

import pytest

from lcgym_algos.bench.curves import curves


def _record(algo, seed, curve):
    history = [{"step": step, "success": value} for step, value in curve]
    return {
        "task": "sweep",
        "algo": algo,
        "seed": seed,
        "history": history,
        "success": curve[-1][1],
        "protocol": "cpu-v2",
    }


def test_curves_pair_the_seeds_both_learners_have():
    records = [
        _record("edp", 0, [(1000, 0.0), (2000, 0.5)]),
        _record("edp", 1, [(1000, 0.1), (2000, 0.6)]),
        _record("dp", 0, [(1000, 0.2), (2000, 0.7)]),
        _record("dp", 1, [(1000, 0.3), (2000, 0.9)]),
        _record("dp", 2, [(1000, 0.3), (2000, 0.9)]),  # no edp seed 2: not paired
        _record("bc", 0, [(500, 0.9)]),  # another learner's steps are not columns
    ]
    text = curves(records, "sweep", ("edp", "dp"))
    assert "| seed | learner | 1000 | 2000 | endpoint |" in text
    assert "| 1 | dp | 30 | 90 | 90.0 |" in text
    assert "edp − dp (2 seeds): -25.0 points" in text
    with pytest.raises(ValueError, match="no seed of sweep has records of both edp and cql"):
        curves(records, "sweep", ("edp", "cql"))
