"""Torch's CPU threads, and what a run's numbers depend on besides its config.

Every command that runs torch takes ``--threads N``; its default is `DEFAULT_THREADS` (1).
Measured on a 2-core machine (docs/cli.md "Threads"): for the MLP policies of the classic,
MuJoCo and highway families one intra-op thread is as fast as torch's default of one thread
per core on an idle machine, and several times faster on a loaded one (OpenMP threads spin
waiting for a core that another process holds). Set it explicitly for large CNNs on an idle
machine.

The thread count changes the order of float sums inside matrix products, so a policy trained
with 1 thread is not the bit-for-bit twin of one trained with 2: `provenance` records it in
run.json beside the CPU model and the BLAS library, which change the same sums.
"""

from __future__ import annotations

import os
import platform
import re
from functools import lru_cache
from typing import Any

from .errors import AcoeError

#: torch intra-op threads of every command unless ``--threads`` says otherwise.
DEFAULT_THREADS = 1
#: `provenance` keys that change a run's float sums (the core count alone does not).
NUMERIC_PROVENANCE = ("cpu", "machine", "torch_threads", "blas", "cpu_capability")


def match_hint(differing) -> str:
    """What a user can do about provenance keys that differ from the finished work's: only the
    thread count is theirs to set (``--threads``); the CPU, its kernels and BLAS belong to the
    machine."""
    differing = list(differing)
    if "torch_threads" not in differing:
        return "another machine's numbers; --threads cannot match them"
    if len(differing) == 1:
        return "pass --threads to match the thread count"
    return "pass --threads to match the thread count; the rest is the machine's, which --threads cannot match"


def check_threads(threads: int | None) -> int | None:
    """`threads` unchanged, or a one-line error where it is below 1."""
    if threads is not None and threads < 1:
        raise AcoeError(f"--threads must be at least 1, got {threads}")
    return threads


def use_threads(threads: int | None = None) -> int:
    """Set torch's intra-op threads (`DEFAULT_THREADS` when None) and return the count."""
    import torch

    n = check_threads(threads) or DEFAULT_THREADS
    if torch.get_num_threads() != n:
        torch.set_num_threads(n)
    return n


@lru_cache(maxsize=1)
def cpu_model() -> str:
    """The processor's model name (``/proc/cpuinfo``; `platform.processor()` elsewhere)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


@lru_cache(maxsize=1)
def _torch_build() -> dict[str, str]:
    """torch's BLAS library and the SIMD level its CPU kernels dispatch to."""
    import torch

    found = re.search(r"BLAS_INFO=([^,\s]+)", torch.__config__.show())
    blas = found.group(1) if found else "unknown"
    try:
        capability = str(torch.backends.cpu.get_cpu_capability())
    except Exception:  # an older torch without the query
        capability = "unknown"
    return {"blas": blas, "cpu_capability": capability}


def provenance() -> dict[str, Any]:
    """What a run's numbers depend on besides its config and package versions:
    ``{"cpu": model, "cores": logical cores, "machine": arch, "torch_threads": n,
    "blas": torch's BLAS, "cpu_capability": SIMD level}``."""
    import torch

    return {
        "cpu": cpu_model(),
        "cores": os.cpu_count() or 1,
        "machine": platform.machine(),
        "torch_threads": torch.get_num_threads(),
        **_torch_build(),
    }
