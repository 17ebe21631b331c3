"""Re-run one committed bench record with the current code and compare it field by field.

    python studies/reproduce_record.py docs/results/bench/records/cpu/boxclose/bc/seed0.json \
        --root data/minari_v0

The run uses the record's task, algorithm, seed and protocol and the datasets under ``--root``
(the record's dataset ids must be there; the record's file hashes are printed beside the local
ones, since files written by other library versions may differ in metadata only). A record of
an older dataset version (e.g. ``-v0``) is re-run against a worktree of a commit of that
version: ``PYTHONPATH=<worktree> python studies/reproduce_record.py ...``. Prints, per
field, whether the new run equals the record: the per-episode results, the success rate and the
training history (losses and evaluations at every logged step, wall-clock columns excluded).
Exit code 0 when episodes, success and history are identical, 1 otherwise. The last line names
the record's machine (CPU, kernels, threads, numerics mode; "not recorded" for records older
than the field) beside this one's: bits reproduce only where these agree (run under
``LCGYM_NUMERICS=reproducible`` and its variables, :data:`lcgym.numerics.REPRODUCIBLE_ENV`, to
rerun a record made in that mode).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

import torch

from lcgym.core.task import get_task
from lcgym_algos.bench.report import machine_key
from lcgym_algos.bench.runner import Job, job_config, run_job, same_run
from lcgym_algos.config import flatten


def _plain(value: Any) -> Any:
    """JSON's view of a value (tuples become lists), so a config compares as it was stored."""
    return json.loads(json.dumps(value))


def record_job(ref: dict[str, Any], out: str, root: str, critics: str | None) -> Job:
    """The job that made ``ref``: its task, learner, seed, protocol and share of D_E, with the
    config fields where the record departs from its protocol (e.g. a λ-grid run's
    ``lc_weight``) as the job's own overrides."""
    job = Job(
        ref["task"],
        ref["algo"],
        int(ref["seed"]),
        ref["protocol"],
        out,
        root,
        critics=critics,
        expert_fraction=float(ref.get("expert_fraction", 1.0)),
    )
    planned, recorded = flatten(_plain(job_config(job))), flatten(_plain(ref["config"]))
    extra = {k: v for k, v in recorded.items() if k in planned and planned[k] != v}
    return dataclasses.replace(job, extra=tuple(sorted(extra.items())))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("record", type=Path, help="a committed record (JSON)")
    parser.add_argument("--root", required=True, help="Minari folder holding the record's data")
    parser.add_argument(
        "--critics", help="folder of cached critics to reuse (default: train the critic afresh)"
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    ref = json.loads(args.record.read_text())
    task = get_task(ref["task"])
    for kind, entry in ref["datasets"].items():
        if entry["id"] != task.dataset_id(kind):
            parser.exit(
                2,
                f"reproduce_record: error: the record used {entry['id']} but this code reads "
                f"{task.dataset_id(kind)}; run the script with PYTHONPATH set to a worktree of "
                "a commit of that dataset version\n",
            )
    with tempfile.TemporaryDirectory() as out:
        job = record_job(ref, out, args.root, args.critics)
        if job.extra:
            print("departures from the protocol: " + ", ".join(f"{k}={v!r}" for k, v in job.extra))
        new = run_job(job)
    checks = same_run(new, ref)
    for kind, entry in ref["datasets"].items():
        local = new["datasets"][kind]
        print(f"{entry['id']}: record {entry['sha256'][:12]}, local {local['sha256'][:12]}")
    print(
        f"{ref['task']} {ref['algo']} seed {ref['seed']}: success {new['success']:.3f} "
        f"(record {ref['success']:.3f}), {new['wall_time_s']:.0f} s"
    )
    for name, same in checks.items():
        print(f"  {name:<9} {'identical' if same else 'DIFFERENT'}")
    # bits reproduce only on the same kernels, threads and numerics settings
    print(f"machine: record {machine_key(ref) or 'not recorded'}; here {machine_key(new)}")
    return 0 if all(checks[k] for k in ("episodes", "success", "history")) else 1


if __name__ == "__main__":
    sys.exit(main())
