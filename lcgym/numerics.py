"""CPU numerics: what a run's floating point depended on, and a reproducible mode.

A run's numbers are a function of its seed *and* of the kernels torch picked on the machine
that ran it: ATen's vectorised kernels are compiled per instruction set (``default``, AVX2,
AVX-512) and picked at start-up from the CPU, MKL's GEMM picks a code path per CPU, oneDNN
(convolutions) picks its own; each sums in another order, so the last bits differ, and a
training run amplifies them (docs/results/README.md, "What reproduces where").
:func:`machine_info` is the block a record stores; ``--numerics reproducible`` on
``lcgym train`` / ``lcgym bench run`` sets :data:`REPRODUCIBLE_ENV` before torch is imported
(the variables are read once, when torch and MKL load) and turns oneDNN off.

This module imports no torch at import time: the environment must be set before torch is.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from collections.abc import Sequence
from typing import Any

MODES = ("native", "reproducible")
MODE_VARIABLE = "LCGYM_NUMERICS"
"""Environment variable naming the numerics mode of this process (unset: ``native``)."""

REPRODUCIBLE_ENV = {
    MODE_VARIABLE: "reproducible",
    "ATEN_CPU_CAPABILITY": "default",
    "MKL_CBWR": "COMPATIBLE",
}
"""The reproducible mode's environment: ATen's non-vectorised (``default``) kernels and MKL's
conditional numerical reproducibility in its most portable branch; with it, oneDNN is
disabled in the process (:func:`apply_numerics`). Measured by ``studies/numerics.py``."""

NUMERICS_VARIABLES = (
    MODE_VARIABLE,
    "ATEN_CPU_CAPABILITY",
    "MKL_CBWR",
    "MKL_ENABLE_INSTRUCTIONS",
    "MKL_DEBUG_CPU_TYPE",
    "ONEDNN_MAX_CPU_ISA",
    "DNNL_MAX_CPU_ISA",
    "ONEDNN_DEFAULT_FPMATH_MODE",
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "TORCH_ALLOW_TF32_CUBLAS_OVERRIDE",
)
"""Environment variables that change CPU numerics (recorded as set, or None)."""

RELAUNCHED = "LCGYM_NUMERICS_RELAUNCHED"
"""Set in a process :func:`ensure_numerics` started (it starts no further one)."""

CPU_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512_vnni", "avx512_bf16", "amx_tile")
"""Instruction-set flags of ``/proc/cpuinfo`` a record lists (those the kernels pick by)."""


def numerics_mode(environ: Any = None) -> str:
    """This process's mode from :data:`MODE_VARIABLE` (``native`` when unset)."""
    mode = (os.environ if environ is None else environ).get(MODE_VARIABLE, "native")
    if mode not in MODES:
        raise ValueError(f"{MODE_VARIABLE}={mode!r}: expected one of {', '.join(MODES)}")
    return mode


def reproducible_env_in_effect(environ: Any = None) -> bool:
    """Whether every variable of :data:`REPRODUCIBLE_ENV` is set as that mode needs."""
    environ = os.environ if environ is None else environ
    return all(environ.get(k) == v for k, v in REPRODUCIBLE_ENV.items())


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; else :func:`platform.processor`)."""
    try:
        with open("/proc/cpuinfo") as file:
            for line in file:
                if line.startswith("model name"):
                    return line.partition(":")[2].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def cpu_flags() -> list[str]:
    """Which of :data:`CPU_FLAGS` the CPU reports (empty where ``/proc/cpuinfo`` is absent)."""
    try:
        with open("/proc/cpuinfo") as file:
            for line in file:
                if line.startswith("flags"):
                    present = set(line.partition(":")[2].split())
                    return [flag for flag in CPU_FLAGS if flag in present]
    except OSError:
        pass
    return []


def machine_info() -> dict[str, Any]:
    """What this process's floating point depends on: the CPU, the kernels torch picked, its
    threads and every numerics setting (a record's ``machine`` block)."""
    import torch

    return {
        "cpu": cpu_model(),
        "cpu_flags": cpu_flags(),
        "arch": platform.machine(),
        "os": platform.system(),
        "cpu_count": os.cpu_count(),
        "numerics": numerics_mode(),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "torch_threads": torch.get_num_threads(),
        "torch_interop_threads": torch.get_num_interop_threads(),
        "mkl": torch.backends.mkl.is_available(),
        "mkldnn_available": torch.backends.mkldnn.is_available(),
        "mkldnn_enabled": bool(torch.backends.mkldnn.enabled),
        "deterministic_algorithms": torch.are_deterministic_algorithms_enabled(),
        "float32_matmul_precision": torch.get_float32_matmul_precision(),
        "env": {name: os.environ.get(name) for name in NUMERICS_VARIABLES},
    }


class NumericsError(RuntimeError):
    """The reproducible mode was asked for after torch had loaded with other kernels."""


def apply_numerics() -> str:
    """Apply this process's mode (:data:`MODE_VARIABLE`) to torch; returns the mode.

    ``reproducible``: oneDNN off; refuses to go on (:class:`NumericsError`) if torch did not
    load with the ``default`` kernels, i.e. the environment came after torch."""
    mode = numerics_mode()
    if mode == "reproducible":
        import torch

        capability = torch.backends.cpu.get_cpu_capability()
        if not reproducible_env_in_effect() or capability != "DEFAULT":
            raise NumericsError(
                f"{MODE_VARIABLE}=reproducible but torch runs {capability} kernels: set "
                + " ".join(f"{k}={v}" for k, v in REPRODUCIBLE_ENV.items())
                + " before Python starts (or use --numerics reproducible)"
            )
        torch.backends.mkldnn.enabled = False
    return mode


def wants_reproducible(argv: Sequence[str]) -> bool:
    """Whether a command line asks for ``--numerics reproducible``."""
    argv = list(argv)
    for i, item in enumerate(argv):
        if item == "--numerics=reproducible":
            return True
        if item == "--numerics" and i + 1 < len(argv) and argv[i + 1] == "reproducible":
            return True
    return False


def prepare_numerics(argv: Sequence[str]) -> None:
    """Before torch is imported: set :data:`REPRODUCIBLE_ENV` if ``argv`` asks for it."""
    if wants_reproducible(argv) and "torch" not in sys.modules:
        os.environ.update(REPRODUCIBLE_ENV)


def ensure_numerics(mode: str, lcgym_argv: Sequence[str]) -> int | None:
    """Make this process run in ``mode``; None when it does (go on), else the exit code of
    ``python -m lcgym.cli *lcgym_argv`` re-run with the mode's environment (torch loaded
    before the environment could be set, so the kernels are only chosen in a new process)."""
    if mode not in MODES:
        raise ValueError(f"--numerics {mode!r}: expected one of {', '.join(MODES)}")
    if mode == "native":
        if numerics_mode() == "reproducible":
            raise ValueError(f"--numerics native in a process with {MODE_VARIABLE}=reproducible")
        return None
    if reproducible_env_in_effect():
        import torch

        if torch.backends.cpu.get_cpu_capability() == "DEFAULT" or RELAUNCHED in os.environ:
            apply_numerics()  # NumericsError if torch ignored the environment
            return None
    env = {**os.environ, **REPRODUCIBLE_ENV, RELAUNCHED: "1"}
    command = [sys.executable, "-m", "lcgym.cli", *lcgym_argv]
    sys.stdout.flush()
    return subprocess.run(command, env=env, check=False).returncode
