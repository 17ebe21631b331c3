"""Records name their machine and numerics; ``--numerics reproducible``; table provenance."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from lcgym.numerics import (
    REPRODUCIBLE_ENV,
    NumericsError,
    apply_numerics,
    machine_info,
    wants_reproducible,
)
from lcgym_algos.bench import load_records, make_jobs, run_local
from lcgym_algos.bench.report import machine_key, provenance
from lcgym_algos.cli import train_main

REPO = Path(__file__).resolve().parents[2]
PROTOCOL = """
name = "test"
description = "tiny"
episodes = 2
reductions = ["everything"]
[algos.bc]
steps = 4
hidden = [8]
"""
TRAIN = ["--task", "boxclose", "--algo", "bc", "--episodes", "0", "--quiet", "steps=3"]


def native_env() -> dict[str, str]:
    """This process's environment without any numerics variable (a native child)."""
    names = set(REPRODUCIBLE_ENV) | {"MKL_ENABLE_INSTRUCTIONS", "ONEDNN_MAX_CPU_ISA"}
    env = {k: v for k, v in os.environ.items() if k not in names}
    env.pop("LCGYM_NUMERICS_RELAUNCHED", None)
    return {**env, "PYTHONPATH": os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])}


def last_json(text: str) -> dict:
    return json.loads(text.strip().splitlines()[-1])


def test_records_name_their_machine_and_numerics(tiny_root, tmp_path):
    protocol = tmp_path / "test.toml"
    protocol.write_text(PROTOCOL)
    out = str(tmp_path / "bench")
    jobs = make_jobs(["boxclose"], ["bc"], [0], str(protocol), out, str(tiny_root))
    run_local(jobs, workers=1)
    (record,) = load_records(out, str(protocol))
    machine = record["machine"]
    assert machine["cpu"] and machine["arch"]
    assert machine["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert machine["torch_threads"] == 1 and machine["numerics"] == "native"
    assert machine["mkldnn_enabled"] == torch.backends.mkldnn.enabled
    assert {"ATEN_CPU_CAPABILITY", "MKL_CBWR", "MKL_ENABLE_INSTRUCTIONS", "ONEDNN_MAX_CPU_ISA"} <= (
        set(machine["env"])
    )
    assert isinstance(machine["deterministic_algorithms"], bool)
    assert machine_key(record).endswith(", 1 thread, native")


def test_provenance_counts_dirty_trees_commits_resumes_and_tolerates_old_records():
    def record(seed, commit, resumed=False, machine=None):
        base = {"task": "boxclose", "algo": "bc", "seed": seed, "git_commit": commit}
        return {**base, "resumed": resumed, **({"machine": machine} if machine else {})}

    old = [record(0, "a1+dirty"), record(1, "a1"), record(2, "b2", resumed=True)]
    del old[1]["resumed"]  # older still: no resumed field
    text = provenance(old)  # records from before the machine block
    assert "1 of 3 ran from a source tree with uncommitted changes" in text
    assert "BC 1 of 3" in text and "2 distinct commits" in text
    assert "1 of 1 cells (task × learner) mix records of several commits (up to 2" in text
    assert "1 runs were resumed" in text and "1 records predate the field (resumed" in text
    assert "None of the 3 records names its machine" in text
    assert "population standard deviation over seeds (numpy `ddof=0`)" in text
    machine = {"cpu": "X", "cpu_capability": "DEFAULT", "torch_threads": 1}
    new = provenance([*old, record(3, "b2", machine={**machine, "numerics": "reproducible"})])
    assert "1 of 4 records name their machine" in new
    assert "X, DEFAULT kernels, 1 thread, reproducible (1). The others predate" in new


def test_wants_reproducible_reads_both_spellings():
    assert wants_reproducible(["train", "--numerics", "reproducible"])
    assert wants_reproducible(["bench", "run", "--numerics=reproducible"])
    assert not wants_reproducible(["train", "--numerics", "native"])
    assert not wants_reproducible(["train", "--numerics"])


@pytest.mark.skipif(
    torch.backends.cpu.get_cpu_capability() == "DEFAULT", reason="native kernels are the generic"
)
def test_the_mode_refuses_a_torch_that_loaded_before_its_environment(monkeypatch):
    for key, value in REPRODUCIBLE_ENV.items():
        monkeypatch.setenv(key, value)
    enabled = torch.backends.mkldnn.enabled
    with pytest.raises(NumericsError, match="before Python starts"):
        apply_numerics()
    assert torch.backends.mkldnn.enabled == enabled  # nothing changed on the way out
    assert machine_info()["numerics"] == "reproducible"


def test_lcgym_train_numerics_reproducible_uses_the_generic_kernels(tiny_root, tmp_path):
    """``lcgym train --numerics reproducible`` sets the environment before torch loads."""
    out = tmp_path / "run"
    argv = ["train", *TRAIN, "--root", str(tiny_root), "--out", str(out)]
    command = [sys.executable, "-m", "lcgym.cli", *argv, "--numerics", "reproducible"]
    done = subprocess.run(command, env=native_env(), capture_output=True, text=True, check=True)
    summary = last_json(done.stdout)
    assert summary["numerics"] == "reproducible" and summary["cpu_capability"] == "DEFAULT"
    machine = json.loads((out / "machine.json").read_text())
    assert machine["env"]["ATEN_CPU_CAPABILITY"] == "default"
    assert machine["env"]["MKL_CBWR"] == "COMPATIBLE" and not machine["mkldnn_enabled"]
    native = subprocess.run(
        [sys.executable, "-m", "lcgym.cli", *argv, "--out", str(tmp_path / "native")],
        env=native_env(),
        capture_output=True,
        text=True,
        check=True,
    )
    assert last_json(native.stdout)["numerics"] == "native"


def test_lcgym_train_reruns_itself_when_torch_is_already_loaded(
    tiny_root, tmp_path, capfd, monkeypatch
):
    """In a process that imported torch (here: pytest's), the command re-runs in a child."""
    out = tmp_path / "run"
    argv = [*TRAIN, "--root", str(tiny_root), "--out", str(out), "--numerics", "reproducible"]
    monkeypatch.setenv("PYTHONPATH", native_env()["PYTHONPATH"])
    assert train_main(argv) == 0
    summary = last_json(capfd.readouterr().out)
    assert summary["numerics"] == "reproducible" and summary["cpu_capability"] == "DEFAULT"
    assert "LCGYM_NUMERICS" not in os.environ  # this process is left as it was


def test_bench_run_numerics_reproducible_writes_it_into_the_record(tiny_root, tmp_path):
    protocol = tmp_path / "test.toml"
    protocol.write_text(PROTOCOL)
    out = tmp_path / "bench"
    argv = ["bench", "run", "--tasks", "boxclose", "--algos", "bc", "--num-seeds", "1"]
    argv += ["--protocol", str(protocol), "--root", str(tiny_root), "--out", str(out)]
    argv += ["--workers", "1", "--numerics", "reproducible"]
    command = [sys.executable, "-m", "lcgym.cli", *argv]
    subprocess.run(command, env=native_env(), capture_output=True, text=True, check=True)
    (record,) = load_records(out, str(protocol))
    assert record["machine"]["numerics"] == "reproducible"
    assert record["machine"]["cpu_capability"] == "DEFAULT"
    assert not record["machine"]["mkldnn_enabled"]
