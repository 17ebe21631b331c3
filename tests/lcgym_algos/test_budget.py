"""lcgym_algos/bench/budget.py: the measured wall time per run counts only whole runs."""

import pytest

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


def test_since_keeps_the_records_of_a_commit_and_its_descendants(tmp_path):
    import subprocess

    from lcgym_algos.bench.budget import since

    def git(*args):
        return subprocess.run(
            ["git", "-c", "user.name=t", "-c", "user.email=t@t", *args],
            cwd=tmp_path, check=True, capture_output=True, text=True,
        ).stdout.strip()  # fmt: skip

    git("init", "-q")
    heads = []
    for i in range(3):
        git("commit", "-q", "--allow-empty", "-m", str(i))
        heads.append(git("rev-parse", "HEAD"))
    records = [_record("dp", 1.0, git_commit=h) for h in heads]
    records += [_record("dp", 2.0, git_commit=heads[2] + "+dirty"), _record("dp", 3.0)]
    kept = since(records, heads[1], repo=tmp_path)
    assert [r["wall_time_s"] for r in kept] == [1.0, 1.0, 2.0]
    assert [r["git_commit"] for r in kept[:2]] == heads[1:]
    with pytest.raises(ValueError, match="not a commit"):
        since(records, "no-such-commit", repo=tmp_path)
