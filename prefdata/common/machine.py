"""The machine a figure came from: the CPU's model name and its widest vector extension, for logs,
cards, benchmarks and every sweep cell's record (results from two CPUs differ in their last bits, and
their timings are not comparable)."""

from __future__ import annotations

import os
import platform
from pathlib import Path


def cpu_name(cpuinfo: str | None = None) -> str:
    """``"<model name> (<AVX-512|AVX2|no AVX2>, <n> logical cores)"`` from /proc/cpuinfo (or the text
    given); where there is none, what ``platform`` knows."""
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text()
        except OSError:
            return platform.processor() or platform.machine() or "unknown CPU"
    lines = cpuinfo.splitlines()
    name = next((ln.split(":", 1)[1].strip() for ln in lines if ln.startswith("model name")), "unknown CPU")
    flags = set().union(*(ln.split(":", 1)[1].split() for ln in lines if ln.startswith("flags")))
    isa = "AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags else "no AVX2"
    return f"{name} ({isa}, {os.cpu_count()} logical cores)"
