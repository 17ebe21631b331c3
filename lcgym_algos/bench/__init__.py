"""Benchmark harness: protocols, runs with JSON records, tables and plots (``lcgym-bench``)."""

from lcgym_algos.bench.report import (
    load_records,
    paired,
    plot,
    render,
    render_paired,
    summarise,
)
from lcgym_algos.bench.runner import Job, Protocol, load_protocol, make_jobs, run_job, run_local

__all__ = [
    "Job",
    "Protocol",
    "load_protocol",
    "load_records",
    "make_jobs",
    "paired",
    "plot",
    "render",
    "render_paired",
    "run_job",
    "run_local",
    "summarise",
]
