"""lcgym_algos/bench/budget.py: the measured wall time per run counts only whole runs."""

from lcgym_algos.bench.budget import run_walls


def _record(algo, wall, **fields):
    return {"task": "sweep", "algo": algo, "wall_time_s": wall, **fields}


def test_resumed_runs_and_runs_that_trained_their_critic_are_left_out():
    records = [
        _record("dt", 2000.0, resumed=False),
        _record("dt", 2400.0),  # records from before the field: a whole run
        _record("dt", 500.0, resumed=True),  # only the part after the resume
        _record("lc-bc", 400.0, critic={"reused": True}),
        _record("lc-bc", 1500.0, critic={"reused": False}),  # trained its critic in the run
    ]
    assert run_walls(records) == {
        ("sweep", "dt"): [2000.0, 2400.0],
        ("sweep", "lc-bc"): [400.0],
    }
